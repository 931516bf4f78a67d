// The emulated front-end board (docs/frontend.md): the device's plant and the fast loops
// that a real board beside the sensor runs, as a pure library.  No bus, no codec, no
// clock: the caller owns time and calls tick() once per loop period (the bus adapter in
// gyro_emulator maps frames to these methods and back).
//
// One tick is inner_rate / loop_rate inner samples (an integer).  Each inner sample k:
//  1. the plant advances over [t_k, t_k + T_s] with the electrode voltages held
//     (ExponentialIntegrator: exact linear part, Lawson RK4 for the rest, one sub-step of
//     at most 0.35 rad; tests/frontend/test_board checks it against RKF78);
//  2. the read-out at t_k + T_s: the deflection through the read-out chain (offsets and
//     the y pick-off's gain and skew, gyro::ReadoutChain) plus white noise (noise_m rms),
//     the eight capacitances, quantised to capacitance_quantum_fF, clipped just inside the
//     gap (status 0x0001), and x, y from deflection_from_capacitances (gyro_model's, the
//     same read-out as the sample-mode emulator);
//  3. the demodulator and PLL (demodulator.hpp): Cx, Sx, Cy, Sy and E, Q, R, S, L;
//  4. the voltages for the next interval, by mode: Safe or a tripped deadline: all 0 V.
//     Hold: the DC voltages.  Run: the DC voltages plus the loops' feedback (v_x, v_y)
//     with signs (+, +, -, -) on electrodes 1..4 of each axis.  Capture: the DC voltages
//     plus the deflection on the pair of each axis that pulls towards the axis,
//     v sqrt(r |cos axis|) and v sqrt(r |sin axis|) (capture.hpp gives r; at 0 V DC the
//     force eps0 t g v^2 r (cos, sin)/d^2 rises linearly).  Every electrode clamped to
//     +-voltage_limit_V.
//
// The loops (Run), docs/frontend.md §4, each a PI with a clamped effort and conditional
// integration (the integral stops growing while the clamp acts in its direction):
//  - energy: e = a_ref - sqrt(E), u_E (V) = kp e + ki int e dt, |u_E| <= u_E_limit_V;
//  - quadrature: eps = Q/E from the demodulator's quadrature path (one average and a FIR
//    with zeros at +-2 omega_hat: delay n/2 + 1 samples, half the two averages'), u_Q (V/m)
//    = -(kp eps + ki int eps dt), |u_Q| <= u_Q_limit_V_per_m;
//  - synthesis: n = (cos theta, sin theta), theta = 1/2 atan2(S, R), taken with the sign of
//    (Cx, Cy) (the PLL may lock with a phase error of pi, which flips both);
//    (v_x, v_y) = u_E (-sin psi_m) n + u_Q p_m (-sin theta, cos theta), where psi_m is the
//    reference phase at the middle of the hold interval and p_m = n . (C cos psi_m +
//    S sin psi_m) the displacement along n rebuilt from the averages at that instant.
//    Why not the raw x, y of the sample: held over the interval, they lag the displacement
//    by half a sample (9 deg at 20 samples a period), and a force across the pattern that
//    lags the displacement has a part in phase with the velocity, which precesses the
//    pattern like a Coriolis force.  The rebuilt one has no lag and no read-out noise.
//    Then (v_x, v_y) is shaped by trace(G)/2 G^-1, G the force per volt of the DC voltages
//    (docs/frontend.md §2), so that the force G v is the wanted one: along the pattern in
//    phase with the velocity (energy) and across it in phase with the displacement
//    (quadrature), with the mean force per volt.  Unshaped, a trim with A != B (the
//    paper's 10 % device: G_xx / G_yy = 1.6) turns the energy loop's force off the pattern
//    by up to 13 deg, and its part across, in phase with the velocity, precesses the
//    pattern: 12 deg in the 60 ms the energy loop takes to grow it from 10 nm under
//    1000 deg/s, 0.5 deg shaped.
//  The direction's lead: theta from the averages is theta of n samples ago (the two
//  averages' delay), and while the case turns, the pattern in the device frame has moved
//  on by theta_dot D since.  A drive along the old direction then has a part across the
//  pattern in phase with the velocity: the energy loop's force, which balances the
//  damping, drags the pattern with the case, a scale-factor error of about
//  theta_dot D omega / (2 Q) (measured: 0.049 % of the angle at Q = 1e4, 0.011 % at 1e5).
//  So n is turned by theta_dot D, theta_dot from an alpha-beta tracker on each tick's
//  theta (about 20 Hz; its rate's lag on the 10 Hz, 200 deg/s sine leaves < 10 % of it).
//  The loops' integrals run only in Run with electrodes driven; they are reset by their
//  command and on entering Run.
//
// Timing: the telemetry's values are the mean over the tick's K inner samples of the
// averages (demodulator.hpp's tick_averaged()), and they refer to the last sample's time
// minus n + (K - 1)/2 inner samples, n = floor(inner_rate / f_ref) (telemetry_delay_s();
// 347.5 us at 200 kHz and 2 kHz ticks for a 9.5-10 kHz device: two one-period averages in
// cascade, n samples, then the tick's mean).
//
// Real-time: tick() and the setters allocate nothing and throw nothing; the constructor,
// set_rotation() and add_perturbation() (which rebuild the plant) may allocate.
#pragma once

#include <array>
#include <cstdint>
#include <random>
#include <vector>

#include "gyro/frontend/capture.hpp"
#include "gyro/frontend/demodulator.hpp"
#include "gyro/model/integrator.hpp"
#include "gyro/model/plant.hpp"
#include "gyro/model/readout.hpp"

namespace gyro::fe {

// FeTelemetry's status bits (docs/frontend.md §4).  The adapter adds kStatusFaultInjected.
inline constexpr std::uint16_t kStatusClipped = 0x0001;
inline constexpr std::uint16_t kStatusDeadline = 0x0004;
inline constexpr std::uint16_t kStatusPullIn = 0x0008;
inline constexpr std::uint16_t kStatusPllLocked = 0x0010;
inline constexpr std::uint16_t kStatusEnergySaturated = 0x0020;
inline constexpr std::uint16_t kStatusQuadSaturated = 0x0040;
inline constexpr std::uint16_t kStatusRefused = 0x0080;
inline constexpr std::uint16_t kStatusRecordReady = 0x0100;
inline constexpr std::uint16_t kStatusFaultInjected = 0x8000;

enum class Mode : std::uint8_t { Safe = 0, Hold = 1, Run = 2, Capture = 3 };
const char* to_string(Mode m);

struct FrontEndBoardConfig {
  DeviceParams device;
  RotationProfile rotation;
  double inner_rate_Hz = 200e3;  // read-out, demodulation, loops, plant steps
  double loop_rate_Hz = 2e3;     // ticks: one telemetry each
  double noise_m = 1e-9;         // rms position-equivalent read-out noise on x and y
  ReadoutChain readout;          // offsets and the y pick-off, before the noise (readout.hpp)
  double capacitance_quantum_fF = 1e-6;  // read-out quantisation (0: none)
  double voltage_limit_V = 20;   // |V| on any electrode; DC voltages beyond it are refused
  std::uint64_t seed = 1;        // read-out noise
  State u0 = State::Zero();      // initial state (x, y, xdot, ydot); the emulator's x0_m
  // PLL: the centre and bandwidth until the first SetPll (centre 0: the device's
  // mechanical natural frequency sqrt(kn/m)/2pi).
  double pll_centre_Hz = 0;
  double pll_bandwidth_Hz = 200;
  double pll_min_centre_Hz = 1000;  // lowest centre SetPll accepts (sizes the average)
  DemodOptions demod;
  // Turn the drive's direction by theta_dot times the averages' delay (see "The
  // direction's lead" above).  Off only to measure what it removes.
  bool drive_lead = true;
  double u_E_limit_V = 1.0;            // energy loop's effort clamp
  double u_Q_limit_V_per_m = 1e7;      // quadrature loop's effort clamp (1 V at 0.1 um)
  double max_record_s = 0.2;           // longest capture record (reserved at start)
  CaptureTiming capture;               // until the first SetCaptureTiming
  ExponentialIntegratorOptions integrator{0.35, 1e-4};
};

// One tick's telemetry: FeTelemetry's values (docs/frontend.md §4) before encoding.
struct Telemetry {
  std::uint64_t tick = 0;            // ticks done (the adapter's seq is its low 16 bits)
  std::uint16_t status = 0;
  std::uint64_t device_time_ns = 0;  // end of the tick
  double Cx_m = 0, Sx_m = 0, Cy_m = 0, Sy_m = 0;
  double omega_rad_s = 0;            // the PLL's frequency
  double u_E_V = 0;
  double u_Q_V_per_m = 0;
  Mode mode = Mode::Safe;
  CapturePhase capture_phase = CapturePhase::Idle;
  std::uint8_t record_id = 0;        // of the last capture
};

struct BoardStats {
  std::uint64_t ticks = 0, inner_samples = 0;
  std::uint64_t refused = 0;           // settings refused
  std::uint64_t voltages_clamped = 0;  // electrode values clamped to voltage_limit_V
  std::uint64_t clipped_samples = 0;   // read-out samples with a clipped channel
  std::uint64_t pull_ins = 0;          // the mass reached the gap (held at the stop)
  std::uint64_t integrator_errors = 0; // non-finite state (reset to rest)
  std::uint64_t captures = 0, records = 0;
};

class FrontEndBoard {
 public:
  // Throws std::invalid_argument on a configuration that cannot run (inner_rate /
  // loop_rate not an integer, rates <= 0, a limit <= 0 ...).
  explicit FrontEndBoard(const FrontEndBoardConfig& cfg);

  // One loop period; returns its telemetry.  Real-time safe.
  Telemetry tick();
  // The telemetry of the last tick (before the first: the initial state), without
  // advancing.  Real-time safe.
  Telemetry current_telemetry() const;

  // --- settings (FeCommand and DcVoltages, docs/frontend.md §4) -----------------------
  // Each returns false for a refused setting (arguments not finite or out of range):
  // nothing changes and the next telemetry carries kStatusRefused.  Real-time safe.
  bool set_mode(Mode m);  // Safe, Hold or Run (a capture in progress is abandoned)
  bool set_energy_loop(double a_ref_m, double kp_V_per_m, double ki_V_per_m_s);  // a_ref 0: off
  bool set_quad_loop(bool on, double kp_V_per_m, double ki_V_per_m_s);
  bool set_pll(double centre_Hz, double bandwidth_Hz);
  bool set_capture_timing(double settle_s, double ramp_s, double hold_s);
  // record_id 1..255, 0 <= v_defl_V <= voltage_limit_V, record_s in (0, max_record_s].
  bool start_capture(std::uint8_t record_id, double v_defl_V, double axis_rad, double record_s);
  bool set_dc_voltages(const std::array<double, 8>& V);  // x1..x4, y1..y4; |V| <= limit
  // The adapter's watchdog: while tripped every electrode is at 0 V (kStatusDeadline).
  void set_deadline_tripped(bool tripped) { tripped_ = tripped; }
  // A refusal found by the caller (a frame that does not decode as a valid command).
  void note_refused() { refused_pending_ = true; ++stats_.refused; }

  // --- the capture record --------------------------------------------------------------
  bool record_ready() const { return capture_.ready(); }
  const std::vector<float>& record_xy() const { return capture_.xy(); }  // x0, y0, x1, ...
  const RecordHeader& record_header() const { return capture_.header(); }
  std::uint8_t record_id() const { return capture_.record_id(); }
  // The transfer is done: Transfer -> Hold, loops off.  The data stay readable (for
  // RequestBlocks) until the next capture starts.
  void record_consumed();

  // --- truth and the device (emulator only; not real-time) -----------------------------
  // The plant's pattern angle at true_pattern_time_s(), unwrapped: the principal axis of
  // the orbit averaged over one carrier period centred on that instant (AveragedPattern,
  // with the inertial velocity), not eq. (4) on one state: eq. (4) is exact only for a
  // free isotropic oscillator, and on a device with a frequency split or the loops'
  // forces it carries a twice-per-cycle ripple that a tick-rate reading turns into noise
  // (0.05 deg after a 1 % mismatch).  A centred window needs half a period after the
  // instant, so the truth is that of the latest tick end at least truth_delay_samples()
  // back: the previous tick's end whenever a tick is longer than that (2 kHz ticks at
  // 200 kHz: 100 samples against 16).  Before the first such tick end: eq. (4) at time 0.
  double true_pattern_angle_rad() const { return truth_value_rad_; }
  double true_pattern_time_s() const { return static_cast<double>(truth_k_) / cfg_.inner_rate_Hz; }
  std::uint64_t true_pattern_time_ns() const { return sample_ns(truth_k_); }
  // -int Omega dt, Omega and the window's semi-major axis at the same instant.
  double true_pattern_ideal_rad() const { return truth_ideal_rad_; }
  double true_pattern_Omega_rad_s() const { return truth_Omega_rad_s_; }
  double true_pattern_amplitude_m() const { return truth_a_m_; }
  std::size_t truth_delay_samples() const { return truth_window_.delay_samples(); }
  // The truth at any instant of the last n inner samples (up to truth_delay_samples()
  // before now), as above but for every sample: for comparing an angle stamped with the
  // instant its telemetry describes (AngleRate's age).  Off until enabled: it evaluates
  // the window every inner sample.  enable_truth_history allocates (configure time);
  // true_pattern_angle_at_rad interpolates between samples, NaN outside the span.
  void enable_truth_history(std::size_t n_samples);
  double true_pattern_angle_at_rad(double t_s) const;
  double ideal_angle_rad() const { return rot_.ideal_angle(device_time_s()); }  // -int Omega dt
  double ideal_angle_at_rad(double t_s) const { return rot_.ideal_angle(t_s); }  // (the current profile's)
  double Omega_rad_s() const { return rot_.profile().rate(device_time_s()); }
  double amplitude_m() const;     // semi-major axis of the plant's orbit
  Orbit true_orbit() const;       // the orbit now, eq. (4) on the state (with its ripple)
  double device_time_s() const { return static_cast<double>(k_) / cfg_.inner_rate_Hz; }
  std::uint64_t device_time_ns() const { return sample_ns(k_); }
  bool add_perturbation(double delta_h_rel, double delta_alpha_rad);
  bool set_rotation(const RotationProfile& rot);

  // --- inspection -------------------------------------------------------------------------
  const FrontEndBoardConfig& config() const { return cfg_; }
  const Plant& plant() const { return plant_; }
  const State& state() const { return u_; }
  const ElectrodeVoltages& applied_voltages() const { return applied_; }
  const std::array<double, 8>& dc_voltages() const { return dc_; }
  const Demodulator& demodulator() const { return demod_; }
  Mode mode() const { return capture_.active() ? Mode::Capture : mode_; }
  CapturePhase capture_phase() const { return capture_.phase(); }
  double telemetry_delay_s() const { return demod_.tick_delay_s(); }
  int inner_per_tick() const { return inner_per_tick_; }
  const BoardStats& stats() const { return stats_; }
  // Effective frequency of the plant at rest for the DC voltages applied (rad/s): the mean
  // of the stiffness's eigenvalues, mechanical plus electrostatic, over m.
  double omega_eff_rad_s() const;

 private:
  struct PiLoop {
    double kp = 0, ki = 0, integral = 0;
    bool saturated = false;
    double update(double error, double dt_s, double limit);
  };
  void inner_sample();
  std::uint64_t sample_ns(std::uint64_t k) const;  // inner sample k's device time
  void update_truth();  // each inner sample: the truth at a tick's end, when its window is whole
  void update_lead();   // the drive direction's lead for the next tick
  void advance_plant();
  Eigen::Vector2d read_out();
  void next_voltages(const Eigen::Vector2d& q_m, const Averaged& a);
  Eigen::Vector2d loop_feedback(const Averaged& a);
  void apply(Eigen::Vector2d v_V, double defl_fraction);  // v: the loops' (v_x, v_y)
  bool refuse();
  static Eigen::Matrix2d feedback_shape(const ElectrodeGeometry& el, const std::array<double, 8>& V);
  void enter_run();
  void rebuild_plant();
  std::uint16_t status_bits() const;

  FrontEndBoardConfig cfg_;
  int inner_per_tick_ = 1;
  double dt_s_;
  DeviceParams dev_;
  RotationHistory rot_;
  Plant plant_;
  ExponentialIntegrator integ_;
  State u_;
  std::uint64_t k_ = 0;  // inner samples done; device time k_ / inner_rate
  Demodulator demod_;
  Capture capture_;
  Mode mode_ = Mode::Safe;
  std::array<double, 8> dc_{};  // DC voltages, x1..x4, y1..y4
  Eigen::Matrix2d fb_shape_ = Eigen::Matrix2d::Identity();  // trace(G)/2 G^-1 of dc_
  ElectrodeVoltages applied_{};
  bool tripped_ = false;
  // loops
  double a_ref_m_ = 0;
  bool quad_on_ = false;
  PiLoop energy_, quad_;
  double u_E_ = 0, u_Q_ = 0;
  // the direction's lead: the tick-rate tracker of theta and the turn it gives n
  double lead_theta_ = 0, lead_rate_rad_s_ = 0, lead_cos_ = 1, lead_sin_ = 0;
  bool lead_started_ = false;
  // capture deflection
  double defl_V_ = 0, defl_axis_rad_ = 0;
  // per-tick flags
  bool refused_pending_ = false, tick_clipped_ = false, tick_pull_in_ = false;
  bool tick_E_sat_ = false, tick_Q_sat_ = false;
  bool at_stop_ = false;
  PatternAngleTracker truth_angle_;     // the window's centre angle, unwrapped
  AveragedPattern truth_window_;        // the plant's orbit over one period (update_truth)
  double truth_omega_rad_s_ = 0;        // omega_eff at the tick's start
  double truth_value_rad_ = 0, truth_a_m_ = 0, truth_ideal_rad_ = 0, truth_Omega_rad_s_ = 0;
  std::uint64_t truth_k_ = 0;           // the inner sample (tick end) the truth refers to
  std::vector<double> truth_hist_;      // enable_truth_history: the truth at sample hist_k_ - j, ring
  std::size_t hist_head_ = 0, hist_n_ = 0;
  std::uint64_t hist_k_ = 0;            // the sample of the newest entry
  PatternAngleTracker hist_angle_;
  bool hist_started_ = false;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
  BoardStats stats_;
};

}  // namespace gyro::fe
