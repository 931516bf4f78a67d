#include "gyro/model/motion.hpp"

#include <cmath>

namespace gyro {

Eigen::Matrix2d damping_matrix(double tau1_s, double tau2_s, double theta_tau_rad) {
  const double c = std::cos(theta_tau_rad), s = std::sin(theta_tau_rad);
  Eigen::Matrix2d R;
  R << c, -s, s, c;
  const Eigen::Vector2d rates(2.0 / tau1_s, 2.0 / tau2_s);  // 2/inf = 0: undamped axis
  return R * rates.asDiagonal() * R.transpose();
}

MotionCoefficients motion_coefficients(const DeviceParams& p) {
  MotionCoefficients c;
  c.m_kg = p.m_kg;
  c.K0_N_per_m = p.K(0.0);
  c.D_per_s = p.D();
  c.dk_N_per_m_s = p.kn_N_per_m * p.dkn_per_s;
  c.k3_N_per_m3 = p.k3_N_per_m3;
  c.mu_per_m2 = p.mu_per_m2;
  return c;
}

Eigen::Matrix4d linear_system(const MotionCoefficients& c, double W, bool full_kinematics,
                              const Eigen::Matrix2d& K_extra) {
  Eigen::Matrix4d A = Eigen::Matrix4d::Zero();
  A.block<2, 2>(0, 2).setIdentity();
  Eigen::Matrix2d J;
  J << 0, -1, 1, 0;
  A.block<2, 2>(2, 0) = -(c.K0_N_per_m + K_extra) / c.m_kg;
  if (full_kinematics) A.block<2, 2>(2, 0) += W * W * Eigen::Matrix2d::Identity();
  A.block<2, 2>(2, 2) = -c.D_per_s - 2.0 * W * J;
  return A;
}

double linear_frequency_scale(const MotionCoefficients& c, double W) {
  return std::sqrt(std::abs(c.K0_N_per_m.trace()) / (2 * c.m_kg)) + std::abs(W) + 1.0;
}

}  // namespace gyro
