// rt/runner/src/calibrate.cpp (and the shared deflect ramp): the deflect-and-release never
// commands beyond the voltage limit.
#include <gtest/gtest.h>

#include "gyro/runner/calibrate.hpp"
#include "runner_bench.hpp"

using namespace gyro;
using namespace gyro::test;

TEST(Runner, CommandedVoltagesNeverExceedTheLimit) {
  // A limit below what the deflect-and-release needs (about 5.4 V): clamped and counted,
  // never sent above the limit, in any state.
  Bench b;
  b.cfg.voltage_limit_V = 3.0;
  b.run = std::make_unique<Runner>(b.cfg, b.codec, b.mb.node(0));
  b.dev->send_sample();
  b.run->command(bus::CommandCode::StartCalibration);
  double vmax = 0;
  auto& mon = b.mb.node(2);
  for (int i = 0; i < 30000 && b.run->state() != RunState::Fault; ++i) {
    b.step();
    bus::CanFrame f;
    bus::DriveVoltages d;
    while (mon.receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok)
      if (b.codec.decode(f, d) == bus::CodecStatus::Ok)
        for (double v : d.V) vmax = std::max(vmax, std::abs(v));
  }
  EXPECT_LE(vmax, 3.0);
  EXPECT_GT(b.run->counters().voltage_clamps, 0u);
  // The trim needs about 12 V on some electrodes: refused, not applied clipped.
  EXPECT_EQ(b.run->state(), RunState::Fault);
  EXPECT_EQ(b.run->fault(), FaultCode::TrimRefused);
  EXPECT_FALSE(b.run->results().trimmed);
}

// The procedure itself, stepped directly: settle (the front end's zero), deflect with x1
// and x2 only, release into a free record, then the identification.
TEST(RunnerCalibrate, SettleTakesTheZeroThenDeflectsReleasesAndRecords) {
  RunnerConfig cfg;
  cfg.nominal = paper_device();
  Calibrate cal(cfg);
  cal.reset();
  const Eigen::Vector2d zero(3e-9, -2e-9);  // the front end's offset
  Eigen::Vector2d offset = Eigen::Vector2d::Zero();
  bus::DriveVoltages d;
  RunnerCounters n;
  const double fs = cfg.control_rate_Hz;
  auto step = [&] { return cal.update(zero, offset, d, n); };
  for (long k = 0; k < periods(cfg.settle_s, fs); ++k) {
    EXPECT_EQ(cal.phase(), Calibrate::Phase::Settle);
    step();
    EXPECT_EQ(d.mode, bus::DriveMode::Safe);
  }
  EXPECT_EQ(cal.phase(), Calibrate::Phase::Deflect);
  EXPECT_NEAR((offset - zero).norm(), 0.0, 1e-21);
  const long release = DeflectRamp(cfg.ramp_s, fs).release_periods();
  double vmax = 0;
  for (long k = 0; k < release - 1; ++k) {
    step();
    EXPECT_EQ(d.mode, bus::DriveMode::Excite);
    EXPECT_EQ(d.V[0], d.V[1]);
    for (int e = 2; e < 8; ++e) EXPECT_EQ(d.V[e], 0.0);
    vmax = std::max(vmax, d.V[0]);
  }
  EXPECT_GT(vmax, 5.0);  // about 5.4 V holds 0.1 um on the paper's device
  EXPECT_LT(vmax, 6.0);
  step();  // the release
  EXPECT_EQ(cal.phase(), Calibrate::Phase::Record);
  for (double v : d.V) EXPECT_EQ(v, 0.0);
  for (long k = 0; k < periods(cfg.record_s, fs) - 1; ++k) {
    const ProcedureStatus st = step();
    EXPECT_FALSE(st.recorded);
    EXPECT_EQ(d.mode, bus::DriveMode::Free);
  }
  EXPECT_TRUE(step().recorded);
  EXPECT_EQ(cal.phase(), Calibrate::Phase::Identify);
  EXPECT_EQ(cal.record().size(), static_cast<std::size_t>(periods(cfg.record_s, fs)));
  EXPECT_NEAR(cal.record().x_m.front(), 0.0, 1e-20);  // the zero removed
  EXPECT_EQ(n.voltage_clamps, 0u);
}
