#include "gyro/control/frontend_loops.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace gyro {

namespace {
void require_positive(double v, const char* what) {
  if (!(v > 0 && std::isfinite(v))) throw std::invalid_argument(std::string(what) + ": must be finite and > 0");
}
// kp and ki of b (kp + ki/s) / s with crossover omega_c = b kp and the zero at omega_c / r.
LoopGains pi_for_integrator(double b, double crossover_Hz, double zero_ratio) {
  require_positive(b, "loop plant gain");
  require_positive(crossover_Hz, "crossover_Hz");
  require_positive(zero_ratio, "zero_ratio");
  const double wc = 2 * kPi * crossover_Hz;
  LoopGains g;
  g.kp = wc / b;
  g.ki = g.kp * wc / zero_ratio;
  return g;
}
}  // namespace

double force_per_volt_along(const ElectrodeGeometry& el, const DriveVoltages& dc, double axis) {
  const Eigen::Vector2d n(std::cos(axis), std::sin(axis));
  return n.dot(feedback_force_map(el, dc) * n);
}

double mean_force_per_volt(const ElectrodeGeometry& el, const DriveVoltages& dc) {
  return 0.5 * feedback_force_map(el, dc).trace();
}

double stiffness_at_dc(const DeviceParams& dev, const DriveVoltages& dc) {
  return dev.kn_N_per_m + 0.5 * electrostatic_stiffness(dev.el, dc).trace();
}

ElectrodeVoltages capture_voltages(const DriveVoltages& dc, double v, double axis) {
  DriveVoltages held = dc;
  held.v_x = held.v_y = 0;
  ElectrodeVoltages V = electrode_voltages(held);
  const double c = std::cos(axis), s = std::sin(axis);
  const double wx = v * std::sqrt(std::abs(c)), wy = v * std::sqrt(std::abs(s));
  const std::size_t x0 = c >= 0 ? 0 : 2, y0 = s >= 0 ? 0 : 2;  // the pair that pulls towards the axis
  V.Vx[x0] += wx;
  V.Vx[x0 + 1] += wx;
  V.Vy[y0] += wy;
  V.Vy[y0 + 1] += wy;
  return V;
}

namespace {
// n.F_el - n.K x n at deflection x along n with the capture voltage v: zero at the balance.
double capture_imbalance(const DeviceParams& mech, const DriveVoltages& dc, double x, double axis, double v) {
  const Eigen::Vector2d n(std::cos(axis), std::sin(axis));
  const Eigen::Vector2d q = x * n;
  return n.dot(electrostatic_force(mech.el, q, capture_voltages(dc, v, axis)) - mech.K() * q);
}
}  // namespace

double capture_deflection_V(const DeviceParams& mech, const DriveVoltages& dc, double x, double axis) {
  if (!std::isfinite(x) || !std::isfinite(axis) || !(x > 0 && x < 0.5 * mech.el.d_m))
    throw std::invalid_argument("capture: the deflection must be positive and below half the gap");
  const auto& el = mech.el;
  // The estimate at rest: along the axis the pair adds eps0 t g (w^2 + 2 A w) / d^2 per axis.
  const double c2 = std::cos(axis) * std::cos(axis);
  const double A = c2 * (dc.V_DC + dc.v_xx) + (1 - c2) * (dc.V_DC + dc.v_yy);
  const double F = stiffness_at_dc(mech, dc) * x, e = el.eps0_F_per_m * el.t_m * el.g_m / (el.d_m * el.d_m);
  double v0 = -A + std::sqrt(std::max(0.0, A * A + F / e)), v1 = 1.05 * v0 + 1e-3;
  double f0 = capture_imbalance(mech, dc, x, axis, v0), f1 = capture_imbalance(mech, dc, x, axis, v1);
  const double tol = 1e-12 * mech.kn_N_per_m * x;
  for (int it = 0; it < 60 && std::abs(f1) > tol; ++it) {
    if (f1 == f0) break;
    const double v2 = std::max(0.0, v1 - f1 * (v1 - v0) / (f1 - f0));
    v0 = v1;
    f0 = f1;
    v1 = v2;
    f1 = capture_imbalance(mech, dc, x, axis, v1);
  }
  if (!std::isfinite(v1) || !(std::abs(f1) <= 1e3 * tol))
    throw std::invalid_argument("capture: no static balance at that deflection (the bias pulls the mass in)");
  return v1;
}

double tuned_frequency_Hz(double k, double m) {
  require_positive(k, "tuned stiffness");
  require_positive(m, "mass");
  return std::sqrt(k / m) / (2 * kPi);
}

LoopGains energy_loop_gains(double G, double m, double omega, double crossover_Hz, double zero_ratio) {
  require_positive(m, "mass");
  require_positive(omega, "omega");
  return pi_for_integrator(G / (2 * m * omega), crossover_Hz, zero_ratio);
}

LoopGains quadrature_loop_gains(double G, double m, double omega, double crossover_Hz, double zero_ratio) {
  require_positive(m, "mass");
  require_positive(omega, "omega");
  return pi_for_integrator(G / (m * omega), crossover_Hz, zero_ratio);
}

}  // namespace gyro
