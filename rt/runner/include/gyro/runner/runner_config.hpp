// The runner's parameters ([runner] in the configuration file), their validation, and the
// reader of the whole document gyro-rt runs from.
#pragma once

#include <cstddef>
#include <set>
#include <string>
#include <vector>

#include "gyro/bus/bus_config.hpp"
#include "gyro/model/config.hpp"
#include "gyro/model/device.hpp"

namespace gyro {

// Every field but `nominal`, `control_rate_Hz`, `lockstep` and `frontend` is a key of
// [runner] (see runner_table()); those come from [device]/[electrodes], [loop] and
// [frontend].
struct RunnerConfig {
  DeviceParams nominal;              // m, nominal kn and the electrode geometry
  double control_rate_Hz = 200e3;    // [loop]: one sample and one drive frame per period
  double noise_m = 1e-9;             // expected sensor noise (estimator)
  double voltage_limit_V = 20.0;     // no electrode is ever commanded beyond this
  double trim_margin_N_per_m = 0.05; // refuse trims leaving less tuned stiffness (must be > 0)
  double sample_deadline_s = 0.05;   // no valid sample for this long -> FAULT
  // Lockstep: no new sample this long after our last drive -> send that drive again.  The
  // emulator answers a repeated drive by re-sending its last sample (a lost sample) or
  // takes it as the drive it never got (a lost drive), so a lost frame costs one retry,
  // not the deadline.  0: never.
  double lockstep_retry_s = 5e-3;
  // calibration
  double settle_s = 0.5e-3;          // at 0 V before anything (front-end offset)
  double deflect_x_m = 0.1e-6;       // deflect-and-release amplitude
  double ramp_s = 3e-3;              // quasi-static ramp of the deflecting force
  double record_s = 20e-3;           // identification record (alpha std ~ T^-1/2, f ~ T^-3/2)
  double verify_deflect_m = 0.01e-6; // verification record after the trim
  double verify_record_s = 10e-3;
  double max_residual_h_rel = 0.005; // verification: worse -> FAULT
  // operate
  double operate_amplitude_m = 0.15e-6;  // 7.5 % of the 2 um gap (docs/results.md: read-out noise against the plates' stiffening)
  double quiet_s = 3e-3;             // damp residual motion before exciting the pattern
  double quiet_rate_per_s = 3e3;     // ... at this velocity-feedback decay rate
  double energy_rate_per_s = 200.0;  // amplitude loop (eq. 28, sign corrected); 0: off
  // Estimator process noise.  Its model has no Coriolis term (the rate is what we measure),
  // so too low a value biases P and the feedback drags the pattern; too high passes the
  // sensor noise into the feedback.  150 balances both at 1 nm and 300 rad/s (README).
  double estimator_accel_noise_m_per_s2 = 150.0;
  double feedback_rate_per_s = 1e4;  // quadrature loop: ellipticity decay rate
  // Its integral term (gyro/control/control.hpp QuadratureLoop): cancels a frequency
  // split's quadrature so that the split cannot drag the pattern.  The loop's damping is
  // sqrt(feedback_rate / (4 integral_rate)): 0.71 at 5000 with 1e4.
  double quadrature_integral_rate_per_s = 5000.0;
  // The angle read-out's window (gyro/control/angle_readout.hpp): noise falls as its
  // square root; the AngleOutput frames refer to its centre, half of it back.
  double angle_window_s = 2e-3;
  double v_feedback_max_V = 5.0;
  bool auto_operate = true;          // TRIM done -> OPERATE without a command
  // Lockstep: device time stops while the runner does not answer, so the runner waits
  // for its identification (deterministic).  Realtime: it keeps the loop running.
  bool lockstep = true;
  int status_every = 2000;           // periods between Status frames (and on change)
  int angle_every = 200;             // periods between AngleOutput frames
  std::size_t node = 0;              // this node's index in bus.udp_ports (gyro-rt)

  // ---- front-end mode (docs/frontend.md §8; FrontEndRunner) ----
  bus::FrontEndLinkConfig frontend;  // [frontend]: the tick rate, the record, the re-trim rate
  // CALIBRATE's DC bias on every electrode (v_xx = v_yy = v_q = 0); 0 V by default, as
  // docs/frontend.md §8 has it (the capture pulls with one pair of electrodes, §5).  A bias
  // softens the device isotropically (by 4 eps0 t g V^2 / d^3, 2.7 % at 2 V), which the
  // runner adds back to the identified k_n; h and alpha are untouched.
  double calibrate_bias_V = 0.0;
  double transfer_gap_s = 0.05;      // no ISO-TP segment this long: ask for the missing blocks
  int transfer_retries = 3;          // request rounds (and StartCapture repeats) before FAULT
  double capture_start_s = 0.1;      // the capture must show in the telemetry within this
  double fe_energy_crossover_Hz = 10.0;   // energy loop crossover (frontend_loops.hpp)
  // Quadrature loop crossover.  High, because a mismatch turns a quadrature the loop leaves
  // into angle (docs/frontend.md §8).  Under 1000 deg/s a fresh 1 % mismatch drifts the
  // pattern by about Delta_omega^2 Omega / (2 omega_c omega_z) rad/s (~ omega_c^-2) until the
  // re-trim takes it out, and the step itself turns it once by about
  // (Delta_omega/2) cos 2(theta - alpha) times Delta_omega sin 2(alpha - theta) / (omega_c omega_z):
  // up to 0.45 deg at 1 kHz, 0.2 deg at 1.5 kHz.  Limited by the delay of the board's
  // quadrature path (one average and a 2 omega FIR, n/2 + 1 = 14 samples: 38 deg of phase at
  // 1.5 kHz for the paper's device, against 56 deg for the two averages); 2.5 kHz was unstable on our board.  A board whose loop
  // acts on the two averages (delay n) wants 1 kHz.
  double fe_quad_crossover_Hz = 1500.0;
  // Both loops' PI zero at crossover / this.  2 rather than the textbook 4: the integral
  // is what keeps a mismatch's quadrature (and so the angle's drift, ~ 1 / ki) small while
  // the re-trim has not yet taken it out; the quadrature loop keeps about 25 deg of phase
  // margin at 1 kHz with the averages' delay.  Measured on the board: 0.08-0.19 % of the
  // angle after Fig. 11's perturbation against 0.09-0.26 % with 4.
  double fe_loop_zero_ratio = 2.0;
  // SetPll's bandwidth: wide enough to stay locked while a fresh mismatch modulates the
  // pattern's frequency as it turns (50 Hz lost the lock after a 1 % step; 200 Hz held it).
  double fe_pll_bandwidth_Hz = 200.0;
  double angle_bandwidth_Hz = 80.0;       // the angle and rate tracker's poles (pattern_angle.hpp)
  int angle_reference_frames = 20;        // frames tracked before phi's reference (10 ms at 2 kHz)
  // H: H frames after the reference, it is refined once from a quadratic fitted to the
  // raw angles of the H frames before and after it (pattern_angle.hpp; at most
  // angle_reference_frames).  Its error stays in phi for good: ~1.5 / sqrt(2 H + 1) of one
  // frame's noise (H = 10: 0.030 deg rms over seeds 1-4, 20: 0.017 deg), and on the 10 Hz,
  // 200 deg/s sine the fit's own error is 1e-4 deg at H = 10, 2e-3 deg at 20.
  int angle_reference_fit_frames = 20;
  // AngleRate's phi at the telemetry's tick end, extrapolated over the averages' delay
  // (about 0.35 ms), or at the instant the averages describe, stamped with that age
  // (pattern_angle.hpp).  Stamped by default: as the sample mode's AngleOutput, whose phi
  // carries the device time it refers to.  The prediction cannot see a turn within the
  // delay (after a 1 % stiffness step: up to 0.215 deg off over seeds 1-16, against
  // 0.177 deg stamped) and multiplies the rate's noise by it.
  bool angle_predict = false;
  bool retrim = true;                     // OPERATE: move the fitted mismatch into the trim
  double retrim_tau_s = 0.02;             // the fit's time constant (retrim.hpp)
  // Efforts not used after a re-trim: the quadrature loop, its integral reset with the
  // re-trim, settles onto the new trim within a few periods of its 1 kHz crossover.
  double retrim_hold_s = 0.002;
  double retrim_min_h_rel = 1e-5;         // smaller corrections are not sent
  // The pattern's frequency as the fit's second measurement (retrim.hpp): one frequency
  // sample's weight against one effort sample's (0: the effort alone), the mean offset's
  // time constant, and how long after a new PLL centre the frequency is not used (the
  // PLL restarts at its centre and settles in a few 1 / (2 pi bandwidth)).
  double retrim_frequency_weight = 1.0;
  double retrim_mean_tau_s = 1.0;
  double retrim_frequency_hold_s = 0.005;
  // A sudden change of the mismatch (retrim.hpp): the fit forgets its memory when the mean
  // of 4 innovations leaves this many standard errors (0: never).
  double retrim_change_sigma = 6.0;
  // The plates' stiffening at the pattern's amplitude taken off both (orbit_stiffness).
  bool retrim_amplitude_stiffness = true;
  bool retrim_reset_quad = true;          // with each re-trim, SetQuadLoop again (its integral reset)
  double fe_safe_every_s = 0.05;          // IDLE/FAULT: SetMode Safe again this often (wall s)
};

const params::Table<RunnerConfig>& runner_table();

// Throws std::invalid_argument naming the field when a value is outside its range: the
// ranges of runner_table(), the nominal device, and the control rate.
void validate(const RunnerConfig& cfg);

// What gyro-rt runs from: the runner's parameters with the nominal device and the loop
// filled in, the bus, and the loop.
struct RunnerSetup {
  RunnerConfig runner;
  bus::BusConfig bus;
  bus::LoopConfig loop;
  bus::FrontEndLinkConfig frontend;
  double truth_rate_Hz = 100.0;  // DeviceTruth frames a second on the bus (the budget only)
};
// The tables of the runner's file, in order: [device] [electrodes] [rotation] [bus]
// [loop] [frontend] [runner].
std::vector<const params::TableBase*> runner_tables();
// Top-level tables the runner leaves to the other programs.
inline const std::set<std::string> kRunnerSkips{"emulator", "demo", "analyze"};
RunnerSetup read_runner_setup(const params::Document& doc);
// Throws gyro::ConfigError naming file, line (or the --set argument) and field.
RunnerSetup parse_runner_setup(const std::string& text, const std::string& source,
                               const std::vector<params::Override>& overrides = {});
RunnerSetup load_runner_setup(const std::string& path, const std::vector<params::Override>& overrides = {});

}  // namespace gyro
