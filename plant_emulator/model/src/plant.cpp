#include "gyro/model/plant.hpp"

namespace gyro {

Plant::Plant(DeviceParams p, RotationProfile rot, PlantOptions opt)
    : p_(std::move(p)), rot_(std::move(rot)), opt_(opt) {
  p_.validate();
  c_ = motion_coefficients(p_);
}

bool Plant::in_gap(const State& u) const {
  const double d = p_.el.d_m;
  return std::abs(u[0]) < d && std::abs(u[1]) < d && u.allFinite();
}

State Plant::derivatives(double t, const State& u, const PlantInput& in) const {
  const Eigen::Vector2d q = u.head<2>(), v = u.tail<2>();
  State du;
  du << v, acceleration(c_, frame(t), opt_.full_kinematics, t, q, v, applied_force_N(q, in));
  return du;
}

double Plant::energy_per_mass(double t, const State& u) const {
  const Eigen::Vector2d q = u.head<2>(), v = u.tail<2>();
  return 0.5 * (v.squaredNorm() + q.dot(p_.K(t) * q) / p_.m_kg);
}

}  // namespace gyro
