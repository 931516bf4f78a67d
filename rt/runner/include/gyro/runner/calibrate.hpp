// CALIBRATE (docs/design.md §5): settle at 0 V and take the front end's zero, pull the mass
// along x with electrodes x1, x2 (deflect-and-release), record the free vibration and
// identify it (k_n, h, α, Q, and the rate the device turns at).
// Real-time safe but for start of the identification (one copy of the record).
#pragma once

#include <Eigen/Dense>

#include "gyro/bus/codec.hpp"
#include "gyro/runner/deflect_ramp.hpp"
#include "gyro/runner/procedure.hpp"
#include "gyro/runner/record_phase.hpp"
#include "gyro/runner/runner_config.hpp"

namespace gyro {

class Calibrate {
 public:
  enum class Phase : std::uint8_t { Settle, Deflect, Record, Identify };

  explicit Calibrate(const RunnerConfig& cfg);  // preallocates the record
  // Entry: settle at 0 V, averaging the front end's zero from scratch.
  void reset();
  // One period with a new sample.  q_raw_m is the front end's deflection before the zero
  // is removed; `offset_m` (the front end's zero) is set at the end of the settle.
  ProcedureStatus update(const Eigen::Vector2d& q_raw_m, Eigen::Vector2d& offset_m, bus::DriveVoltages& drive,
                         RunnerCounters& n);

  Phase phase() const { return clock_.phase(); }
  const Identified& identified() const { return job_.result(); }
  const Record& record() const { return record_.record(); }

 private:
  void settle(const Eigen::Vector2d& q_raw_m, Eigen::Vector2d& offset_m, bus::DriveVoltages& drive);
  void deflect(bus::DriveVoltages& drive, RunnerCounters& n);

  const RunnerConfig& cfg_;
  double V2_full_;  // V^2 on x1, x2 that holds the mass at deflect_x_m
  PhaseClock<Phase> clock_{Phase::Settle};
  Eigen::Vector2d acc_ = Eigen::Vector2d::Zero();
  DeflectRamp ramp_;
  RecordPhase record_;
  IdentificationJob job_;
};

}  // namespace gyro
