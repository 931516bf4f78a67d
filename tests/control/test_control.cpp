// Control laws: the force-to-voltage inverse, limits and the quadrature loop.
#include <gtest/gtest.h>

#include <cmath>

#include "studies.hpp"

using namespace gyro;

namespace {
DeviceParams device(double h_rel = 0.10, double alpha_deg = 10) { return paper_device(h_rel, alpha_deg); }
}  // namespace

TEST(Control, FeedbackVoltageInverseIsExact) {
  const TrimSolution s = solve_optimal_trim(device());
  const Eigen::Vector2d F(3.2e-9, -1.7e-9);
  DriveVoltages v = s.v;
  ASSERT_EQ(force_to_feedback_voltages(s.v.V_DC ? device().el : device().el, s.v, F, v.v_x, v.v_y), ControlStatus::Ok);
  const Eigen::Vector2d got = electrostatic_force(device().el, Eigen::Vector2d::Zero(), electrode_voltages(v));
  EXPECT_LT((got - F).norm() / F.norm(), 1e-12);
  // The paper's eq. (35) pairs F_x with A instead of B: it misses by a lot here.
  const auto& el = device().el;
  const double A = s.v.V_DC + s.v.v_xx, B = s.v.V_DC + s.v.v_yy, g = el.g_m, d = el.d_m;
  const double den = 4 * el.eps0_F_per_m * el.t_m * (g * g * A * B - el.N * el.N * d * d * s.v.v_q * s.v.v_q);
  DriveVoltages p35 = s.v;
  p35.v_x = d * d * (el.N * d * s.v.v_q * F.y() + F.x() * g * A) / den;
  p35.v_y = d * d * (el.N * d * s.v.v_q * F.x() + F.y() * g * B) / den;
  const Eigen::Vector2d bad = electrostatic_force(el, Eigen::Vector2d::Zero(), electrode_voltages(p35));
  EXPECT_GT((bad - F).norm() / F.norm(), 0.1);
}

TEST(Control, NoBiasMeansNoLinearFeedback) {
  double vx, vy;
  EXPECT_EQ(force_to_feedback_voltages(ElectrodeGeometry{}, DriveVoltages{}, Eigen::Vector2d(1e-9, 0), vx, vy),
            ControlStatus::Singular);
  EXPECT_EQ(vx, 0.0);
}

TEST(Control, VoltagesStayWithinLimits) {
  const TrimSolution s = solve_optimal_trim(device());
  DualStageController c({.el = device().el, .feedforward = s.v, .feedback = true,
                         .quadrature = {1e10}, .v_feedback_max_V = 0.5});
  DriveVoltages v;
  EXPECT_EQ(c.update(State(0.1e-6, 0.05e-6, -3e-3, 6e-3), v), ControlStatus::Saturated);
  EXPECT_LE(std::abs(v.v_x), 0.5);
  EXPECT_LE(std::abs(v.v_y), 0.5);
  EXPECT_EQ(c.update(State(std::nan(""), 0, 0, 0), v), ControlStatus::Singular);
  EXPECT_EQ(v.v_x, 0.0);
}

namespace {
// |b| at the end of a 5 ms run of an elliptical orbit (b/a = 0.3) on the trimmed device,
// with quadrature gain gamma1; a negative result means the run ended early (pull-in).
double final_ellipticity(double gamma1) {
  DeviceParams p = device();
  const TrimSolution s = solve_optimal_trim(p);
  sim::ScenarioSpec sc;
  sc.device = p;
  sc.feedforward = s.v;
  sc.feedback = gamma1 != 0;
  sc.quadrature = {gamma1};
  sc.T_s = 5e-3;
  const double w = std::sqrt(s.k_tuned_N_per_m / p.m_kg);
  sc.u0 = State(0.1e-6, 0, 0, 0.03e-6 * w);
  const auto r = sim::run_scenario(sc);
  if (r.status != StepStatus::Ok) return -1;
  return std::abs(r.trace.b_m.back());
}
}  // namespace

TEST(Control, QuadratureLoopRemovesEllipticityWithTheRightSign) {
  const double g = QuadratureFeedback::for_decay_rate(4.1e-10, 1e3, 0.1e-6).gamma1;
  const double b_off = final_ellipticity(0), b_on = final_ellipticity(g);
  EXPECT_NEAR(b_off, 0.03e-6, 0.003e-6);  // the trimmed device keeps its ellipticity
  EXPECT_LT(b_on, 0.1 * b_off);           // ~exp(-1e3/s * 5 ms) = 0.007 expected
  // The opposite sign pumps energy into the ellipticity (or drives the mass into pull-in).
  const double b_neg = final_ellipticity(-g);
  EXPECT_TRUE(b_neg < 0 || b_neg > 2 * b_off) << b_neg;
}

// The runner's quadrature loop: the mean of P over exactly one carrier period, so that a
// P with a twice-per-cycle part (the rotating frame's -Omega r^2 on a line) gives the DC
// only, and the integral's skew stiffness settles where a constant disturbance needs it.
TEST(Control, QuadratureLoopAveragesPOverOnePeriodAndIntegrates) {
  const double w = 2 * kPi * 7541, dt = 5e-6, a = 0.1e-6, gamma1 = 8.2e8;
  QuadratureLoop q({.dt_s = dt, .min_omega_rad_per_s = 0.5 * w, .gamma1 = gamma1, .integral_rate_per_s = 0});
  ASSERT_TRUE(q.reset(w));
  EXPECT_NEAR(q.period_samples(), 2 * kPi / (w * dt), 1e-12);
  EXPECT_FALSE(q.reset(0.1 * w));  // longer than the ring: refused (and clamped)
  ASSERT_TRUE(q.reset(w));
  // A line along x turning at Omega in the device frame: P = -Omega x^2.
  const double Omega = 300;
  for (int k = 0; k < 200; ++k) {
    const double c = std::cos(w * k * dt);
    const State u(a * c, 0, -w * a * std::sin(w * k * dt), -Omega * a * c);
    const Eigen::Vector2d F = q.update(u);
    if (k < 30) continue;
    EXPECT_NEAR(q.P_mean_m2_per_s(), -0.5 * Omega * a * a, 0.01 * Omega * a * a) << k;
    EXPECT_NEAR(F.y(), -gamma1 * q.P_mean_m2_per_s() * u[0], 1e-18);  // F = -xi4 S q
  }
  // The integral: a constant P offset integrates at integral_rate.
  QuadratureLoop qi({.dt_s = dt, .min_omega_rad_per_s = 0.5 * w, .gamma1 = gamma1, .integral_rate_per_s = 5000,
                     .integral_limit_m2_per_s = 1e-12});
  qi.reset(w);
  for (int k = 0; k < 100; ++k) qi.update(State(a, 0, 0, 0), 1e-11);
  EXPECT_NEAR(qi.integral_m2_per_s(), 1e-12, 1e-18);  // clamped at the limit
  EXPECT_NEAR(qi.xi4_N_per_m(), -gamma1 * (1e-11 + 1e-12), 1e-9);
  EXPECT_THROW(QuadratureLoop({.dt_s = 0, .min_omega_rad_per_s = w}), std::invalid_argument);
}
