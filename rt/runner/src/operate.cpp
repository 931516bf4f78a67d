#include "gyro/runner/operate.hpp"

#include <algorithm>
#include <cmath>

namespace gyro {

namespace {
// The read-out's window in samples, odd so that its centre is a sample.
std::size_t odd_periods(double s, double rate_Hz) {
  const auto n = static_cast<std::size_t>(std::max(1.0, std::round(s * rate_Hz)));
  return n % 2 == 1 ? n : n + 1;
}

// The quadrature loop's ring holds the longest period a trim can leave (the tuned
// stiffness at its margin); the integral's skew stiffness stays below 10 % of kn (a split
// beyond that is not a trimmed device's).
QuadratureLoopConfig quadrature_config(const RunnerConfig& c) {
  const double gamma1 = QuadratureFeedback::for_decay_rate(c.nominal.m_kg, c.feedback_rate_per_s,
                                                           c.operate_amplitude_m).gamma1;
  return {.dt_s = 1.0 / c.control_rate_Hz,
          .min_omega_rad_per_s = std::sqrt(c.trim_margin_N_per_m / c.nominal.m_kg),
          .gamma1 = gamma1,
          .integral_rate_per_s = c.quadrature_integral_rate_per_s,
          .integral_limit_m2_per_s = 0.1 * c.nominal.kn_N_per_m / gamma1};
}
}  // namespace

// Configure time: the quadrature loop's and the read-out's rings are allocated here.
Operate::Operate(const RunnerConfig& cfg)
    : cfg_(cfg),
      ramp_(cfg.ramp_s, cfg.control_rate_Hz),
      quad_(quadrature_config(cfg)),
      readout_(AngleReadoutConfig{.dt_s = 1.0 / cfg.control_rate_Hz,
                                  .window_periods = odd_periods(cfg.angle_window_s, cfg.control_rate_Hz)}) {}

void Operate::reset(const TrimSolution& trim) {
  clock_.enter(Phase::Entry);
  ff_ = trim.v;
  k_tuned_N_per_m_ = trim.k_tuned_N_per_m;
  omega_eff_ = std::sqrt(k_tuned_N_per_m_ / cfg_.nominal.m_kg);
}

// The entry action, in the state's first period: the estimator starts from that period's
// sample, at rest.
void Operate::enter_operate(const Eigen::Vector2d& q_m) {
  const double m = cfg_.nominal.m_kg;
  // The quadrature force comes from quad_ (the averaged P, with the integral), given to
  // the controller as an extra force: its own instantaneous eq. (13) stays off.
  ctl_ = DualStageController(DualStageConfig{
      .el = cfg_.nominal.el, .feedforward = ff_, .feedback = false, .quadrature = {},
      .v_feedback_max_V = cfg_.v_feedback_max_V});
  est_ = StateEstimator({.omega_rad_per_s = omega_eff_, .dt_s = 1.0 / cfg_.control_rate_Hz, .m_kg = m,
                         .noise_m = std::max(cfg_.noise_m, 1e-12),
                         .accel_noise_m_per_s2 = cfg_.estimator_accel_noise_m_per_s2});
  est_.reset(State(q_m.x(), q_m.y(), 0, 0));
  phi_device_s_ = -1;
  energy_ = EnergyController{omega_eff_, EnergyController::energy_for_amplitude(omega_eff_, cfg_.operate_amplitude_m),
                             cfg_.energy_rate_per_s};
  F_prev_.setZero();
  clock_.enter(Phase::Quiet);
}

ProcedureStatus Operate::update(const Eigen::Vector2d& q_m, double t_dev_s, bus::DriveVoltages& drive,
                                RunnerCounters& n) {
  const double m = cfg_.nominal.m_kg;
  clock_.begin_period();
  if (clock_.phase() == Phase::Entry) enter_operate(q_m);  // ... and this period is Quiet's first
  est_.update(q_m, F_prev_);
  Eigen::Vector2d F = Eigen::Vector2d::Zero();
  switch (clock_.phase()) {
    case Phase::Entry: break;  // not reached: the entry moved on to Quiet
    case Phase::Quiet:
      F = -2.0 * m * cfg_.quiet_rate_per_s * est_.state().tail<2>();
      if (clock_.n() + 1 >= periods(cfg_.quiet_s, cfg_.control_rate_Hz)) clock_.enter(Phase::Excite);
      break;
    case Phase::Excite: F = excite(t_dev_s); break;
    case Phase::Run: break;
  }
  DriveVoltages v = ff_;
  if (clock_.phase() == Phase::Run) {
    // Both laws on the state at the centre of the hold the force acts over (mid_hold).
    const State u = est_.mid_hold();
    const Eigen::Vector2d Fe = cfg_.energy_rate_per_s > 0 ? energy_.force(u, m) : Eigen::Vector2d::Zero();
    ctl_.update(u, v, quad_.update(u) + Fe);
    read_angle(q_m, t_dev_s);
  } else {
    force_to_feedback_voltages(cfg_.nominal.el, ff_, F, v.v_x, v.v_y);
  }
  drive_voltages(drive, v, cfg_.voltage_limit_V, bus::DriveMode::Operate, n.voltage_clamps);
  F_prev_ = feedback_force_map(cfg_.nominal.el, v) * Eigen::Vector2d(v.v_x, v.v_y);
  clock_.end_period();
  return {};
}

// The angle from the measured deflection (not the estimate: its noise is the
// estimator's, amplified), stamped with the device time of the window's centre.
void Operate::read_angle(const Eigen::Vector2d& q_m, double t_dev_s) {
  if (readout_.update(q_m) != AngleReadoutStatus::Ok || !readout_.ready()) return;
  phi_rad_ = readout_.phi_rad();
  phi_device_s_ = t_dev_s - static_cast<double>(readout_.delay_periods()) / cfg_.control_rate_Hz;
  a_m_ = readout_.a_m();
  b_m_ = readout_.b_m();
}

// Deflect along x to the operating amplitude; at the release the pattern starts along x
// and φ counts from 0.
Eigen::Vector2d Operate::excite(double t_dev_s) {
  Eigen::Vector2d F(k_tuned_N_per_m_ * cfg_.operate_amplitude_m * ramp_.fraction(clock_.n()), 0.0);
  if (ramp_.released(clock_.n())) {
    readout_.reset(omega_eff_, 0.0);
    quad_.reset(omega_eff_);
    release_device_s_ = t_dev_s;
    F.setZero();
    clock_.enter(Phase::Run);
  }
  return F;
}

}  // namespace gyro
