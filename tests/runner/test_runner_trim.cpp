// rt/runner/src/trim.cpp: refused trims fault (never applied, never clipped), and the trim
// margin is configurable and enforced.
#include <gtest/gtest.h>

#include "runner_bench.hpp"

using namespace gyro;
using namespace gyro::test;

TEST(Runner, RefusedTrimFaults) {
  // The paper's prototype (72 %, 45 deg) cannot be trimmed: FAULT, not a dangerous bias.
  Bench b;
  b.truth = paper_device(0.72, 45);
  b.dev->plant = Plant(b.truth, RotationProfile{});
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  b.run_until(RunState::Fault, 20000);
  EXPECT_EQ(b.run->fault(), FaultCode::TrimRefused);
}

TEST(Runner, TrimMarginIsConfigurableAndEnforced) {
  // The margin must be positive: a zero or negative one would let the trim reach k <= 0.
  for (double bad : {0.0, -0.1, std::nan("")}) {
    Bench b;
    b.cfg.trim_margin_N_per_m = bad;
    EXPECT_THROW(Runner(b.cfg, b.codec, b.mb.node(0)), std::invalid_argument) << bad;
  }
  // At the default margin the demo device trims (k_tuned about 0.92 N/m, above it) ...
  {
    Bench b;
    b.step(5);
    b.run->command(bus::CommandCode::StartCalibration);
    ASSERT_TRUE(b.run_until(RunState::Operate, 20000)) << to_string(b.run->fault());
    EXPECT_GT(b.run->results().trim.k_tuned_N_per_m, b.cfg.trim_margin_N_per_m);
  }
  // ... and a margin above what the optimum leaves refuses it: FAULT, nothing applied.
  Bench b;
  b.cfg.trim_margin_N_per_m = 1.0;
  b.run = std::make_unique<Runner>(b.cfg, b.codec, b.mb.node(0));
  b.dev->send_sample();
  b.run->command(bus::CommandCode::StartCalibration);
  b.run_until(RunState::Fault, 20000);
  EXPECT_EQ(b.run->fault(), FaultCode::TrimRefused);
  EXPECT_FALSE(b.run->results().trimmed);
  b.step(5);
  const auto d = drives_seen(b);
  ASSERT_FALSE(d.empty());
  EXPECT_EQ(d.back().mode, bus::DriveMode::Safe);
  for (const auto& x : d) EXPECT_NE(x.mode, bus::DriveMode::Operate);
}
