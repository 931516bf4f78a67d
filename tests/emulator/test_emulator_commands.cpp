// plant_emulator/emulator/src/emulator.cpp, its commands: rotation profiles,
// perturbations, Stop.
#include <gtest/gtest.h>

#include <cmath>

#include "emulator_harness.hpp"

using namespace gyro;
using namespace gyro::emu;
using namespace gyro::emu::test;

// --- commands ------------------------------------------------------------------------

namespace {
// Pattern angle after n periods of free oscillation (0 V), from x0 along x.
double free_pattern_angle(Harness& h, int n) {
  const double w = h.emu.plant().params().omega_n();
  PatternAngleTracker tr;
  for (int i = 0; i < n; ++i) {
    h.drive(h.emu.last_sample_seq());
    h.take();
    tr.update(orbit(h.emu.state(), w).phi_rad);
  }
  return tr.value();
}
}  // namespace

TEST(EmulatorCommands, SetRotationProfileMakesTheFreePatternPrecess) {
  auto c = config();  // isotropic, undamped: angular gain exactly 1
  c.emulator.x0_m = 0.1e-6;
  Harness still(c), turning(c);
  still.emu.start(0);
  turning.emu.start(0);
  still.take();
  turning.take();
  const double phi0 = free_pattern_angle(still, 200);
  free_pattern_angle(turning, 200);
  turning.command(bus::CommandCode::SetRotationProfile, 0, 100.0);  // from t = 1 ms
  EXPECT_EQ(turning.emu.stats().commands_applied, 1u);
  EXPECT_DOUBLE_EQ(turning.emu.plant().rotation().rate(turning.emu.device_time_s()), 100.0);
  const double phi_still = free_pattern_angle(still, 1000);
  const double phi = free_pattern_angle(turning, 1000);  // 5 ms at 100 rad/s: -0.5 rad
  EXPECT_NEAR(phi_still - phi0, 0.0, 1e-6);
  EXPECT_NEAR(turning.emu.ideal_angle_rad(), -0.5, 1e-9);
  EXPECT_NEAR(phi, -0.5, 2e-3);
  // Back to zero rate: the pattern stays where it is, the ideal angle too.
  turning.command(bus::CommandCode::SetRotationProfile, 0, 0.0);
  const double phi_after = free_pattern_angle(turning, 400);
  EXPECT_NEAR(phi_after, phi, 2e-3);
  EXPECT_NEAR(turning.emu.ideal_angle_rad(), -0.5, 1e-9);
}

TEST(EmulatorCommands, SineRotationStartsAtTheCurrentDeviceTime) {
  Harness h(config());
  h.emu.start(0);
  h.take();
  h.run(100);  // t0 = 0.5 ms
  const double t0 = h.emu.device_time_s();
  h.command(bus::CommandCode::SetRotationProfile, 1, 10.0, 50.0, 100.0);
  const RotationProfile& r = h.emu.plant().rotation();
  EXPECT_NEAR(r.rate(t0), 10.0, 1e-9);
  EXPECT_NEAR(r.rate(t0 + 2.5e-3), 60.0, 1e-9);  // a quarter period of 100 Hz
  h.command(bus::CommandCode::SetRotationProfile, 1, 0, 1, -5);  // negative frequency
  h.command(bus::CommandCode::SetRotationProfile, 7, 0, 1, 5);   // unknown kind
  EXPECT_EQ(h.emu.stats().commands_rejected, 2u);
  EXPECT_NEAR(h.emu.plant().rotation().rate(t0), 10.0, 1e-9);
}

TEST(EmulatorCommands, AddPerturbationChangesTheStiffness) {
  auto c = config(0.1, 10);
  Harness h(c);
  h.emu.start(0);
  const double kn = c.model.device.kn_N_per_m;
  const Eigen::Matrix2d K0 = h.emu.plant().params().K(0);
  h.command(bus::CommandCode::AddPerturbation, 0, 0.01, 0.3);
  Eigen::Matrix2d want = K0 + anisoelastic(0.01 * kn, 0.3);
  EXPECT_LT((h.emu.plant().params().K(0) - want).norm(), 1e-7 * kn);  // float32 args
  EXPECT_NEAR(h.emu.plant().params().perturb_h_N_per_m, 0.01 * kn, 1e-8);
  // A second one adds as a matrix sum.
  h.command(bus::CommandCode::AddPerturbation, 0, 0.02, -0.5);
  want += anisoelastic(0.02 * kn, -0.5);
  EXPECT_LT((h.emu.plant().params().K(0) - want).norm(), 1e-7 * kn);
  // The configured imperfection is untouched (it is what the runner identifies).
  EXPECT_DOUBLE_EQ(h.emu.plant().params().h_N_per_m, 0.1 * kn);
  EXPECT_EQ(h.emu.stats().commands_applied, 2u);
  // A perturbation that leaves a principal stiffness <= 0 is refused.
  h.command(bus::CommandCode::AddPerturbation, 0, 1.5, 0.0);
  EXPECT_EQ(h.emu.stats().commands_rejected, 1u);
  EXPECT_LT((h.emu.plant().params().K(0) - want).norm(), 1e-7 * kn);
  // The dynamics follow: an x release now couples into y through the perturbation.
  auto c2 = config();
  c2.emulator.x0_m = 0.1e-6;
  Harness a(c2), b(c2);
  a.emu.start(0);
  b.emu.start(0);
  b.command(bus::CommandCode::AddPerturbation, 0, 0.01, 0.3);
  a.run(400);
  b.run(400);
  EXPECT_LT(std::abs(a.emu.state().y()), 1e-15);
  EXPECT_GT(std::abs(b.emu.state().y()), 1e-9);
}

TEST(EmulatorCommands, StopRequestsAnExit) {
  Harness h(config());
  h.emu.start(0);
  EXPECT_FALSE(h.emu.stop_requested());
  h.command(bus::CommandCode::Stop);
  EXPECT_TRUE(h.emu.stop_requested());
}

// The truth report: a free pattern under rotation follows -int Omega dt (angular gain 1 on
// an isotropic device), at the truth's own device time, unwrapped past pi/2.
TEST(EmulatorCommands, TruePatternAngleFollowsTheIdealAngleAtItsOwnTime) {
  auto c = config();
  c.emulator.x0_m = 0.1e-6;
  c.model.rotation = RotationProfile::constant(400.0);
  Harness h(c);
  h.emu.start(0);
  h.take();
  EXPECT_NEAR(h.emu.true_pattern_angle_rad(), 0.0, 1e-12);  // at rest: the principal value
  std::vector<double> ideal{h.emu.ideal_angle_rad()};  // by device period
  double worst = 0;
  for (int i = 0; i < 1200; ++i) {  // 6 ms at 400 rad/s: -2.4 rad
    h.drive(h.emu.last_sample_seq());
    h.take();
    ideal.push_back(h.emu.ideal_angle_rad());
    if (h.emu.periods() < 2 * h.emu.truth_delay_periods() + 1) continue;
    const auto k = static_cast<std::size_t>(std::llround(h.emu.true_pattern_device_time_s() / h.emu.dt_s()));
    worst = std::max(worst, std::abs(h.emu.true_pattern_angle_rad() - ideal[k]));
  }
  EXPECT_LT(worst, 2e-4);
  EXPECT_LT(h.emu.true_pattern_angle_rad(), -2.3);
  EXPECT_NEAR(h.emu.true_pattern().a_m(), 0.1e-6, 1e-9);
}

// DeviceTruth frames: one for each device period that is a multiple of truth_every, with
// the truth and -int Omega dt of that period; none with truth_every = 0.
TEST(EmulatorCommands, DeviceTruthFramesCarryTheTruthOfTheirPeriod) {
  auto c = config();
  c.emulator.x0_m = 0.1e-6;
  c.model.rotation = RotationProfile::constant(400.0);
  c.emulator.truth_every = 100;
  Harness h(c);
  h.emu.start(0);
  h.take();
  std::vector<double> ideal{h.emu.ideal_angle_rad()}, truth;  // by device period
  for (int i = 0; i < 1000; ++i) {
    h.drive(h.emu.last_sample_seq());
    h.take();
    ideal.push_back(h.emu.ideal_angle_rad());
    if (h.emu.periods() >= h.emu.truth_delay_periods()) truth.push_back(h.emu.true_pattern_angle_rad());
  }
  EXPECT_EQ(h.bad, 0);
  ASSERT_GE(h.truths.size(), 9u);
  EXPECT_EQ(h.emu.stats().truth_frames, h.truths.size());
  for (std::size_t i = 0; i < h.truths.size(); ++i) {
    const bus::DeviceTruth& t = h.truths[i];
    EXPECT_EQ(t.seq, i);
    EXPECT_EQ(t.device_time_ns % 500000u, 0u);  // 100 periods of 5 us
    const auto k = static_cast<std::size_t>(t.device_time_ns / 5000u);
    EXPECT_NEAR(t.ideal_rad, ideal[k], 1e-6);
    EXPECT_NEAR(t.theta_true_rad, truth[k], 1e-6);
    EXPECT_FLOAT_EQ(t.Omega_rad_s, 400.0f);
    EXPECT_NEAR(t.a_m, 0.1e-6, 1e-9);
  }
  c.emulator.truth_every = 0;
  Harness off(c);
  off.emu.start(0);
  off.run(500);
  EXPECT_TRUE(off.truths.empty());
}
