// Offline studies on the device model: simulated calibration records and the Fig. 11
// scenarios.  Used by gyro-sim, the tests and the benchmarks (one code path).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "gyro/control/control.hpp"
#include "gyro/identification/identification.hpp"
#include "gyro/model/integrator.hpp"
#include "gyro/model/readout.hpp"
#include "gyro/trim/trim.hpp"

namespace gyro::sim {

// Which integrator steps the plant.  Both integrate Plant::derivatives; Rkf78 is the
// error-controlled reference (the emulator's), Exponential the fast one (exact linear part
// + Lawson RK4, gyro/model/integrator.hpp).
enum class Integration { Exponential, Rkf78 };

// Paper's identification setup: 10 ms at 1 MHz (10001 samples, t = 0:1e-6:0.01, which
// reproduces the paper's figures; see README), 0.1 um initial x deflection.
struct RecordSpec {
  double T_s = 10e-3;
  double fs_Hz = 1e6;
  State u0 = State(0.1e-6, 0, 0, 0);
  const EnergyController* energy = nullptr;  // energy-compensating controller (ideal force)
  bool electrostatics = false;               // electrodes grounded during the record
  DriveVoltages bias{};                      // if electrostatics: held voltages
  Integration integration = Integration::Exponential;
  double rate_rad_per_s = 0;                 // the device turns at this constant rate
};
Record simulate_record(const DeviceParams& p, const RecordSpec& spec,
                       IntegratorOptions io = {});
void add_white_noise(Record& r, double sigma_m, std::uint64_t seed);

enum class Case { a, b, c, d, e, f };
const char* case_name(Case c);
const char* case_title(Case c);

struct ScenarioSpec {
  DeviceParams device;          // mechanical device incl. in-run perturbation
  RotationProfile rotation;
  DriveVoltages feedforward;    // V_DC and trim
  bool feedback = false;
  QuadratureFeedback quadrature;
  double v_feedback_max_V = 5.0;
  double T_s = 10e-3;
  double control_rate_Hz = 1e6;
  State u0 = State(0.1e-6, 0, 0, 0);
  int trace_every = 10;         // keep every n-th control period in the trace
  Integration integration = Integration::Exponential;
};

struct ScenarioTrace {
  std::vector<double> t_s, x_m, y_m, phi_rad, ideal_rad, b_m;
};
struct ScenarioResult {
  double phi_end_rad = 0, ideal_end_rad = 0;
  double omega_eff = 0;  // readout frequency sqrt(k_tuned / m)
  double max_abs_b_m = 0;
  StepStatus status = StepStatus::Ok;
  long integrator_steps = 0;
  ScenarioTrace trace;
};
ScenarioResult run_scenario(const ScenarioSpec& s, IntegratorOptions io = {});

// The paper's Fig. 11 setting.
struct PaperSetup {
  double h_rel = 0.10, alpha_deg = 10.0;
  double perturb_h_rel = 0.01, perturb_alpha_deg = 30.0;  // the further 1 % (axis: ours)
  double rate_rad_per_s = 300.0;                          // not given in the paper: ours
  double feedback_rate_per_s = 1.0e4;                     // ellipticity decay rate (gain window: README)
};
ScenarioSpec fig11_case(Case c, const PaperSetup& ps, const TrimSolution& trim);

}  // namespace gyro::sim
