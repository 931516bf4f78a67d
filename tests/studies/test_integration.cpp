// The offline simulator's integrator (ExponentialIntegrator) against the RKF78 reference
// on the six Fig. 11 cases as gyro-sim paper runs them (trimmed device, full nonlinear
// electrodes, feedback, the in-run perturbation): final states within 1e-12 m.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "studies.hpp"

using namespace gyro;

TEST(Fig11, ExponentialIntegratorMatchesRkf78To1e12m) {
  const sim::PaperSetup ps;
  const TrimSolution trim = solve_optimal_trim(paper_device(ps.h_rel, ps.alpha_deg));
  double worst = 0;
  for (auto c : {sim::Case::a, sim::Case::b, sim::Case::c, sim::Case::d, sim::Case::e, sim::Case::f}) {
    sim::ScenarioSpec s = sim::fig11_case(c, ps, trim);
    s.integration = sim::Integration::Rkf78;
    const auto ref = sim::run_scenario(s);
    s.integration = sim::Integration::Exponential;
    const auto fast = sim::run_scenario(s);
    ASSERT_EQ(ref.status, StepStatus::Ok);
    ASSERT_EQ(fast.status, StepStatus::Ok);
    const double dq = std::hypot(fast.trace.x_m.back() - ref.trace.x_m.back(),
                                 fast.trace.y_m.back() - ref.trace.y_m.back());
    EXPECT_LT(dq, 1e-12) << "case " << sim::case_name(c);
    worst = std::max(worst, dq);
    EXPECT_NEAR(fast.phi_end_rad, ref.phi_end_rad, 1e-6 * std::abs(ref.ideal_end_rad)) << "case " << sim::case_name(c);
  }
  std::printf("worst final |dq| over the six cases: %.3g m\n", worst);
}
