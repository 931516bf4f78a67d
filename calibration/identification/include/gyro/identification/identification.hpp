// Identification of the anisoelasticity (kn, h, alpha) and damping from a free-vibration
// (or energy-controlled) record (Painter & Shkel 2003 §IV).  Pure computation: a record in,
// parameters out.  Not real-time: runs once per calibration.
#pragma once

#include <Eigen/Dense>
#include <string>
#include <vector>

namespace gyro {

// A uniformly sampled record of the proof-mass deflection.  Sample k is at t = k / fs.
// F_N, if not empty, is the force the calibration controller applied, held constant from
// sample k to sample k+1 (zero-order hold) - the identification accounts for it exactly.
struct Record {
  double fs_Hz = 0;
  std::vector<double> x_m, y_m;
  std::vector<Eigen::Vector2d> F_N;
  double omega_rad_per_s = 0;  // known applied rotation rate (constant), normally 0
  std::size_t size() const { return x_m.size(); }
  void validate() const;  // throws std::invalid_argument
};

struct Identified {
  double kn_N_per_m = 0;
  double h_N_per_m = 0;      // 2h = K1 - K2, K1 along the axis at alpha
  double alpha_rad = 0;      // in (-pi/4, pi/4] (eqs. 26-27 fold)
  double Q = 0;              // isotropic quality factor (inf: no damping seen)
  double omega_q1 = 0, omega_q2 = 0;  // principal-axis frequencies (rad/s)
  double omega_rad_per_s = 0;  // rotation rate seen (precise mode with estimate_rate)
  int iterations = 0;        // least-squares iterations (precise mode)
  double rms_residual_m = 0; // fit residual (precise mode)
  std::string method;
  double h_rel() const { return h_N_per_m / kn_N_per_m; }
};

// PCA of eqs. (16)-(21): the angle of the principal eigenvector of the covariance,
// folded into (-pi/4, pi/4] as eqs. (26)-(27) allow (the fold swaps the roles of the axes;
// the caller's projection then yields -h, which is the same stiffness by eq. (11)).
double pca_alpha(const std::vector<double>& x, const std::vector<double>& y);

// The paper's algorithm exactly as printed: PCA for alpha, then one FFT per principal
// coordinate (no window, no padding), frequency of the largest bin -> omega_q1, omega_q2
// (eq. 25).
Identified identify_paper(const Record& r, double m_kg);

// The two-peak variant (eqs. 22-23): the two largest peaks of the spectrum of x alone.
Identified identify_two_peak(const Record& r, double m_kg);

struct PreciseOptions {
  int max_iterations = 100;
  bool estimate_damping = true;
  // Fit the (constant) rotation rate too, so a device calibrated while it turns is not
  // biased: rotation splits the modes by about 2 Omega, which a non-rotating model would
  // read as anisoelasticity.
  bool estimate_rate = false;
};

// Our best estimator: maximum-likelihood (output-error least squares) fit of the linear
// model of eq. (9) with isotropic damping, exact zero-order-hold discretisation of the
// applied force, and the initial state as nuisance parameters; started from a windowed,
// zero-padded, interpolated version of the paper's PCA + FFT.  Under white Gaussian
// sensor noise this is efficient (see crlb()).
Identified identify_precise(const Record& r, double m_kg, double kn_nominal_N_per_m,
                            const PreciseOptions& opt = {});

// Cramer-Rao lower bound for h/kn and alpha for a record of the given length, sampling
// rate and white sensor noise (rms, on x and y each), at the true parameters and initial
// state, for the same parameterisation the precise estimator uses.
struct Crlb {
  double h_rel = 0;       // std of h/kn (fraction)
  double alpha_rad = 0;   // std of alpha
  double kn_rel = 0;      // std of kn / kn_true
};
struct TrueRecordSpec {
  double m_kg, kn_N_per_m, h_N_per_m, alpha_rad, Q;
  Eigen::Vector4d u0;     // initial state (m, m/s)
  double fs_Hz;
  std::size_t n_samples;
  double noise_m;
  bool damping_estimated = true;
};
Crlb crlb(const TrueRecordSpec& spec);

}  // namespace gyro
