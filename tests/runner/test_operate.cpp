// rt/runner/src/operate.cpp: OPERATE's phases in time (entry, quiet, excite, run) and its
// drive, stepped directly with a synthetic sample.
#include <gtest/gtest.h>

#include "gyro/runner/operate.hpp"

using namespace gyro;

TEST(RunnerOperate, QuietThenExciteThenRunWithOperateDrives) {
  RunnerConfig cfg;
  cfg.nominal = paper_device();
  TrimSolution trim;
  trim.v.V_DC = 4.18;
  trim.k_tuned_N_per_m = 0.92;
  Operate op(cfg);
  op.reset(trim);
  EXPECT_EQ(op.phase(), Operate::Phase::Entry);
  bus::DriveVoltages d;
  RunnerCounters n;
  const double dt = 1.0 / cfg.control_rate_Hz;
  int quiet = 0, excite = 0;
  double t = 0;
  for (int k = 0; k < 5000 && !op.running(); ++k, t += dt) {
    const Operate::Phase before = op.phase();
    op.update(Eigen::Vector2d::Zero(), t, d, n);
    EXPECT_EQ(d.mode, bus::DriveMode::Operate);
    if (before == Operate::Phase::Entry || before == Operate::Phase::Quiet) ++quiet;
    if (before == Operate::Phase::Excite) ++excite;
    if (before == Operate::Phase::Excite && !op.running()) {
      EXPECT_GT(std::abs(d.V[0] - d.V[2]) + std::abs(d.V[1] - d.V[3]), 0.0);  // pushing along x
    }
  }
  ASSERT_TRUE(op.running());
  // The entry's period is also the quiet phase's first: quiet_s + one period.
  EXPECT_EQ(quiet, periods(cfg.quiet_s, cfg.control_rate_Hz) + 1);
  EXPECT_EQ(excite, DeflectRamp(cfg.ramp_s, cfg.control_rate_Hz).release_periods());
  EXPECT_DOUBLE_EQ(op.release_device_s(), t - dt);  // the release period's sample time
  EXPECT_EQ(op.phi_rad(), 0.0);
  EXPECT_EQ(n.voltage_clamps, 0u);
  // A new entry starts over, from the entry.
  op.reset(trim);
  EXPECT_FALSE(op.running());
  EXPECT_EQ(op.phase(), Operate::Phase::Entry);
}
