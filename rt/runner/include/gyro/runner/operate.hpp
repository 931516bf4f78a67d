// OPERATE (docs/design.md §5): on the trimmed device, quiet the residual motion (velocity
// feedback from the estimator), excite the pattern along x (deflect-and-release with the
// feedback voltages), then run the dual-stage loop (trim feedforward + the quadrature loop
// on the carrier-averaged P, with its integral) with the amplitude loop, and read the
// precession angle φ from the release by demodulation (AngleReadout), not from one
// instant of the estimate.  Real-time safe: the constructor allocates the read-out's and
// the quadrature loop's rings (configure time); the entry and the periods do not allocate.
#pragma once

#include <Eigen/Dense>

#include "gyro/bus/codec.hpp"
#include "gyro/control/angle_readout.hpp"
#include "gyro/control/control.hpp"
#include "gyro/control/estimator.hpp"
#include "gyro/model/readout.hpp"
#include "gyro/runner/deflect_ramp.hpp"
#include "gyro/runner/procedure.hpp"
#include "gyro/runner/runner_config.hpp"
#include "gyro/trim/trim.hpp"

namespace gyro {

class Operate {
 public:
  // Entry: the first period builds the controllers from the trim and that period's sample.
  enum class Phase : std::uint8_t { Entry, Quiet, Excite, Run };

  explicit Operate(const RunnerConfig& cfg);
  // `trim` is the applied trim solution (feedforward voltages and tuned stiffness).
  void reset(const TrimSolution& trim);
  // One period with a new sample; t_dev_s is its device time.  `finished` is never set
  // (OPERATE runs until a command or a fault); `released` in the status below.
  ProcedureStatus update(const Eigen::Vector2d& q_m, double t_dev_s, bus::DriveVoltages& drive, RunnerCounters& n);

  Phase phase() const { return clock_.phase(); }
  bool running() const { return clock_.phase() == Phase::Run; }  // the pattern is free
  // φ is valid: running, and the read-out's window is full (angle_window_s after the release).
  bool angle_valid() const { return running() && readout_.ready(); }
  double release_device_s() const { return release_device_s_; }  // -1: not yet
  double phi_rad() const { return phi_rad_; }  // precession angle since the release, at phi_device_s()
  // The device time φ, a and b refer to: the read-out window's centre, half a window
  // before the newest sample (-1: not yet valid).
  double phi_device_s() const { return phi_device_s_; }
  double a_m() const { return a_m_; }
  double b_m() const { return b_m_; }
  const QuadratureLoop& quadrature() const { return quad_; }

 private:
  void enter_operate(const Eigen::Vector2d& q_m);
  Eigen::Vector2d excite(double t_dev_s);
  void read_angle(const Eigen::Vector2d& q_m, double t_dev_s);

  const RunnerConfig& cfg_;
  PhaseClock<Phase> clock_{Phase::Entry};
  DriveVoltages ff_{};      // the trim's feedforward voltages
  double k_tuned_N_per_m_ = 0;
  double omega_eff_ = 0;    // sqrt(k_tuned / m): the trimmed device's frequency
  DeflectRamp ramp_;
  DualStageController ctl_;
  StateEstimator est_;
  QuadratureLoop quad_;     // allocated here, restarted at the release
  AngleReadout readout_;    // allocated here, restarted at the release
  EnergyController energy_;
  Eigen::Vector2d F_prev_ = Eigen::Vector2d::Zero();  // feedback force held since the last sample
  double release_device_s_ = -1;
  double phi_rad_ = 0, phi_device_s_ = -1, a_m_ = 0, b_m_ = 0;
};

}  // namespace gyro
