// The procedures of front-end mode's states (docs/frontend.md §8), one a state as in the
// sample mode: reset() is the entry, update() runs once a cycle with the telemetry when a
// new one arrived, a ProcedureStatus comes out, and what goes to the front end is queued
// in an FeOutbox.
//   FeCalibrate  Hold at the calibration bias, one capture (deflect_x_m, record_s), the
//                identification; k_n given back the bias's isotropic softening.
//   FeTrim       the checked trim at the optimal bias (solve_checked_trim, as the sample
//                mode), its DcVoltages, the verification capture (verify_deflect_m,
//                verify_record_s) and the residual check.
//   FeOperate    the loop settings (frontend_loops.hpp) and SetMode Run, then every tick
//                the angle and rate (PatternAngleOutput) and the re-trim
//                (RetrimEstimator, folded with solve_trim_status at the same bias).
// Real-time safe but where FeCapture says (a record's transfer) and the entry actions
// (one solve, one set of loop settings); OPERATE's ticks allocate nothing.
#pragma once

#include <cstdint>

#include "gyro/bus/codec.hpp"
#include "gyro/control/frontend_loops.hpp"
#include "gyro/control/pattern_angle.hpp"
#include "gyro/control/retrim.hpp"
#include "gyro/runner/frontend_bus_side.hpp"
#include "gyro/runner/frontend_capture.hpp"
#include "gyro/runner/procedure.hpp"
#include "gyro/runner/runner_config.hpp"
#include "gyro/runner/trim.hpp"

namespace gyro {

class FeCalibrate {
 public:
  enum class Phase : std::uint8_t { Entry, Capture, Done };
  FeCalibrate(const RunnerConfig& cfg, FeCapture& capture);
  void reset(std::uint8_t record_id) {
    phase_ = Phase::Entry;
    id_ = record_id;
  }
  ProcedureStatus update(const bus::FeTelemetry* tm, double t_dev_s, double t_wall_s, FeOutbox& out);
  Phase phase() const { return phase_; }
  // The mechanical device: the identification with k_n given back the bias's softening.
  const Identified& identified() const { return id_mech_; }
  const DriveVoltages& bias() const { return bias_; }

 private:
  const RunnerConfig& cfg_;
  FeCapture& cap_;
  Phase phase_ = Phase::Entry;
  std::uint8_t id_ = 1;
  DriveVoltages bias_{};
  double softening_N_per_m_ = 0;  // -trace(K_e)/2 at the bias (> 0)
  Identified id_mech_;
};

class FeTrim {
 public:
  enum class Phase : std::uint8_t { Entry, Verify, Done };
  FeTrim(const RunnerConfig& cfg, FeCapture& capture);
  void reset(std::uint8_t record_id) {
    phase_ = Phase::Entry;
    id_ = record_id;
  }
  // `id`: CALIBRATE's mechanical identification.
  ProcedureStatus update(const bus::FeTelemetry* tm, const Identified& id, double t_dev_s, double t_wall_s,
                         FeOutbox& out);
  Phase phase() const { return phase_; }
  const TrimSolution& solution() const { return trim_; }
  const Identified& verification() const { return cap_.identified(); }

 private:
  ProcedureStatus enter(const Identified& id, double t_dev_s, double t_wall_s, FeOutbox& out);
  const RunnerConfig& cfg_;
  FeCapture& cap_;
  Phase phase_ = Phase::Entry;
  std::uint8_t id_ = 2;
  TrimSolution trim_;
};

// What FeOperate sends at its entry (for reports).
struct FeLoopSettings {
  double pll_Hz = 0, pll_bandwidth_Hz = 0;
  double a_ref_m = 0;
  LoopGains energy, quadrature;
};

class FeOperate {
 public:
  FeOperate(const RunnerConfig& cfg);
  // `trim`: the applied trim; `mech`: CALIBRATE's mechanical identification (the re-trim
  // folds its corrections into it).
  void reset(const TrimSolution& trim, const Identified& mech);
  // One cycle; `tm` and `dt_s` (device time since the previous telemetry) when a new
  // telemetry arrived.  A refused re-trim is FAULT TrimRefused.
  ProcedureStatus update(const bus::FeTelemetry* tm, double dt_s, double t_dev_s, FeOutbox& out);

  bool started() const { return angle_.started(); }  // the angle has its reference
  double phi_rad() const { return angle_.phi_rad(); }
  double age_s() const { return angle_.age_s(); }  // phi's instant before the telemetry's time
  double rate_rad_s() const { return angle_.rate_rad_s(); }
  double start_device_s() const { return start_dev_s_; }  // the reference's device time (-1: none)
  AngleRateReport report() const;
  const FeLoopSettings& settings() const { return set_; }
  const TrimSolution& trim() const { return trim_; }
  const RetrimEstimator& retrim() const { return est_; }
  double retrim_c_N_per_m() const { return dc_; }  // corrections moved into the trim so far
  double retrim_s_N_per_m() const { return ds_; }
  double amplitude_m() const { return a_m_; }
  double quadrature_effort_V_per_m() const { return u_Q_; }
  std::uint64_t retrims() const { return retrims_; }

 private:
  void enter(FeOutbox& out);
  bool retrim_valid(const bus::FeTelemetry& tm) const;
  FaultCode fold(FeOutbox& out);
  void use_trim();  // the fit's force map, frequency reference and plates' excess for trim_

  const RunnerConfig& cfg_;
  bool entered_ = false;
  TrimSolution trim_;
  DeviceParams mech_;          // CALIBRATE's identification, the geometry and mass nominal
  FeLoopSettings set_;
  PatternAngleOutput angle_;
  RetrimEstimator est_;
  AmplitudeStiffness amplitude_;  // the plates' stiffening at a_ref for the trim in use
  long retrim_every_ = 1, ticks_ = 0;
  double dc_ = 0, ds_ = 0;     // corrections in the trim, N/m
  double start_dev_s_ = -1, a_m_ = 0, u_Q_ = 0;
  double frequency_hold_s_ = 0;  // the PLL settles on a new centre: no frequency samples
  bool retrim_active_ = false;
  std::uint64_t retrims_ = 0;
};

}  // namespace gyro
