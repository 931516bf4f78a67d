#include "gyro/runner/operate.hpp"

#include <algorithm>
#include <cmath>

namespace gyro {

Operate::Operate(const RunnerConfig& cfg) : cfg_(cfg), ramp_(cfg.ramp_s, cfg.control_rate_Hz) {}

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
  ctl_ = DualStageController(DualStageConfig{
      .el = cfg_.nominal.el, .feedforward = ff_, .feedback = true,
      .quadrature = QuadratureFeedback::for_decay_rate(m, cfg_.feedback_rate_per_s, cfg_.operate_amplitude_m),
      .v_feedback_max_V = cfg_.v_feedback_max_V});
  est_ = StateEstimator({.omega_rad_per_s = omega_eff_, .dt_s = 1.0 / cfg_.control_rate_Hz, .m_kg = m,
                         .noise_m = std::max(cfg_.noise_m, 1e-12),
                         .accel_noise_m_per_s2 = cfg_.estimator_accel_noise_m_per_s2});
  est_.reset(State(q_m.x(), q_m.y(), 0, 0));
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
    const Eigen::Vector2d Fe = cfg_.energy_rate_per_s > 0 ? energy_.force(est_.state(), m) : Eigen::Vector2d::Zero();
    ctl_.update(est_.state(), v, Fe);
    const Orbit o = orbit(est_.state(), omega_eff_);
    phi_rad_ = phi_.update(o.phi_rad);
    a_m_ = o.a_m;
    b_m_ = o.b_m;
  } else {
    force_to_feedback_voltages(cfg_.nominal.el, ff_, F, v.v_x, v.v_y);
  }
  drive_voltages(drive, v, cfg_.voltage_limit_V, bus::DriveMode::Operate, n.voltage_clamps);
  F_prev_ = feedback_force_map(cfg_.nominal.el, v) * Eigen::Vector2d(v.v_x, v.v_y);
  clock_.end_period();
  return {};
}

// Deflect along x to the operating amplitude; at the release the pattern starts along x
// and φ counts from 0.
Eigen::Vector2d Operate::excite(double t_dev_s) {
  Eigen::Vector2d F(k_tuned_N_per_m_ * cfg_.operate_amplitude_m * ramp_.fraction(clock_.n()), 0.0);
  if (ramp_.released(clock_.n())) {
    phi_.reset(0.0);
    release_device_s_ = t_dev_s;
    F.setZero();
    clock_.enter(Phase::Run);
  }
  return F;
}

}  // namespace gyro
