// The runtime's state estimator, alone and closing the dual-stage loop from noisy samples.
#include <gtest/gtest.h>

#include <random>

#include "gyro/control/estimator.hpp"
#include "studies.hpp"

using namespace gyro;

namespace {
struct LoopResult {
  double vel_rms_rel = 0;   // rms velocity error / (omega a)
  double phi_err_rel = 0;   // |phi - ideal| / |ideal| at the end
};

// Case (f) of Fig. 11 at a 200 kHz control rate, but the controller sees only noisy
// deflections and uses the estimator's velocities.
LoopResult run_loop(double noise_m, bool feedback) {
  const sim::PaperSetup ps;
  const TrimSolution trim = solve_optimal_trim(paper_device(ps.h_rel, ps.alpha_deg));
  sim::ScenarioSpec s = sim::fig11_case(sim::Case::f, ps, trim);
  s.feedback = feedback;
  Plant plant(s.device, s.rotation);
  Integrator integ;
  const double fs = 200e3, dt = 1 / fs;
  const double w = std::sqrt(trim.k_tuned_N_per_m / s.device.m_kg);
  StateEstimator est({.omega_rad_per_s = w, .dt_s = dt, .m_kg = s.device.m_kg, .noise_m = std::max(noise_m, 1e-12),
                      .accel_noise_m_per_s2 = 50.0});
  DualStageController ctl({.el = s.device.el, .feedforward = trim.v, .feedback = feedback,
                           .quadrature = s.quadrature, .v_feedback_max_V = 5.0});
  std::mt19937_64 rng(3);
  std::normal_distribution<double> nd(0, noise_m);
  State u = s.u0;
  est.reset(u);
  PatternAngleTracker phi;
  double se = 0;
  int n_se = 0;
  const int n = static_cast<int>(s.T_s * fs);
  Eigen::Vector2d F_prev = Eigen::Vector2d::Zero();
  for (int k = 0; k <= n; ++k) {
    const double t = k * dt;
    const Eigen::Vector2d q(u[0] + nd(rng), u[1] + nd(rng));
    if (k > 0) est.update(q, F_prev);
    if (k > n / 10) {
      se += (est.state().tail<2>() - u.tail<2>()).squaredNorm() / 2;
      ++n_se;
    }
    phi.update(orbit(u, w).phi_rad);
    if (k == n) break;
    DriveVoltages v;
    ctl.update(est.state(), v);
    PlantInput in;
    in.V = electrode_voltages(v);
    // the feedback force the estimator should expect (linear map at rest)
    F_prev = feedback_force_map(s.device.el, v) * Eigen::Vector2d(v.v_x, v.v_y);
    EXPECT_EQ(integ.advance(plant, u, t, dt, in), StepStatus::Ok);
  }
  LoopResult r;
  r.vel_rms_rel = std::sqrt(se / n_se) / (w * 0.1e-6);
  const double ideal = s.rotation.ideal_angle(s.T_s);
  r.phi_err_rel = std::abs((phi.value() - ideal) / ideal);
  return r;
}
}  // namespace

TEST(Estimator, RejectsBadConfiguration) {
  EXPECT_THROW(StateEstimator({.omega_rad_per_s = 0, .dt_s = 5e-6}), std::invalid_argument);
  EXPECT_THROW(StateEstimator({.omega_rad_per_s = 5e4, .dt_s = -1}), std::invalid_argument);
  EXPECT_THROW(StateEstimator({.omega_rad_per_s = 5e4, .dt_s = 5e-6, .noise_m = std::nan("")}),
               std::invalid_argument);
}

TEST(Estimator, NonFiniteSampleIsRejectedAndPredicted) {
  StateEstimator e({.omega_rad_per_s = 5e4, .dt_s = 5e-6});
  e.reset(State(1e-7, 0, 0, 0));
  EXPECT_EQ(e.update(Eigen::Vector2d(std::nan(""), 0), Eigen::Vector2d::Zero()), EstimatorStatus::Rejected);
  EXPECT_TRUE(e.state().allFinite());
  EXPECT_NEAR(e.state()[0], 1e-7 * std::cos(5e4 * 5e-6), 1e-12);
}

TEST(Estimator, TracksVelocityFromNoisySamples) {
  const LoopResult r = run_loop(1e-9, false);
  std::printf("rms velocity error / (omega a) = %.4f\n", r.vel_rms_rel);
  EXPECT_LT(r.vel_rms_rel, 0.03);
}

TEST(Estimator, DualStageLoopOnEstimatedStateKeepsPrecession) {
  // The feedback sees 1 nm noise at 200 kHz through the estimator: still within 5 %.
  const LoopResult on = run_loop(1e-9, true), off = run_loop(1e-9, false);
  std::printf("precession error at 10 ms: dual stage %.4f %%, feedforward only %.2f %%\n",
              100 * on.phi_err_rel, 100 * off.phi_err_rel);
  EXPECT_LT(on.phi_err_rel, 0.05);
  EXPECT_GT(off.phi_err_rel, 4 * on.phi_err_rel);
}

// mid_hold(): the free prediction half a period ahead, where a force computed now acts.
TEST(Estimator, MidHoldIsTheFreeMotionHalfAPeriodAhead) {
  const double w = 2 * kPi * 7541, dt = 5e-6;
  StateEstimator est({.omega_rad_per_s = w, .dt_s = dt, .m_kg = 4.1e-10, .noise_m = 1e-9});
  const State u0(1e-7, -2e-8, 3e-3, 1e-3);
  est.reset(u0);
  const State m = est.mid_hold();
  const double c = std::cos(0.5 * w * dt), s = std::sin(0.5 * w * dt);
  for (int i = 0; i < 2; ++i) {
    EXPECT_NEAR(m[i], c * u0[i] + s * u0[2 + i] / w, 1e-18);
    EXPECT_NEAR(m[2 + i], -w * s * u0[i] + c * u0[2 + i], 1e-12);
  }
}
