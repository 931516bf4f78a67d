#include "gyro/control/estimator.hpp"

#include <cmath>
#include <stdexcept>

namespace gyro {

StateEstimator::StateEstimator(const EstimatorConfig& c) : cfg_(c) {
  auto bad = [](const char* f) { throw std::invalid_argument(std::string("estimator: ") + f); };
  if (!(c.omega_rad_per_s > 0) || !std::isfinite(c.omega_rad_per_s)) bad("omega_rad_per_s must be > 0");
  if (!(c.dt_s > 0) || !std::isfinite(c.dt_s)) bad("dt_s must be > 0");
  if (!(c.m_kg > 0)) bad("m_kg must be > 0");
  if (!(c.noise_m > 0) || !std::isfinite(c.noise_m)) bad("noise_m must be > 0");
  if (!(c.accel_noise_m_per_s2 > 0)) bad("accel_noise_m_per_s2 must be > 0");
  const double w = c.omega_rad_per_s, h = c.dt_s;
  const double cs = std::cos(w * h), sn = std::sin(w * h);
  Phi_ << cs, sn / w, -w * sn, cs;
  const double ch = std::cos(0.5 * w * h), shh = std::sin(0.5 * w * h);
  Phi_half_ << ch, shh / w, -w * shh, ch;
  // Force held over the step: integral of the transition applied to (0, F/m).
  Gam_ << (1 - cs) / (w * w), sn / w;
  // Steady-state Kalman gain: iterate the Riccati recursion (2x2, converges quickly).
  const double qa = c.accel_noise_m_per_s2;
  Eigen::Matrix2d Qd;
  Qd << 0.25 * h * h * h * h, 0.5 * h * h * h, 0.5 * h * h * h, h * h;  // white accel, ZOH
  Qd *= qa * qa;
  const double R = c.noise_m * c.noise_m;
  Eigen::Matrix2d P = Eigen::Matrix2d::Identity() * R;
  Eigen::Vector2d K = Eigen::Vector2d::Zero();
  for (int i = 0; i < 100000; ++i) {
    const Eigen::Matrix2d Pm = Phi_ * P * Phi_.transpose() + Qd;
    const Eigen::Vector2d Kn = Pm.col(0) / (Pm(0, 0) + R);
    P = Pm - Kn * Pm.row(0);
    if ((Kn - K).norm() <= 1e-14 * (1 + Kn.norm()) && i > 10) {
      K = Kn;
      break;
    }
    K = Kn;
  }
  if (!K.allFinite()) bad("Riccati iteration did not converge");
  L_ = K;
}

EstimatorStatus StateEstimator::update(const Eigen::Vector2d& q, const Eigen::Vector2d& F) {
  const Eigen::Vector2d a = F.allFinite() ? Eigen::Vector2d(F / cfg_.m_kg) : Eigen::Vector2d::Zero();
  for (int i = 0; i < 2; ++i) {
    const Eigen::Vector2d z(u_[i], u_[2 + i]);
    Eigen::Vector2d zp = Phi_ * z + Gam_ * a[i];
    if (std::isfinite(q[i])) zp += L_ * (q[i] - zp[0]);
    u_[i] = zp[0];
    u_[2 + i] = zp[1];
  }
  return q.allFinite() ? EstimatorStatus::Ok : EstimatorStatus::Rejected;
}

State StateEstimator::mid_hold() const {
  State m;
  for (int i = 0; i < 2; ++i) {
    const Eigen::Vector2d z = Phi_half_ * Eigen::Vector2d(u_[i], u_[2 + i]);
    m[i] = z[0];
    m[2 + i] = z[1];
  }
  return m;
}

}  // namespace gyro
