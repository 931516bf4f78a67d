#include "gyro/control/control.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace gyro {

ControlStatus force_to_feedback_voltages(const ElectrodeGeometry& el, const DriveVoltages& ff,
                                         const Eigen::Vector2d& F, double& v_x, double& v_y) {
  // F = 4 eps0 t / d^2 [[g A, -N d vq], [-N d vq, g B]] (v_x, v_y)  =>  exact inverse.
  const double A = ff.V_DC + ff.v_xx, B = ff.V_DC + ff.v_yy, g = el.g_m, d = el.d_m;
  const double Nd = el.N * d * ff.v_q;
  const double det = g * g * A * B - Nd * Nd;
  if (!(std::abs(det) > 1e-12 * g * g) || !F.allFinite()) {
    v_x = v_y = 0;
    return ControlStatus::Singular;
  }
  const double s = d * d / (4.0 * el.eps0_F_per_m * el.t_m * det);
  v_x = s * (g * B * F.x() + Nd * F.y());
  v_y = s * (Nd * F.x() + g * A * F.y());
  return ControlStatus::Ok;
}

QuadratureLoop::QuadratureLoop(const QuadratureLoopConfig& c) : cfg_(c) {
  auto bad = [](const char* f) { throw std::invalid_argument(std::string("quadrature loop: ") + f); };
  if (!(c.dt_s > 0) || !std::isfinite(c.dt_s)) bad("dt_s must be > 0");
  if (!(c.min_omega_rad_per_s > 0) || !std::isfinite(c.min_omega_rad_per_s)) bad("min_omega_rad_per_s must be > 0");
  if (!(c.gamma1 >= 0) || !std::isfinite(c.gamma1)) bad("gamma1 must be >= 0");
  if (!(c.integral_rate_per_s >= 0) || !std::isfinite(c.integral_rate_per_s)) bad("integral_rate_per_s must be >= 0");
  if (!(c.integral_limit_m2_per_s > 0)) bad("integral_limit_m2_per_s must be > 0");
  const double longest = 2 * kPi / (c.min_omega_rad_per_s * c.dt_s);
  if (!(longest <= 1e6)) bad("one carrier period at min_omega_rad_per_s must be at most 1e6 samples");
  ring_.assign(static_cast<std::size_t>(std::floor(longest)) + 2, 0.0);
  reset(c.min_omega_rad_per_s);
}

bool QuadratureLoop::reset(double omega) {
  const double n = 2 * kPi / (omega * cfg_.dt_s);
  const bool fits = std::isfinite(n) && n >= 1 && n <= static_cast<double>(ring_.size() - 1);
  n_frac_ = fits ? n : static_cast<double>(ring_.size() - 1);
  n_ = static_cast<std::size_t>(std::floor(n_frac_));
  tail_w_ = n_frac_ - static_cast<double>(n_);
  size_ = n_ + 1;
  std::fill(ring_.begin(), ring_.end(), 0.0);
  head_ = filled_ = 0;
  P_mean_ = integral_ = xi4_ = 0;
  return fits;
}

Eigen::Vector2d QuadratureLoop::update(const State& u, double P_offset) {
  if (size_ == 0 || !u.allFinite() || !std::isfinite(P_offset)) return Eigen::Vector2d::Zero();
  ring_[head_] = u[0] * u[3] - u[1] * u[2] + P_offset;
  head_ = head_ + 1 == size_ ? 0 : head_ + 1;
  if (filled_ < size_) ++filled_;
  // The newest n_ values whole and the one before them (now at head_) with weight
  // tail_w_: the mean over one carrier period exactly, which nulls 2 omega.
  double s = tail_w_ * ring_[head_];
  for (std::size_t j = 0; j < size_; ++j)
    if (j != head_) s += ring_[j];
  const double span = filled_ == size_ ? n_frac_ : static_cast<double>(filled_);
  P_mean_ = s / span;
  integral_ += cfg_.integral_rate_per_s * P_mean_ * cfg_.dt_s;
  integral_ = std::clamp(integral_, -cfg_.integral_limit_m2_per_s, cfg_.integral_limit_m2_per_s);
  xi4_ = -cfg_.gamma1 * (P_mean_ + integral_);
  return {-xi4_ * u[1], xi4_ * u[0]};  // F = -xi4 S q, S = [[0, 1], [-1, 0]]
}

ControlStatus DualStageController::update(const State& u, DriveVoltages& out,
                                          const Eigen::Vector2d& extra) {
  out = cfg_.feedforward;
  out.v_x = out.v_y = 0;
  const bool any_extra = extra.x() != 0 || extra.y() != 0;
  if (!cfg_.feedback && !any_extra) return ControlStatus::Ok;
  if (!u.allFinite()) return ControlStatus::Singular;
  const Eigen::Vector2d F = (cfg_.feedback ? cfg_.quadrature.force(u) : Eigen::Vector2d::Zero()) + extra;
  double vx = 0, vy = 0;
  const ControlStatus st = force_to_feedback_voltages(cfg_.el, cfg_.feedforward, F, vx, vy);
  if (st != ControlStatus::Ok) return st;
  const double lim = cfg_.v_feedback_max_V;
  const bool sat = std::abs(vx) > lim || std::abs(vy) > lim;
  out.v_x = std::clamp(vx, -lim, lim);
  out.v_y = std::clamp(vy, -lim, lim);
  if (sat) {
    ++saturations_;
    return ControlStatus::Saturated;
  }
  return ControlStatus::Ok;
}

}  // namespace gyro
