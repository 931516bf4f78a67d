// rt/control/src/frontend_loops.cpp: the capture voltage, the PLL centre and the loop
// gains from the nominal model, checked against the electrostatics and the averaged
// dynamics they are derived from.
#include <gtest/gtest.h>

#include <cmath>
#include <complex>

#include "gyro/control/frontend_loops.hpp"
#include "gyro/trim/trim.hpp"

using namespace gyro;

TEST(FrontEndLoops, CaptureVoltagesPullTowardsTheAxis) {
  DriveVoltages dc;
  dc.V_DC = 3.0;
  dc.v_q = 0.1;
  const ElectrodeVoltages V = capture_voltages(dc, 2.0, deg2rad(120));  // cos < 0, sin > 0
  const ElectrodeVoltages V0 = electrode_voltages(dc);
  EXPECT_EQ(V.Vx[0], V0.Vx[0]);
  EXPECT_NEAR(V.Vx[2], V0.Vx[2] + 2.0 * std::sqrt(0.5), 1e-12);  // x3, x4 pull towards -x
  EXPECT_NEAR(V.Vx[3], V0.Vx[3] + 2.0 * std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(V.Vy[0], V0.Vy[0] + 2.0 * std::sqrt(std::sqrt(3) / 2), 1e-12);
  EXPECT_EQ(V.Vy[3], V0.Vy[3]);
}

TEST(FrontEndLoops, CaptureVoltageHoldsTheWantedDeflection) {
  const TrimSolution trim = solve_optimal_trim(paper_device(0.10, 10));
  for (const DriveVoltages& dc : {DriveVoltages{}, trim.v})
    for (double h_rel : {0.0, 0.10})
      for (double axis : {0.0, 0.7, kPi / 2, -2.0}) {
        const DeviceParams dev = paper_device(h_rel, 10);
        const double v = capture_deflection_V(dev, dc, 1e-7, axis);
        // Along the axis, the exact electrostatic force at that deflection balances the spring.
        const Eigen::Vector2d n(std::cos(axis), std::sin(axis)), q = 1e-7 * n;
        const Eigen::Vector2d F = electrostatic_force(dev.el, q, capture_voltages(dc, v, axis)) - dev.K() * q;
        EXPECT_LT(std::abs(n.dot(F)), 1e-9 * dev.kn_N_per_m * 1e-7) << dc.V_DC << " " << h_rel << " " << axis;
        EXPECT_GT(v, 0);
      }
  // At 0 V DC: the sample mode's static balance k x0 = eps0 t g v^2 / (d - x0)^2.
  const DeviceParams dev = paper_device();
  const auto& el = dev.el;
  const double x0 = 1e-7, v = capture_deflection_V(dev, DriveVoltages{}, x0, 0.0);
  EXPECT_NEAR(v * v, dev.kn_N_per_m * x0 * (el.d_m - x0) * (el.d_m - x0) / (el.eps0_F_per_m * el.t_m * el.g_m),
              1e-6 * v * v);
  EXPECT_THROW(capture_deflection_V(dev, DriveVoltages{}, 1.5e-6, 0.0), std::invalid_argument);
}

TEST(FrontEndLoops, PllCentreIsTheTunedFrequency) {
  const TrimSolution s = solve_optimal_trim(paper_device(0.10, 10));
  const double f = tuned_frequency_Hz(s.k_tuned_N_per_m, 4.1e-10);
  EXPECT_NEAR(f, std::sqrt(s.k_tuned_N_per_m / 4.1e-10) / (2 * kPi), 1e-9);
  EXPECT_GT(f, 7e3);  // the bias softens the 9.8 kHz device
  EXPECT_LT(f, paper_device().natural_frequency_Hz());
}

namespace {
// |L(j w)| of b (kp + ki/s) / s.
double loop_magnitude(double b, const LoopGains& g, double w) {
  const std::complex<double> s(0, w);
  return std::abs(b * (g.kp + g.ki / s) / s);
}
}  // namespace

TEST(FrontEndLoops, GainsPutTheCrossoverWhereAsked) {
  const DeviceParams dev = paper_device(0.10, 10);
  const TrimSolution s = solve_optimal_trim(dev);
  const double G = mean_force_per_volt(dev.el, s.v), m = dev.m_kg, w = std::sqrt(s.k_tuned_N_per_m / m);
  EXPECT_NEAR(G, 0.5 * (force_per_volt_along(dev.el, s.v, 0) + force_per_volt_along(dev.el, s.v, kPi / 2)), 1e-15);
  const LoopGains e = energy_loop_gains(G, m, w, 10.0);
  const LoopGains q = quadrature_loop_gains(G, m, w, 200.0);
  // Crossover |L| = 1 about the asked frequency (the PI zero a quarter below adds 3 %).
  EXPECT_NEAR(loop_magnitude(G / (2 * m * w), e, 2 * kPi * 10.0), 1.0, 0.04);
  EXPECT_NEAR(loop_magnitude(G / (m * w), q, 2 * kPi * 200.0), 1.0, 0.04);
  EXPECT_NEAR(e.ki / e.kp, 2 * kPi * 10.0 / 4, 1e-9);
  EXPECT_GT(e.kp, 0);
  EXPECT_GT(q.ki, 0);
  EXPECT_THROW(energy_loop_gains(0.0, m, w, 10.0), std::invalid_argument);
  EXPECT_THROW(quadrature_loop_gains(G, m, w, -1.0), std::invalid_argument);
}

TEST(FrontEndLoops, EnergyLoopClosesOnTheAveragedAmplitude) {
  // da/dt = b u_E with the PI: from a = 0 the amplitude reaches 95 % of a_ref within about
  // 3 / omega_c and does not overshoot by more than a PI with the zero at omega_c/4 does.
  const DeviceParams dev = paper_device(0.10, 10);
  const TrimSolution s = solve_optimal_trim(dev);
  const double G = mean_force_per_volt(dev.el, s.v), m = dev.m_kg, w = std::sqrt(s.k_tuned_N_per_m / m);
  const LoopGains g = energy_loop_gains(G, m, w, 10.0);
  const double b = G / (2 * m * w), a_ref = 1e-7, dt = 1e-5;
  double a = 0, integ = 0, peak = 0, t95 = -1;
  for (int k = 0; k < 50000; ++k) {  // 0.5 s
    const double e = a_ref - a;
    integ += e * dt;
    a += b * (g.kp * e + g.ki * integ) * dt;
    peak = std::max(peak, a);
    if (t95 < 0 && a >= 0.95 * a_ref) t95 = k * dt;
  }
  EXPECT_GT(t95, 0);
  EXPECT_LT(t95, 3.0 / (2 * kPi * 10.0) * 1.5);
  EXPECT_LT(peak, 1.35 * a_ref);
  EXPECT_NEAR(a, a_ref, 1e-3 * a_ref);
}
