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
  DriveVoltages w = dc;
  w.v_x = v * std::cos(axis);
  w.v_y = v * std::sin(axis);
  return electrode_voltages(w);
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
  const double G = force_per_volt_along(mech.el, dc, axis);
  if (!(G > 0 && std::isfinite(G)))
    throw std::invalid_argument("capture: no force per volt along the axis (a bias is needed: at 0 V DC the "
                                "feedback voltages exert no force)");
  // Secant from the linear estimate; the imbalance is smooth and monotonic in v there.
  double v0 = stiffness_at_dc(mech, dc) * x / G, v1 = 1.05 * v0;
  double f0 = capture_imbalance(mech, dc, x, axis, v0), f1 = capture_imbalance(mech, dc, x, axis, v1);
  const double tol = 1e-12 * mech.kn_N_per_m * x;
  for (int it = 0; it < 60 && std::abs(f1) > tol; ++it) {
    if (f1 == f0) break;
    const double v2 = v1 - f1 * (v1 - v0) / (f1 - f0);
    v0 = v1;
    f0 = f1;
    v1 = v2;
    f1 = capture_imbalance(mech, dc, x, axis, v1);
  }
  if (!std::isfinite(v1) || !(v1 > 0) || !(std::abs(f1) <= 1e3 * tol))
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
