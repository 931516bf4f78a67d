// Model discrepancy analysis: given a measured record, fit the paper's model,
// show what it gets wrong, name the cause from a library of model extensions, fit the
// extended model and measure the gain on held-out data.  Pure computation: a record and
// the nominal device in, a result out (a progress callback is the only side channel).
// Not real-time.
//
// The model is the plant's: gyro_model's equations of motion (gyro/model/motion.hpp, one
// definition of eq. (9) and of each extension term), with the record's rate held over each
// sample interval and the energy-derived force of the 8 parallel-plate electrodes
// (gyro/model/electrostatics.hpp) at the record's voltages, zero-order hold.  The paper's
// model is k3 = dkn = mu = 0 and tau1 = tau2.  What differs from the emulator's plant is
// only the integrator: exact propagation of the linear part and Lawson RK4 for the rest
// (see simulate_model).
#pragma once

#include <Eigen/Dense>
#include <array>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "gyro/model/device.hpp"
#include "gyro/model/plant.hpp"
#include "gyro/records/record_io.hpp"

namespace gyro {

// The library of causes: four of the mechanics, two of the read-out chain (what the
// electronics add between the deflection and the recorded x, y; see ModelParams).
enum class Extension : std::uint8_t {
  Anisodamping = 0, CubicStiffness, StiffnessDrift, NonlinearDamping, ReadoutOffset, PickoffMismatch
};
inline constexpr int kExtensionCount = 6;
inline constexpr std::array<Extension, kExtensionCount> kAllExtensions = {
    Extension::Anisodamping, Extension::CubicStiffness, Extension::StiffnessDrift,
    Extension::NonlinearDamping, Extension::ReadoutOffset, Extension::PickoffMismatch};
// "anisodamping", "cubic_stiffness", "stiffness_drift", "nonlinear_damping",
// "readout_offset", "pickoff_mismatch"
const char* to_string(Extension e);
// The read-out chain's effects change only the output map, never the motion.
inline constexpr bool is_readout(Extension e) {
  return e == Extension::ReadoutOffset || e == Extension::PickoffMismatch;
}
std::optional<Extension> extension_from_string(std::string_view s);

// A set of extensions as a bit mask (bit i: Extension i).
struct ExtensionSet {
  std::uint8_t bits = 0;
  bool has(Extension e) const { return bits & (1u << static_cast<int>(e)); }
  ExtensionSet with(Extension e) const { return {static_cast<std::uint8_t>(bits | (1u << static_cast<int>(e)))}; }
  ExtensionSet without(Extension e) const { return {static_cast<std::uint8_t>(bits & ~(1u << static_cast<int>(e)))}; }
  bool empty() const { return bits == 0; }
  int count() const { return __builtin_popcount(bits); }
  std::vector<std::string> names() const;
  std::string str() const;  // "none" or "anisodamping+cubic_stiffness"
  bool operator==(const ExtensionSet&) const = default;
};

struct NominalDevice;

// Physical parameters of the model above, in the meanings.
struct ModelParams {
  double kn_N_per_m = 0, h_N_per_m = 0, alpha_rad = 0;
  double tau1_s = kInf, tau2_s = kInf, theta_tau_rad = 0;  // canonical: tau1 <= tau2
  double k3_N_per_m3 = 0, dkn_per_s = 0, mu_per_m2 = 0;
  // The read-out chain (gyro_model's ReadoutChain): what is recorded is
  //   x_m = x + offset_x,   y_m = gain_y (y cos skew + x sin skew) + offset_y.
  double offset_x_m = 0, offset_y_m = 0, gain_y = 1, skew_rad = 0;
  State u0 = State::Zero();  // state at the record's first sample
  // Isotropic-equivalent Q from the mean decay rate 1/tau1 + 1/tau2 = wn/Q.
  double Q(double m_kg) const;
  // The same parameters as the plant's DeviceParams (m and electrodes from dev), from which
  // gyro_model's motion_coefficients() gives the equations' coefficients.
  DeviceParams device(const NominalDevice& dev) const;
};

// What the analysis knows about the device beforehand (configuration, file metadata).
struct NominalDevice {
  double m_kg = 4.10e-10;
  double kn_N_per_m = 1.55;
  ElectrodeGeometry el;
  double voltage_limit_V = kInf;  // the emulator/front end clamps the drive to this
};

// Model output (x, y) at the record's sample times, for its first `n` samples.  The
// linear part (stiffness, damping, rotation) is propagated exactly by a matrix
// exponential; the extensions and the electrode force by integrating-factor (Lawson) RK4
// in sub-steps of at most 0.25 rad of the natural frequency (gyro/model/lawson.hpp), so
// their error scales with the extension itself.  The outputs are what the read-out chain
// reports (p's offsets, gain and skew).  Returns false if the state left the gap or went
// non-finite (then the remaining outputs are NaN).
bool simulate_model(const MeasuredRecord& r, const NominalDevice& dev, const ModelParams& p,
                    std::size_t n, std::vector<double>& x_m, std::vector<double>& y_m);

struct FitResult {
  ExtensionSet ext;
  ModelParams p;
  std::size_t n_fit = 0;      // samples fitted (the first n_fit of the record)
  double sse_m2 = 0;          // sum of squared residuals over x and y, fitted samples
  double rms_m = 0;           // sqrt(sse / (2 n_fit))
  int n_params = 0;           // free parameters (incl. the 4 initial-state ones)
  double bic = 0;             // 2n ln(sse/2n) + k ln(2n)
  int iterations = 0;
  bool ok = false;            // the fit ran and the model stayed finite
  // The fitted parameters are physical: decay rates >= 0 (time constants > 0), damping
  // that stays >= 0 at every amplitude of the record, kn > 0, pick-off gain > 0 and
  // |skew| < 45 deg.  A fit outside is rejected as a cause; `bound` says why.
  bool physical = true;
  std::string bound;
  // 1-sigma uncertainty of the reported parameters (Gauss-Newton covariance scaled by
  // the residual variance); same fields as ModelParams, zero where not estimated.
  ModelParams sigma;
};

struct FitOptions {
  int max_iterations = 60;
  // Continuation: fit on growing prefixes (fractions of n) so that a model whose phase
  // drifts over thousands of cycles is never started far from its basin.  Empty: from
  // ~40 cycles, growing 1.6-fold per stage.
  std::vector<double> stages;
};

// Least-squares (output-error) fit of the model with extensions `ext` to the first `n`
// samples, from the start `p0` (parameters of extensions not in `ext` are held at zero /
// isotropic).  Levenberg-Marquardt (MINPACK via Eigen), forward-difference Jacobian.
FitResult fit_model(const MeasuredRecord& r, const NominalDevice& dev, ExtensionSet ext,
                    const ModelParams& p0, std::size_t n, const FitOptions& opt = {});

// Start for the paper's model: the precise identification (identify_precise) on the
// record's first free-vibration stretch, initial state by linear least squares.
ModelParams initial_guess(const MeasuredRecord& r, const NominalDevice& dev);

// Slowly varying quantities from quadrature demodulation at the reference frequency over
// windows of about `cycles` periods: what tells the causes apart.
struct Signatures {
  std::vector<double> t_s;        // window centres
  std::vector<double> amplitude_m;   // sqrt(a^2 + b^2)
  std::vector<double> freq_Hz;       // instantaneous frequency of the major axis motion
  std::vector<double> phi_rad;       // pattern angle (unwrapped)
  std::vector<double> quadrature_m;  // signed semi-minor axis b
};
Signatures signatures(const std::vector<double>& t_s, const std::vector<double>& x_m,
                      const std::vector<double>& y_m, double f_ref_Hz, double cycles = 8);

struct AnalysisOptions {
  double train_fraction = 0.5;   // fit on the first half, predict the rest
  double min_delta_bic = 25;     // each extension must lower the BIC by this much ...
  double min_holdout_gain = 1.05;  // ... and the chosen set the held-out rms by this factor
  bool threads = true;           // fit candidate models in parallel (2 at a time)
  FitOptions fit;
};

struct CandidateFit {
  ExtensionSet ext;
  FitResult train;               // on the training part
  double rms_holdout_m = 0;      // prediction of the held-out part from the training fit
};

struct SignatureSummary {
  // Envelope: rms deviation of ln(amplitude) from its best straight line (one exponential).
  double envelope_curvature_data = 0, envelope_curvature_nominal = 0;
  // Instantaneous frequency: slope against amplitude^2 (Hz per um^2) and against time (Hz/s).
  double dfreq_dA2_data = 0, dfreq_dA2_nominal = 0;
  double dfreq_dt_data = 0, dfreq_dt_nominal = 0;
  // Pattern angle drift (deg/s) and quadrature growth (nm/s): linear trends.
  double phi_rate_data_deg_per_s = 0, phi_rate_nominal_deg_per_s = 0;
  double quad_rate_data_nm_per_s = 0, quad_rate_nominal_nm_per_s = 0;
};

// Whether the record can tell a read-out effect apart from the rest of the chosen model:
// the 1-sigma uncertainty its parameters would have if added to it (the part of the
// effect's signature that no combination of the model's own parameters reproduces).
// A pick-off gain or skew on a pattern that stays put only turns the apparent axis (the
// fitted alpha absorbs it); an offset is always seen (free vibration has zero mean).
struct Observability {
  Extension effect = Extension::ReadoutOffset;
  bool observable = false;
  // 1 sigma of each parameter: offsets (m), or gain_y (1) and skew (rad).
  double sigma_a = 0, sigma_b = 0;
  std::string why;
};

// A spectral line of the chosen model's residual (x and y amplitudes at one frequency).
struct ResidualLine {
  double frequency_Hz = 0, amplitude_x_m = 0, amplitude_y_m = 0;
};

// What the chosen model leaves above the noise.  The noise comes from the residual's own
// spectrum away from its lines (a running median of the periodogram), not from the model.
struct Unexplained {
  bool significant = false;
  double rms_residual_m = 0;   // of the chosen model on the whole record (x and y)
  double noise_m = 0;          // per channel, from the spectrum's floor
  double rms_excess_m = 0;     // sqrt(rms^2 - noise^2)
  std::vector<ResidualLine> lines;  // strongest first, at most 5
  // The residual's rms in consecutive windows (its envelope), and the windows' centres.
  std::vector<double> envelope_t_s, envelope_rms_m;
  // Periodogram of the residual (x + y power, one-sided, m^2/Hz) and its noise floor,
  // for plots; thinned to at most ~4000 points.
  std::vector<double> psd_f_Hz, psd_m2_per_Hz, floor_m2_per_Hz;
  std::string note;
};

// A candidate whose best fit left the physical bounds: reported, never a cause.
struct RejectedFit {
  ExtensionSet ext;
  std::string reason;
};

struct Analysis {
  NominalDevice dev;
  std::size_t n = 0, n_train = 0;
  double fs_Hz = 0;
  double noise_estimate_m = 0;       // rms of the best model's full-record residual
  FitResult nominal_full;            // paper's model on the whole record (residual plots)
  FitResult extended_full;           // chosen model on the whole record (reported parameters)
  CandidateFit nominal;              // paper's model, training fit + held-out prediction
  CandidateFit chosen;               // chosen extended model, likewise
  std::vector<CandidateFit> candidates;  // every model tried, in order
  std::vector<std::string> log;      // the selection steps, readable
  ExtensionSet causes;
  double gain = 1;                   // rms_holdout nominal / chosen
  std::vector<RejectedFit> rejected;     // candidates outside the physical bounds
  std::vector<Observability> observability;  // the read-out effects, chosen or not
  // What the record cannot tell of the reported model (e.g. a free record of one mode:
  // kn and h are then not determined separately), in words.
  std::vector<std::string> caveats;
  Unexplained unexplained;
  // Curves for plots: model outputs on the whole record (from the full fits) and the
  // signatures of the data and of both models.
  std::vector<double> x_nominal_m, y_nominal_m, x_extended_m, y_extended_m;
  Signatures sig_data, sig_nominal, sig_extended;
  SignatureSummary summary;
};

// progress(fraction in [0,1], what) is called as the analysis proceeds.
using Progress = std::function<void(double, const std::string&)>;

// Throws RecordError for a record that cannot be analysed (too short, no motion, ...).
Analysis analyze_discrepancy(const MeasuredRecord& r, const NominalDevice& dev,
                             const AnalysisOptions& opt = {}, const Progress& progress = {});

}  // namespace gyro
