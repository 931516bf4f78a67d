// TRIM (docs/design.md §5): solve the electrostatic trim for the identified device and
// apply it (V_DC, v_xx, v_yy, v_q); then verify it by a second, short deflect-and-release
// with the feedback voltages and a second identification: a residual mismatch above
// max_residual_h_rel faults.  A trim the solver refuses, or one the electrodes cannot carry
// within the voltage limit, faults instead of being applied clipped.
// Real-time safe but for the entry's solve (once) and the start of the identification.
#pragma once

#include <Eigen/Dense>

#include "gyro/bus/codec.hpp"
#include "gyro/runner/deflect_ramp.hpp"
#include "gyro/runner/procedure.hpp"
#include "gyro/runner/record_phase.hpp"
#include "gyro/runner/runner_config.hpp"
#include "gyro/trim/trim.hpp"

namespace gyro {

// The trim for an identified device, checked: solved at the optimal bias (TrimRefused
// caught: this runs once per state entry, never in the periods after), refused when it
// leaves the tuned stiffness at or below trim_margin_N_per_m or needs more than
// voltage_limit_V on any electrode.  `out` holds the solution even when refused (for
// reports).  Both modes' TRIM use it.
FaultCode solve_checked_trim(const RunnerConfig& cfg, const Identified& id, TrimSolution& out);
// The refusals of a solution already solved (the front end's re-trim at the same bias
// uses it on solve_trim_status's result): k_tuned above the margin and every electrode
// within voltage_limit_V.  Real-time safe.
FaultCode check_trim(const RunnerConfig& cfg, const TrimSolution& t);
// The identified device as the trim solver takes it: the nominal geometry and mass with
// the identified k_n, h and alpha.  Real-time safe.
DeviceParams identified_mechanics(const RunnerConfig& cfg, const Identified& id);

class Trim {
 public:
  // Settle: the trim solved (entry, first period) and applied, held for settle_s.
  // Done: verified, holding the trim until OPERATE (auto_operate or the Operate command).
  enum class Phase : std::uint8_t { Settle, Deflect, Record, Identify, Done };

  explicit Trim(const RunnerConfig& cfg);  // preallocates the verification record
  void reset();
  // One period with a new sample; `id` is CALIBRATE's identification.
  ProcedureStatus update(const Eigen::Vector2d& q_m, const Identified& id, bus::DriveVoltages& drive,
                         RunnerCounters& n);

  Phase phase() const { return clock_.phase(); }
  const TrimSolution& solution() const { return trim_; }
  const Identified& verification() const { return job_.result(); }

 private:
  void deflect(bus::DriveVoltages& drive, RunnerCounters& n);
  void hold(bus::DriveVoltages& drive, RunnerCounters& n) const {
    drive_voltages(drive, trim_.v, cfg_.voltage_limit_V, bus::DriveMode::Excite, n.voltage_clamps);
  }

  const RunnerConfig& cfg_;
  PhaseClock<Phase> clock_{Phase::Settle};
  TrimSolution trim_;
  DeflectRamp ramp_;
  RecordPhase record_;
  IdentificationJob job_;
};

}  // namespace gyro
