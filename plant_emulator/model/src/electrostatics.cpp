#include "gyro/model/electrostatics.hpp"

#include <algorithm>
#include <cmath>

namespace gyro {

ElectrodeVoltages electrode_voltages(const DriveVoltages& v) {
  const double A = v.V_DC + v.v_xx, B = v.V_DC + v.v_yy;
  ElectrodeVoltages V;
  V.Vx = {A + v.v_q + v.v_x, A - v.v_q + v.v_x, A - v.v_q - v.v_x, A + v.v_q - v.v_x};
  V.Vy = {B + v.v_q + v.v_y, B - v.v_q + v.v_y, B - v.v_q - v.v_y, B + v.v_q - v.v_y};
  return V;
}

std::array<double, 8> capacitances(const ElectrodeGeometry& el, const Eigen::Vector2d& q) {
  const double e = el.eps0_F_per_m * el.t_m, g = el.g_m, d = el.d_m, N = el.N;
  const double x = q.x(), y = q.y();
  return {e * (g - N * y) / (d - x), e * (g + N * y) / (d - x),
          e * (g - N * y) / (d + x), e * (g + N * y) / (d + x),
          e * (g - N * x) / (d - y), e * (g + N * x) / (d - y),
          e * (g - N * x) / (d + y), e * (g + N * x) / (d + y)};
}

std::array<double, 8> measured_capacitances_fF(const ElectrodeGeometry& el, Eigen::Vector2d q,
                                               double quantum_fF, bool& clipped) {
  clipped = false;
  const double lim = 0.999 * el.d_m;
  for (int i = 0; i < 2; ++i) {
    if (!(std::abs(q[i]) < lim)) {
      q[i] = std::isfinite(q[i]) ? std::clamp(q[i], -lim, lim) : 0.0;
      clipped = true;
    }
  }
  std::array<double, 8> C = capacitances(el, q);
  for (double& c : C) {
    c *= 1e15;
    if (quantum_fF > 0) c = std::nearbyint(c / quantum_fF) * quantum_fF;
  }
  return C;
}

Eigen::Vector2d deflection_from_capacitances(const ElectrodeGeometry& el,
                                             const std::array<double, 8>& C) {
  // (C1 + C2) = 2 e g / (d - x), (C3 + C4) = 2 e g / (d + x):
  // x = d (S12 - S34) / (S12 + S34), independent of y (the N j terms cancel in the sums).
  const double d = el.d_m;
  const double sx1 = C[0] + C[1], sx2 = C[2] + C[3];
  const double sy1 = C[4] + C[5], sy2 = C[6] + C[7];
  return {d * (sx1 - sx2) / (sx1 + sx2), d * (sy1 - sy2) / (sy1 + sy2)};
}

Eigen::Matrix2d electrostatic_stiffness(const ElectrodeGeometry& el, const DriveVoltages& v) {
  const double A = v.V_DC + v.v_xx, B = v.V_DC + v.v_yy, g = el.g_m, d = el.d_m;
  const double Phi1 = -(g / d) * (A * A + v.v_q * v.v_q);
  const double Phi2 = el.N * v.v_q * (A + B);
  const double Phi3 = -(g / d) * (B * B + v.v_q * v.v_q);
  Eigen::Matrix2d Ke;
  Ke << Phi1, Phi2, Phi2, Phi3;
  return 4.0 * el.eps0_F_per_m * el.t_m / (d * d) * Ke;
}

Eigen::Matrix2d electrostatic_stiffness_at_rest(const ElectrodeGeometry& el, const ElectrodeVoltages& V) {
  // Derivatives of electrostatic_force at q = 0.
  const double e = el.eps0_F_per_m * el.t_m, g = el.g_m, d = el.d_m, N = el.N;
  const auto& a = V.Vx;
  const auto& b = V.Vy;
  const double a1 = a[0] * a[0], a2 = a[1] * a[1], a3 = a[2] * a[2], a4 = a[3] * a[3];
  const double b1 = b[0] * b[0], b2 = b[1] * b[1], b3 = b[2] * b[2], b4 = b[3] * b[3];
  const double dFx_dx = e * g * (a1 + a2 + a3 + a4) / (d * d * d);
  const double dFy_dy = e * g * (b1 + b2 + b3 + b4) / (d * d * d);
  const double dFx_dy = 0.5 * e * N * (-a1 + a2 + a3 - a4 - b1 + b2 + b3 - b4) / (d * d);
  Eigen::Matrix2d Ke;
  Ke << -dFx_dx, -dFx_dy, -dFx_dy, -dFy_dy;
  return Ke;
}

OrbitStiffness orbit_stiffness(const ElectrodeGeometry& el, const ElectrodeVoltages& V, double theta, double a) {
  const Eigen::Vector2d n(std::cos(theta), std::sin(theta)), n_perp(-n.y(), n.x());
  if (!(a > 0)) {
    const Eigen::Matrix2d K = electrostatic_stiffness_at_rest(el, V);
    return {n.dot(K * n), n_perp.dot(K * n)};
  }
  constexpr int kPoints = 32;
  Eigen::Vector2d F1 = Eigen::Vector2d::Zero();
  for (int k = 0; k < kPoints; ++k) {
    const double c = std::cos(2 * kPi * k / kPoints);
    F1 += c * electrostatic_force(el, a * c * n, V);
  }
  F1 *= 2.0 / kPoints;  // the cos(phi) coefficient of the force's Fourier series
  const Eigen::Vector2d Kn = -F1 / a;
  return {n.dot(Kn), n_perp.dot(Kn)};
}

Eigen::Matrix2d feedback_force_map(const ElectrodeGeometry& el, const DriveVoltages& v) {
  const double A = v.V_DC + v.v_xx, B = v.V_DC + v.v_yy, g = el.g_m, d = el.d_m;
  Eigen::Matrix2d G;
  G << g * A, -el.N * d * v.v_q, -el.N * d * v.v_q, g * B;
  return 4.0 * el.eps0_F_per_m * el.t_m / (d * d) * G;
}

}  // namespace gyro
