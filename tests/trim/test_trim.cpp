// Electrostatic trim (eqs. 31-34) and its refusals.
#include <gtest/gtest.h>

#include <cmath>

#include "gyro/trim/trim.hpp"

using namespace gyro;

namespace {
DeviceParams device(double h_rel = 0.10, double alpha_deg = 10) { return paper_device(h_rel, alpha_deg); }
}  // namespace

TEST(Trim, OptimalBiasIsPapers420V) {
  const TrimSolution s = solve_optimal_trim(device());
  EXPECT_NEAR(s.v.V_DC, 4.20, 0.05);
  // the optimum is a maximum of the trace
  EXPECT_GT(s.k_tuned_N_per_m, solve_trim(device(), s.v.V_DC - 0.2).k_tuned_N_per_m);
  EXPECT_GT(s.k_tuned_N_per_m, solve_trim(device(), s.v.V_DC + 0.2).k_tuned_N_per_m);
}

TEST(Trim, TunedStiffnessIsIsotropic) {
  for (double a : {10.0, -25.0, 40.0, 70.0}) {
    const TrimSolution s = solve_optimal_trim(device(0.08, a));
    EXPECT_NEAR(s.K_total(0, 1), 0.0, 1e-14) << a;
    EXPECT_NEAR(s.K_total(1, 0), 0.0, 1e-14) << a;
    EXPECT_NEAR(s.K_total(0, 0), s.K_total(1, 1), 1e-13) << a;
    EXPECT_GT(s.k_tuned_N_per_m, 0);
    // eqs. (33)/(34): only the stiffer axis is tuned down
    if (std::cos(2 * deg2rad(a)) >= 0) EXPECT_EQ(s.v.v_yy, 0.0); else EXPECT_EQ(s.v.v_xx, 0.0);
  }
}

TEST(Trim, RefusesAnUnstableTrimAndSaysWhy) {
  // The paper's prototype: h/kn = 72 %, alpha = 45 deg.
  try {
    solve_optimal_trim(device(0.72, 45));
    FAIL() << "trim accepted";
  } catch (const TrimRefused& e) {
    EXPECT_NE(std::string(e.what()).find("unstable"), std::string::npos) << e.what();
  }
  // A margin refuses a trim that would be stable but too soft.
  const TrimSolution s = solve_optimal_trim(device());
  EXPECT_THROW(solve_optimal_trim(device(), s.k_tuned_N_per_m + 0.01), TrimRefused);
  EXPECT_THROW(solve_trim(device(), std::nan("")), std::invalid_argument);
}

TEST(Trim, StatusVariantMatchesTheThrowingOne) {
  const TrimSolution opt = solve_optimal_trim(device());
  TrimSolution s;
  ASSERT_EQ(solve_trim_status(device(0.11, 12), opt.v.V_DC, 0.05, s), TrimStatus::Ok);
  const TrimSolution t = solve_trim(device(0.11, 12), opt.v.V_DC, 0.05);
  EXPECT_EQ(s.v.v_xx, t.v.v_xx);
  EXPECT_EQ(s.v.v_q, t.v.v_q);
  EXPECT_EQ(s.k_tuned_N_per_m, t.k_tuned_N_per_m);
  // A refusal is a status, not an exception; so is bad input.
  EXPECT_EQ(solve_trim_status(device(0.72, 45), opt.v.V_DC, 0.05, s), TrimStatus::Refused);
  EXPECT_THROW(solve_trim(device(0.72, 45), opt.v.V_DC, 0.05), TrimRefused);
  EXPECT_EQ(solve_trim_status(device(), std::nan(""), 0.05, s), TrimStatus::BadInput);
  DeviceParams bad = device();
  bad.h_N_per_m = std::nan("");
  EXPECT_EQ(solve_trim_status(bad, opt.v.V_DC, 0.05, s), TrimStatus::BadInput);
}
