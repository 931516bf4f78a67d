// plant_emulator/emulator/src/emulator.cpp: the device on the bus stepped in process with
// fake wall time: the lockstep protocol (answers, repeats, stale drives, bad frames,
// re-sends), the deadline in both modes, realtime ticks (the latency statistics: tests/process_helper).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>

#include "emulator_harness.hpp"

using namespace gyro;
using namespace gyro::emu;
using namespace gyro::emu::test;

// --- lockstep protocol ---------------------------------------------------------------

TEST(EmulatorLockstep, StartSendsSampleZeroAndEachDriveIsAnsweredOnePeriodLater) {
  Harness h(config());
  EXPECT_TRUE(h.take().empty());  // nothing before start
  h.emu.start(0);
  auto s = h.take();
  ASSERT_EQ(s.size(), 1u);
  EXPECT_EQ(s[0].seq, 0);
  EXPECT_EQ(s[0].device_time_ns, 0u);
  EXPECT_EQ(s[0].status, 0);
  for (int k = 1; k <= 50; ++k) {
    h.drive(static_cast<std::uint16_t>(k - 1));
    s = h.take();
    ASSERT_EQ(s.size(), 1u) << k;
    EXPECT_EQ(s[0].seq, k);
    EXPECT_EQ(s[0].device_time_ns, 5000u * k);  // dt = 1/200 kHz = 5 us
  }
  EXPECT_EQ(h.emu.periods(), 50u);
  EXPECT_DOUBLE_EQ(h.emu.device_time_s(), 50 * 5e-6);
  EXPECT_EQ(h.emu.stats().drives_accepted, 50u);
  EXPECT_EQ(h.emu.stats().stale_drives, 0u);
  EXPECT_EQ(h.emu.stats().drives_lost, 0u);
}

TEST(EmulatorLockstep, SequenceWrapsAround) {
  auto c = config();
  c.emulator.control_rate_Hz = 20000;  // fewer integrator steps per period
  Harness h(c);
  h.emu.start(0);
  h.take();
  const auto s = h.run(65540);
  ASSERT_EQ(s.size(), 65540u);
  EXPECT_EQ(s.back().seq, (65540) & 0xFFFF);
  EXPECT_EQ(h.emu.stats().stale_drives, 0u);
  EXPECT_EQ(h.emu.stats().drives_lost, 0u);
}

TEST(EmulatorLockstep, CapacitancesDecodeToTheDeflectionWithinTheNoise) {
  auto c = config(0.1, 10);
  c.emulator.noise_m = 1e-9;
  c.emulator.x0_m = 0.1e-6;
  Harness h(c);
  h.emu.start(0);
  h.take();
  const ElectrodeGeometry& el = c.model.device.el;
  double sum = 0, sum2 = 0, max_err = 0;
  const int n = 2000;
  double max_x = 0;
  for (int i = 0; i < n; ++i) {
    h.drive(h.emu.last_sample_seq());
    auto s = h.take();
    ASSERT_EQ(s.size(), 1u);
    const Eigen::Vector2d q = decoded_deflection(el, s[0]);
    const Eigen::Vector2d e = q - h.emu.state().head<2>();
    sum += e.x() + e.y();
    sum2 += e.squaredNorm();
    max_err = std::max(max_err, e.cwiseAbs().maxCoeff());
    max_x = std::max(max_x, std::abs(h.emu.state().x()));
  }
  const double rms = std::sqrt(sum2 / (2 * n)), mean = sum / (2 * n);
  EXPECT_GT(max_x, 0.09e-6);  // it oscillates
  EXPECT_NEAR(rms, 1e-9, 0.08e-9);
  EXPECT_LT(std::abs(mean), 0.1e-9);
  EXPECT_LT(max_err, 5e-9);

  // Without noise the read-out is exact to the quantisation (1e-6 fF ~ 0.2 pm).
  auto c0 = c;
  c0.emulator.noise_m = 0;
  Harness h0(c0);
  h0.emu.start(0);
  h0.take();
  for (int i = 0; i < 200; ++i) {
    h0.drive(h0.emu.last_sample_seq());
    auto s = h0.take();
    const Eigen::Vector2d e = decoded_deflection(el, s.at(0)) - h0.emu.state().head<2>();
    ASSERT_LT(e.cwiseAbs().maxCoeff(), 1e-12);
  }
}

TEST(EmulatorLockstep, TheReleasedMassOscillatesAtTheNaturalFrequency) {
  auto c = config();
  c.emulator.x0_m = 0.1e-6;
  Harness h(c);
  h.emu.start(0);
  h.take();
  // Zero crossings of x over 2 ms: f = 9.79 kHz.
  int crossings = 0;
  double prev = h.emu.state().x(), first = -1, last = -1;
  for (int i = 0; i < 400; ++i) {
    h.drive(h.emu.last_sample_seq());
    const double x = h.emu.state().x();
    if ((prev > 0) != (x > 0)) {
      const double t = h.emu.device_time_s() - h.emu.dt_s() * x / (x - prev);
      if (first < 0) first = t;
      last = t;
      ++crossings;
    }
    prev = x;
  }
  ASSERT_GT(crossings, 10);
  const double f = 0.5 * (crossings - 1) / (last - first);
  EXPECT_NEAR(f, c.model.device.natural_frequency_Hz(), 2.0);
}

TEST(EmulatorLockstep, SafeModeAppliesZeroVoltsWhateverTheFrameSays) {
  auto c = config(0.1, 10);
  c.emulator.x0_m = 0.05e-6;
  Harness safe(c), zero(c), driven(c);
  for (Harness* h : {&safe, &zero, &driven}) {
    h->emu.start(0);
    h->take();
  }
  const std::array<double, 8> V{15, -15, 10, 0, 15, 5, -7, 20};
  safe.run(300, V, bus::DriveMode::Safe);
  zero.run(300, {}, bus::DriveMode::Operate);
  driven.run(300, V, bus::DriveMode::Operate);
  for (double v : safe.emu.applied_voltages().Vx) EXPECT_EQ(v, 0.0);
  for (double v : safe.emu.applied_voltages().Vy) EXPECT_EQ(v, 0.0);
  EXPECT_EQ(safe.emu.stats().safe_drives, 300u);
  // Zero force: the same trajectory as 0 V, bit for bit.
  EXPECT_EQ(safe.emu.state(), zero.emu.state());
  // and the voltages would have moved it a lot.
  EXPECT_GT((driven.emu.state() - zero.emu.state()).head<2>().norm(), 0.01e-6);
  EXPECT_EQ(driven.emu.applied_voltages().Vx[0], 15.0);
  EXPECT_EQ(driven.emu.applied_voltages().Vy[3], 20.0);
}

TEST(EmulatorLockstep, ElectrodeOrderIsX1ToX4ThenY1ToY4) {
  // A voltage on x1 (gap d - x) pulls towards +x; on y3 (gap d + y) towards -y.
  auto c = config();
  Harness hx(c), hy(c);
  hx.emu.start(0);
  hy.emu.start(0);
  hx.run(20, {10, 0, 0, 0, 0, 0, 0, 0});
  hy.run(20, {0, 0, 0, 0, 0, 0, 10, 0});
  EXPECT_GT(hx.emu.state().x(), 1e-10);
  EXPECT_LT(std::abs(hx.emu.state().y()), 0.2 * hx.emu.state().x());  // N d / g cross pull
  EXPECT_LT(hy.emu.state().y(), -1e-10);
  EXPECT_LT(std::abs(hy.emu.state().x()), 0.2 * std::abs(hy.emu.state().y()));
}

TEST(EmulatorLockstep, VoltagesAreClampedToTheConfiguredLimit) {
  auto c = config();
  c.emulator.voltage_limit_V = 20;  // the bus carries up to 50 V
  Harness h(c);
  h.emu.start(0);
  h.run(1, {30, -45, 20, 0, 0, 0, 0, -20.5});
  EXPECT_EQ(h.emu.applied_voltages().Vx[0], 20.0);
  EXPECT_EQ(h.emu.applied_voltages().Vx[1], -20.0);
  EXPECT_EQ(h.emu.applied_voltages().Vx[2], 20.0);
  EXPECT_EQ(h.emu.applied_voltages().Vy[3], -20.0);
  EXPECT_EQ(h.emu.stats().voltages_clamped, 3u);
}

TEST(EmulatorLockstep, StaleAndOutOfOrderDrivesAreIgnoredAndCounted) {
  Harness h(config());
  h.drive(0);  // before start: nothing to answer
  EXPECT_EQ(h.emu.stats().stale_drives, 1u);
  h.emu.start(0);
  h.take();
  h.drive(5);  // answers a sample never sent
  EXPECT_TRUE(h.take().empty());
  EXPECT_EQ(h.emu.periods(), 0u);
  EXPECT_EQ(h.emu.stats().stale_drives, 2u);
  h.drive(0);
  EXPECT_EQ(h.take().size(), 1u);
  const auto again = h.drive_frame(0);  // answering sample 0 again: stale now
  h.emu.on_frame(again, 0);
  h.emu.on_frame(again, 0);
  EXPECT_TRUE(h.take().empty());
  EXPECT_EQ(h.emu.stats().stale_drives, 4u);
  EXPECT_EQ(h.emu.periods(), 1u);
  EXPECT_EQ(h.emu.stats().drives_accepted, 1u);
}

TEST(EmulatorLockstep, BadFramesAreCountedByCodecStatusNeverActedOn) {
  Harness h(config());
  h.emu.start(0);
  h.take();
  bus::CanFrame f = h.drive_frame(0);
  f.data[10] ^= 0x40;  // bad CRC
  h.emu.on_frame(f, 0);
  EXPECT_EQ(bad(h.emu, bus::CodecStatus::BadCheck), 1u);
  bus::CanFrame s = h.drive_frame(0);
  s.len = 32;  // wrong length
  h.emu.on_frame(s, 0);
  EXPECT_EQ(bad(h.emu, bus::CodecStatus::WrongLength), 1u);
  bus::CanFrame u = h.drive_frame(0);
  u.id = 0x333;  // foreign ID
  h.emu.on_frame(u, 0);
  EXPECT_EQ(bad(h.emu, bus::CodecStatus::UnknownId), 1u);
  bus::CanFrame e;
  e.error = true;
  e.id = 0x40;
  e.len = 8;
  h.emu.on_frame(e, 0);
  EXPECT_EQ(bad(h.emu, bus::CodecStatus::ErrorFrame), 1u);
  // Out-of-range voltage on the wire (beyond the bus' 50 V) and an unknown mode.
  bus::CanFrame r = h.drive_frame(0);
  const std::int32_t big = 60000000;  // 60 V in 1 uV counts
  std::memcpy(&r.data[8], &big, 4);
  bus::seal(r);
  h.emu.on_frame(r, 0);
  bus::CanFrame m = h.drive_frame(0);
  m.data[4] = 9;
  bus::seal(m);
  h.emu.on_frame(m, 0);
  EXPECT_EQ(bad(h.emu, bus::CodecStatus::OutOfRange), 2u);
  // A command with a NaN argument.
  bus::Command c;
  c.code = bus::CommandCode::AddPerturbation;
  bus::CanFrame cf;
  ASSERT_EQ(h.codec.encode(c, cf), bus::CodecStatus::Ok);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&cf.data[4], &nan, 4);
  bus::seal(cf);
  h.emu.on_frame(cf, 0);
  EXPECT_EQ(bad(h.emu, bus::CodecStatus::NonFinite), 1u);
  EXPECT_EQ(h.emu.stats().bad_frames_total(), 7u);
  EXPECT_EQ(h.emu.periods(), 0u);
  EXPECT_TRUE(h.take().empty());
  // Random bytes on every ID never crash and never advance the plant.
  std::mt19937 rng(3);
  for (int i = 0; i < 5000; ++i) {
    bus::CanFrame g;
    g.id = rng() % 2 ? 0x110 : 0x050;
    g.fd = true;
    g.len = bus::fd_length_for_dlc(rng() % 16);
    for (auto& b : g.data) b = static_cast<std::uint8_t>(rng());
    h.emu.on_frame(g, 0);
  }
  EXPECT_EQ(h.emu.periods(), 0u);
  // ... and the real drive still works.
  h.drive(0);
  EXPECT_EQ(h.take().size(), 1u);
}

TEST(EmulatorLockstep, OtherNodesTrafficIsIgnored) {
  Harness h(config());
  h.emu.start(0);
  h.take();
  bus::StatusReport st;
  bus::AngleOutput an;
  bus::IdentifiedParams ip;
  bus::CanFrame f;
  ASSERT_EQ(h.codec.encode(st, f), bus::CodecStatus::Ok);
  h.emu.on_frame(f, 0);
  ASSERT_EQ(h.codec.encode(an, f), bus::CodecStatus::Ok);
  h.emu.on_frame(f, 0);
  ASSERT_EQ(h.codec.encode(ip, f), bus::CodecStatus::Ok);
  h.emu.on_frame(f, 0);
  EXPECT_EQ(h.emu.stats().ignored_frames, 3u);
  EXPECT_EQ(h.emu.stats().bad_frames_total(), 0u);
  h.command(bus::CommandCode::StartCalibration);
  h.command(bus::CommandCode::Rearm);
  EXPECT_EQ(h.emu.stats().commands_for_runner, 2u);
  EXPECT_FALSE(h.emu.stop_requested());
}

TEST(EmulatorLockstep, ResendsSampleZeroUntilTheFirstDrive) {
  Harness h(config());
  h.emu.start(0);
  EXPECT_EQ(h.take().size(), 1u);
  h.wall = 0.05;
  h.emu.poll(h.wall);
  EXPECT_TRUE(h.take().empty());
  EXPECT_NEAR(h.emu.next_event_wall_s(), 0.1, 1e-12);
  h.wall = 0.1;
  h.emu.poll(h.wall);
  auto s = h.take();
  ASSERT_EQ(s.size(), 1u);
  EXPECT_EQ(s[0].seq, 0);
  h.wall = 0.2;
  h.emu.poll(h.wall);
  EXPECT_EQ(h.take().size(), 1u);
  EXPECT_EQ(h.emu.stats().resends, 2u);
  h.drive(0);
  EXPECT_EQ(h.take().size(), 1u);
  h.wall = 0.35;  // no more re-sends once the pair is running
  h.emu.poll(h.wall);
  EXPECT_TRUE(h.take().empty());
}

// --- deadline ------------------------------------------------------------------------

TEST(EmulatorDeadline, ArmedByTheFirstValidDrive) {
  Harness h(config());
  h.emu.start(0);
  h.wall = 5.0;  // a runner that comes late
  h.emu.poll(h.wall);
  EXPECT_FALSE(h.emu.deadline_tripped());
  auto s = h.take();
  ASSERT_EQ(s.size(), 2u);  // sample 0 and one re-send of it
  EXPECT_EQ(s[1].seq, 0);
  EXPECT_EQ(s[1].status, 0);
  auto c = config();
  c.emulator.mode = Mode::Realtime;
  c.emulator.control_rate_Hz = 10000;
  c.emulator.deadline_s = 1e-3;
  Harness r(c);
  r.emu.start(0);
  for (int i = 1; i <= 50; ++i) r.emu.tick(i * 1e-4);
  EXPECT_FALSE(r.emu.deadline_tripped());
  EXPECT_EQ(r.emu.stats().deadline_trips, 0u);
}

TEST(EmulatorDeadline, LockstepTripsToSafeAndRecovers) {
  auto c = config();
  c.emulator.deadline_s = 0.5;
  Harness h(c);
  h.emu.start(0);
  h.take();
  const std::array<double, 8> V{5, 5, 5, 5, 5, 5, 5, 5};
  h.drive(0, V);
  h.take();
  EXPECT_EQ(h.emu.applied_voltages().Vx[0], 5.0);
  h.wall = 0.4;
  h.emu.poll(h.wall);
  EXPECT_FALSE(h.emu.deadline_tripped());
  EXPECT_TRUE(h.take().empty());
  h.wall = 0.5;
  EXPECT_NEAR(h.emu.next_event_wall_s(), 0.5, 1e-12);
  h.emu.poll(h.wall);
  EXPECT_TRUE(h.emu.deadline_tripped());
  EXPECT_EQ(h.emu.stats().deadline_trips, 1u);
  EXPECT_EQ(h.emu.applied_voltages().Vx[0], 0.0);
  auto s = h.take();  // the runner is told at once: sample 1 again, with the bit
  ASSERT_EQ(s.size(), 1u);
  EXPECT_EQ(s[0].seq, 1);
  EXPECT_TRUE(s[0].status & kSampleDriveDeadline);
  h.wall = 0.6;  // and again every resend_s while tripped
  h.emu.poll(h.wall);
  s = h.take();
  ASSERT_EQ(s.size(), 1u);
  EXPECT_TRUE(s[0].status & kSampleDriveDeadline);
  // A valid drive recovers; its voltages apply.
  h.drive(1, V);
  EXPECT_FALSE(h.emu.deadline_tripped());
  EXPECT_EQ(h.emu.stats().deadline_recoveries, 1u);
  EXPECT_EQ(h.emu.applied_voltages().Vx[0], 5.0);
  s = h.take();
  ASSERT_EQ(s.size(), 1u);
  EXPECT_EQ(s[0].seq, 2);
  EXPECT_FALSE(s[0].status & kSampleDriveDeadline);
  // Stale drives do not hold the deadline off.
  h.wall = 0.9;
  h.drive(1);
  h.wall = 1.1;
  h.emu.poll(h.wall);
  EXPECT_TRUE(h.emu.deadline_tripped());
  EXPECT_EQ(h.emu.stats().deadline_trips, 2u);
}

TEST(EmulatorDeadline, RealtimeTripsAfterDeadlinePeriodsAndRecovers) {
  auto c = config();
  c.emulator.mode = Mode::Realtime;
  c.emulator.control_rate_Hz = 10000;
  c.emulator.time_scale = 1.0;
  c.emulator.deadline_s = 1e-3;  // 10 ticks of 100 us
  Harness h(c);
  EXPECT_EQ(h.emu.deadline_periods(), 10u);
  h.emu.start(0);
  h.take();
  const std::array<double, 8> V{3, 0, 0, 0, 0, 0, 0, 0};
  h.drive(0, V);
  for (int i = 1; i <= 9; ++i) {
    h.emu.tick(i * 1e-4);
    EXPECT_FALSE(h.emu.deadline_tripped()) << i;
    EXPECT_EQ(h.emu.applied_voltages().Vx[0], 3.0);
  }
  h.emu.tick(10e-4);
  EXPECT_TRUE(h.emu.deadline_tripped());
  EXPECT_EQ(h.emu.applied_voltages().Vx[0], 0.0);
  h.wall = 1;
  auto s = h.take();
  ASSERT_EQ(s.size(), 10u);
  EXPECT_FALSE(s[8].status & kSampleDriveDeadline);
  EXPECT_TRUE(s[9].status & kSampleDriveDeadline);
  h.drive(s.back().seq, V);
  EXPECT_FALSE(h.emu.deadline_tripped());
  h.emu.tick(11e-4);
  EXPECT_EQ(h.emu.applied_voltages().Vx[0], 3.0);
  s = h.take();
  ASSERT_EQ(s.size(), 1u);
  EXPECT_FALSE(s[0].status & kSampleDriveDeadline);
}

// --- realtime ------------------------------------------------------------------------

TEST(EmulatorRealtime, TicksAdvanceWithTheLatestVoltagesAndAcceptLateAnswers) {
  auto c = config();
  c.emulator.mode = Mode::Realtime;
  c.emulator.control_rate_Hz = 20000;
  Harness h(c);
  h.emu.start(0);
  for (int i = 1; i <= 5; ++i) h.emu.tick(i * 5e-5);
  EXPECT_EQ(h.emu.periods(), 5u);
  h.wall = 1;
  EXPECT_EQ(h.take().size(), 6u);  // seq 0..5, one per tick, without any drive
  h.drive(3, {1, 0, 0, 0, 0, 0, 0, 0});  // answers an older sample: fine, late
  h.drive(4, {2, 0, 0, 0, 0, 0, 0, 0});  // the latest wins
  EXPECT_EQ(h.emu.stats().drives_accepted, 2u);
  EXPECT_EQ(h.emu.stats().late_drives, 2u);
  EXPECT_EQ(h.emu.stats().max_drive_lag, 2u);
  h.emu.tick(6 * 5e-5);
  EXPECT_EQ(h.emu.applied_voltages().Vx[0], 2.0);
  h.drive(9);  // a sample not yet produced
  EXPECT_EQ(h.emu.stats().stale_drives, 1u);
  h.drive_seq = 1;  // a drive whose own counter went backwards
  h.drive(6);
  EXPECT_EQ(h.emu.stats().stale_drives, 2u);
  EXPECT_EQ(h.emu.periods(), 6u);  // drives never advance the plant in realtime
  EXPECT_DOUBLE_EQ(c.emulator.period_wall_s(), 5e-5);
}

TEST(EmulatorRealtime, TimeScaleSetsTheWallPeriod) {
  EmulatorOptions o;
  o.control_rate_Hz = 200000;
  o.time_scale = 0.05;  // 10 kHz wall loop for a 200 kHz device-time rate
  EXPECT_DOUBLE_EQ(o.period_wall_s(), 1e-4);
}
