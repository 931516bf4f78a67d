#include "gyro/control/retrim.hpp"

#include <cmath>
#include <stdexcept>

namespace gyro {

namespace {
// The regressor of (c, s): y = phi . (c, s).
Eigen::Vector2d regressor(double theta) { return {-std::sin(2 * theta), std::cos(2 * theta)}; }
}  // namespace

RetrimEstimator::RetrimEstimator(const RetrimConfig& cfg) : cfg_(cfg) {
  if (!(cfg.tau_s > 0 && std::isfinite(cfg.tau_s)))
    throw std::invalid_argument("RetrimEstimator: tau_s must be finite and > 0");
  if (!(cfg.regularization > 0 && std::isfinite(cfg.regularization)))
    throw std::invalid_argument("RetrimEstimator: regularization must be finite and > 0");
}

void RetrimEstimator::reset() {
  M_.setZero();
  b_.setZero();
  x_.setZero();
  hold_s_ = 0;
}

double RetrimEstimator::force_per_volt_across(double theta) const {
  const Eigen::Vector2d n_perp(-std::sin(theta), std::cos(theta));
  return n_perp.dot(G_ * n_perp);
}

RetrimStatus RetrimEstimator::update(double u_Q, double theta, double dt, bool valid) {
  if (!std::isfinite(u_Q) || !std::isfinite(theta) || !(dt > 0 && std::isfinite(dt))) return RetrimStatus::BadInput;
  if (hold_s_ > 0) {
    hold_s_ -= dt;
    return RetrimStatus::Held;
  }
  if (!valid) return RetrimStatus::Skipped;
  const double y = u_Q * force_per_volt_across(theta);
  if (!std::isfinite(y)) return RetrimStatus::BadInput;
  const Eigen::Vector2d phi = regressor(theta);
  const double beta = 1.0 - std::exp(-dt / cfg_.tau_s);
  M_ += beta * (phi * phi.transpose() - M_);
  b_ += beta * (phi * y - b_);
  solve();
  return RetrimStatus::Used;
}

void RetrimEstimator::moved_into_trim(double dc, double ds, double hold_s) {
  if (!std::isfinite(dc) || !std::isfinite(ds)) return;
  // Each stored sample read y_i = phi_i . x against the old trim; against the new one it
  // reads y_i - phi_i . d, so b moves by -M d.
  b_ -= M_ * Eigen::Vector2d(dc, ds);
  solve();
  hold_s_ = std::isfinite(hold_s) && hold_s > 0 ? hold_s : 0;
}

void RetrimEstimator::solve() {
  const Eigen::Matrix2d A = M_ + 0.5 * cfg_.regularization * Eigen::Matrix2d::Identity();
  x_ = A.inverse() * b_;  // 2x2, positive definite: closed form, no allocation
}

double RetrimEstimator::information() const {
  // Smallest eigenvalue of a symmetric 2x2 matrix.
  const double m = 0.5 * (M_(0, 0) + M_(1, 1));
  const double r = std::hypot(0.5 * (M_(0, 0) - M_(1, 1)), M_(0, 1));
  return m - r;
}

double RetrimEstimator::predicted_N_per_m(double theta) const { return regressor(theta).dot(x_); }

}  // namespace gyro
