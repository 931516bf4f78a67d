// gyro-hil accuracy's runs: calibrate -> trim -> operate in process, the runner and the
// emulator in lockstep over a memory bus, on a fake wall clock that follows the device
// time (so the record transfer's pacing costs what it costs in real time).  Front-end
// mode: FrontEndRunner and FrontEndEmulator (the board); sample mode: Runner and
// Emulator.  A third node listens to the angle frames (AngleRate, AngleOutput) and to
// every frame for the bus load; the truth is the plant's pattern angle, read from the
// emulator after every tick (front end: FrontEndBoard::true_pattern_angle_rad) or every
// period (sample mode: the same orbit of the state with the inertial velocity, at the
// trimmed device's mean frequency).  Deterministic: the same configuration gives the same
// figures.  Not real-time code: it allocates and may throw.
#pragma once

#include <string>
#include <vector>

#include "gyro/emulator/emulator_config.hpp"
#include "gyro/runner/runner_config.hpp"

namespace gyro::hil {

// What one run does after the runner enters OPERATE.  Times count from the angle's
// reference (the runner's operate_start_device_s: the sample mode's release, the front
// end's first frame with a pattern).
struct AccuracyCase {
  double operate_s = 1.0;          // device seconds of OPERATE after the reference
  double perturb_h_rel = 0.01;     // AddPerturbation at perturb_at_s (0: none) ...
  double perturb_alpha_deg = 30;   // ... on this axis
  double perturb_at_s = 0.5;
  double drift_h_rel_per_s = 0;    // front end: h grows at this rate (a perturbation a tick) ...
  double drift_alpha_deg = 30;     // ... on this axis ...
  double drift_from_s = 0, drift_to_s = 0;  // ... between these times
  double skip_s = 10e-3;           // max |phi - truth| over the frames after this
  double u_Q_window_s = 0.5;       // front end: rms of u_Q over this at the drift's start and end
  double limit_wall_s = 600;       // a run that takes longer fails
  double series_every_s = 5e-3;    // the result's time series
  // Front end: every tick's telemetry as the runner received it, the truth at the tick's
  // end and -int Omega dt, and every AngleRate, as CSV (empty: none).  For replaying the
  // angle read-out offline: the tracker does not act on the board.
  std::string frames_csv;
};

struct AccuracyResult {
  std::string mode;  // "frontend" | "sample"
  std::vector<std::string> states;
  std::string fault = "none", fault_reason;
  bool operated = false;            // reached the reference and ran operate_s in OPERATE
  double h_rel_pct = 0, alpha_deg = 0;  // identified
  double operate_start_s = -1;      // device time of the reference
  double end_s = 0;                 // device time of the last angle frame used
  std::size_t frames = 0;           // angle frames compared with the truth
  double ideal_deg = 0, phi_deg = 0;  // -int Omega dt and phi at the end, from the reference
  double angle_err_deg = 0, angle_err_pct = 0;  // phi - ideal there, and as % of |ideal|
  double max_err_deg = 0, max_err_at_s = 0;     // max |phi - truth| after skip_s
  double truth_err_deg = 0;         // truth - ideal at the end (the device's own drag)
  double frames_per_s = 0, bus_load = 0;  // OPERATE's traffic; load at [bus]'s bit rates
  double wall_s = 0;
  // Front end, over u_Q_window_s at the drift's start and end: u_Q's rms (V/m, noise
  // included), the amplitude of its sin 2theta / cos 2theta part (V/m), and the mismatch
  // that part balances (G u_Q = -h sin 2(theta - alpha): G amplitude / k_n, in % of k_n).
  double u_Q_rms_start = 0, u_Q_rms_end = 0, u_Q_amp_start = 0, u_Q_amp_end = 0;
  double h_seen_start_pct = 0, h_seen_end_pct = 0;
  std::uint64_t retrims = 0;
  // Every series_every_s from the reference: t (s), phi - truth and truth - ideal (deg).
  std::vector<double> series_t_s, series_phi_err_deg, series_drag_deg;
};

// The configuration a run uses: the file with `sets`, lockstep, the mode's link.
struct AccuracySetup {
  emu::EmulatorConfig emu;
  RunnerConfig runner;
};
AccuracySetup accuracy_setup(const std::string& cfg_path, const std::vector<std::string>& sets, bool frontend);

AccuracyResult run_frontend_accuracy(const AccuracySetup& s, const AccuracyCase& c);
AccuracyResult run_sample_accuracy(const AccuracySetup& s, const AccuracyCase& c);

}  // namespace gyro::hil
