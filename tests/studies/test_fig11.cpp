// The six cases of Fig. 11 (offline studies).
#include <gtest/gtest.h>

#include <cmath>

#include "studies.hpp"

using namespace gyro;

namespace {
DeviceParams device(double h_rel = 0.10, double alpha_deg = 10) { return paper_device(h_rel, alpha_deg); }
}  // namespace

TEST(Fig11, SixCases) {
  const sim::PaperSetup ps;
  const TrimSolution trim = solve_optimal_trim(device());
  auto err = [&](sim::Case c) {
    const auto r = sim::run_scenario(sim::fig11_case(c, ps, trim));
    EXPECT_EQ(r.status, StepStatus::Ok);
    return std::abs((r.phi_end_rad - r.ideal_end_rad) / r.ideal_end_rad);
  };
  const double a = err(sim::Case::a), b = err(sim::Case::b), c = err(sim::Case::c), d = err(sim::Case::d),
               e = err(sim::Case::e), f = err(sim::Case::f);
  EXPECT_LT(a, 0.02);
  EXPECT_GE(b, 0.50);
  EXPECT_GE(c, 0.20);
  EXPECT_LT(d, 0.05);
  EXPECT_GE(e, 0.20);
  EXPECT_LT(f, 0.05);
  EXPECT_LE(4 * f, e);
}
