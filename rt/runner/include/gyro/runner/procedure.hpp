// What the runner's procedures (Calibrate, Trim, Operate: one per state of the state
// machine, docs/design.md §5) have in common: the status they return each period, the
// clock of their phases, and writing the electrode drive within the voltage limit.
// PX4 style: each procedure is a class with reset() (its entry), update() once per period
// with a new sample (the period dt is the control period, fixed at configure), and a
// status struct out.  Real-time safe: no allocation, no exceptions, no locks.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "gyro/bus/codec.hpp"
#include "gyro/control/control.hpp"
#include "gyro/runner/runner_status.hpp"

namespace gyro {

// One period's outcome.  The runner makes the transitions; a procedure only says why.
struct ProcedureStatus {
  FaultCode fault = FaultCode::None;  // != None: go to FAULT with this code
  bool finished = false;              // the procedure is done (this period)
  bool recorded = false;              // the identification record is complete (this period)
  bool identified = false;            // a new identification result (IdentifiedParams due)
  bool trim_applied = false;          // TRIM: the trim solution is now applied
  bool waited_for_identification = false;  // lockstep: this period blocked on the worker
};

// A duration in whole control periods (at least one).
inline long periods(double s, double fs_Hz) { return std::max(1L, std::lround(s * fs_Hz)); }

// The phase a procedure is in and how many periods it has already spent there.  A phase
// entered during a period starts counting at the next one (n() == 0 there), so "n() + 1 >=
// periods(T)" ends a phase after exactly that many periods of its own.
template <class Phase>
class PhaseClock {
 public:
  explicit PhaseClock(Phase p) { enter(p); }
  void enter(Phase p) {
    phase_ = p;
    n_ = 0;
    entered_ = true;
  }
  Phase phase() const { return phase_; }
  long n() const { return n_; }
  void begin_period() { entered_ = false; }
  void end_period() {
    if (!entered_) ++n_;
  }

 private:
  Phase phase_;
  long n_ = 0;
  bool entered_ = false;
};

// All electrodes at 0 V, mode Safe: what every state that is not driving the device sends.
void drive_safe(bus::DriveVoltages& d);
// The voltage set v (bias, trim, feedback) as the eight electrode voltages: non-finite
// values become 0 V and anything beyond +-limit_V is clamped and counted in `clamps`.
void drive_voltages(bus::DriveVoltages& d, const DriveVoltages& v, double limit_V, bus::DriveMode mode,
                    std::uint64_t& clamps);

}  // namespace gyro
