// The offline simulator's ExponentialIntegrator (exact linear part + Lawson RK4) against
// the RKF78 reference on the same Plant::derivatives: every extension, a rate that
// changes, and voltages that change from one hold interval to the next.
#include <gtest/gtest.h>

#include <cmath>
#include <type_traits>

#include "gyro/model/integrator.hpp"

using namespace gyro;

namespace {

struct Trajectory {
  State u;
  StepStatus status = StepStatus::Ok;
  long exponentials = 0;
};

template <class Integ>
Trajectory run(const Plant& plant, double T_s, double dt_s) {
  Integ integ;
  Trajectory r;
  r.u = State(0.1e-6, 0.02e-6, 0, 1e-3);
  const auto n = static_cast<long>(std::llround(T_s / dt_s));
  for (long k = 0; k < n && r.status == StepStatus::Ok; ++k) {
    const double t = static_cast<double>(k) * dt_s;
    PlantInput in;
    // A bias with a slowly turning feedback pair: the held voltages change every period.
    in.V = electrode_voltages({.V_DC = 4.0, .v_xx = 0.3, .v_q = -0.5, .v_x = 0.2 * std::sin(3e3 * t),
                               .v_y = 0.1 * std::cos(2e3 * t)});
    r.status = integ.advance(plant, r.u, t, dt_s, in);
  }
  if constexpr (std::is_same_v<Integ, ExponentialIntegrator>) r.exponentials = integ.exponentials();
  return r;
}

}  // namespace

TEST(ExponentialIntegrator, AgreesWithRkf78WithEveryExtensionAndAVaryingRate) {
  DeviceParams dev = paper_device(0.05, 20);
  dev.tau1_s = 0.02;
  dev.tau2_s = 0.05;
  dev.theta_tau_rad = deg2rad(35);
  dev.k3_N_per_m3 = 2e10;
  dev.dkn_per_s = 0.01;
  dev.mu_per_m2 = 5e13;
  RotationProfile rot = RotationProfile::constant(200);
  rot.add({.kind = RotationTerm::Kind::Sine, .a = 50, .f = 300});
  const Plant plant(dev, rot);
  const Trajectory ref = run<Integrator>(plant, 5e-3, 1e-6);
  const Trajectory fast = run<ExponentialIntegrator>(plant, 5e-3, 1e-6);
  ASSERT_EQ(ref.status, StepStatus::Ok);
  ASSERT_EQ(fast.status, StepStatus::Ok);
  EXPECT_LT((fast.u.head<2>() - ref.u.head<2>()).norm(), 1e-12) << fast.u.transpose() << "\n" << ref.u.transpose();
  EXPECT_LT((fast.u.tail<2>() - ref.u.tail<2>()).norm(), 1e-12 * dev.omega_n());
}

TEST(ExponentialIntegrator, LongHoldIntervalsAreSubStepped) {
  // One advance over 2 ms (the sub-steps, not the caller, keep the phase step small).
  DeviceParams dev = paper_device(0.10, 10);
  dev.set_Q(5000);
  const Plant plant(dev, RotationProfile::constant(300));
  const PlantInput in{.V = electrode_voltages({.V_DC = 4.18, .v_xx = 2.5, .v_q = -5.3})};
  State a(0.1e-6, 0, 0, 0), b = a;
  Integrator rkf;
  ExponentialIntegrator ex;
  ASSERT_EQ(rkf.advance(plant, a, 0, 2e-3, in), StepStatus::Ok);
  ASSERT_EQ(ex.advance(plant, b, 0, 2e-3, in), StepStatus::Ok);
  EXPECT_GT(ex.steps(), 400);  // 0.25 rad of 61.5 krad/s over 2 ms: ~490 sub-steps
  EXPECT_LT((a.head<2>() - b.head<2>()).norm(), 1e-12);
}

TEST(ExponentialIntegrator, ReportsPullIn) {
  const Plant plant(paper_device(0.0, 0.0), RotationProfile{});
  const PlantInput in{.V = electrode_voltages({.V_DC = 30.0})};  // far beyond pull-in
  State u(0.5e-6, 0, 0, 0);
  ExponentialIntegrator ex;
  StepStatus st = StepStatus::Ok;
  for (int k = 0; k < 20000 && st == StepStatus::Ok; ++k) st = ex.advance(plant, u, k * 1e-6, 1e-6, in);
  EXPECT_EQ(st, StepStatus::PullIn);
}
