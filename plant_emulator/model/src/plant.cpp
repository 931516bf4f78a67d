#include "gyro/model/plant.hpp"

namespace gyro {

Plant::Plant(DeviceParams p, RotationProfile rot, PlantOptions opt)
    : p_(std::move(p)), rot_(std::move(rot)), opt_(opt) {
  p_.validate();
  K0_ = p_.K(0.0);
  D_ = p_.D();
}

bool Plant::in_gap(const State& u) const {
  const double d = p_.el.d_m;
  return std::abs(u[0]) < d && std::abs(u[1]) < d && u.allFinite();
}

State Plant::derivatives(double t, const State& u, const PlantInput& in) const {
  const Eigen::Vector2d q = u.head<2>(), v = u.tail<2>();
  const double r2 = q.squaredNorm();
  const double W = rot_.rate(t);
  // J q = Omega-hat x q for a unit rate about z: (x, y) -> (-y, x).
  const Eigen::Vector2d Jq(-q.y(), q.x()), Jv(-v.y(), v.x());

  const double dk = p_.kn_N_per_m * p_.dkn_per_s * t;  // linear stiffness drift
  Eigen::Vector2d F = -(K0_ * q + dk * q) - p_.k3_N_per_m3 * r2 * q + in.F_ext_N;
  if (opt_.electrostatics) F += electrostatic_force(p_.el, q, in.V);
  Eigen::Vector2d a = F / p_.m_kg - (1.0 + p_.mu_per_m2 * r2) * (D_ * v) - 2.0 * W * Jv;
  if (opt_.full_kinematics) a += W * W * q - rot_.rate_dot(t) * Jq;

  State du;
  du << v, a;
  return du;
}

double Plant::energy_per_mass(double t, const State& u) const {
  const Eigen::Vector2d q = u.head<2>(), v = u.tail<2>();
  return 0.5 * (v.squaredNorm() + q.dot(p_.K(t) * q) / p_.m_kg);
}

}  // namespace gyro
