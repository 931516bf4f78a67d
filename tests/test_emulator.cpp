// plant_emulator/ gyro::emu::Emulator: the device on the bus, stepped in process with fake
// wall time (lockstep and realtime protocol, deadline, commands, faults, configuration),
// and one two-process smoke test of the gyro-emulator binary over the UDP bus.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <thread>

#include "gyro/bus/udp_bus.hpp"
#include "gyro/model/electrostatics.hpp"
#include "gyro/emulator/emulator.hpp"
#include "gyro/model/readout.hpp"

using namespace gyro;
using namespace gyro::emu;
namespace fs = std::filesystem;

namespace {

EmulatorConfig config(double h_rel = 0, double alpha_deg = 0) {
  EmulatorConfig c;
  c.model.device = paper_device(h_rel, alpha_deg);
  c.emulator.noise_m = 0;
  return c;
}

// A fake runner: decodes what the emulator sends, answers with drives.
struct Harness {
  explicit Harness(const EmulatorConfig& c) : emu(c), codec(c.bus) {}
  Emulator emu;
  bus::FrameCodec codec;
  double wall = 0;
  std::uint16_t drive_seq = 0;

  // Everything due at `wall`, decoded (a frame that does not decode is counted in bad).
  std::vector<bus::CapacitanceSample> take() {
    std::vector<bus::CapacitanceSample> v;
    bus::CanFrame f;
    while (emu.pop_output(wall, f)) {
      bus::CapacitanceSample s;
      if (codec.decode(f, s) == bus::CodecStatus::Ok) v.push_back(s);
      else ++bad;
    }
    return v;
  }
  bus::CanFrame drive_frame(std::uint16_t answers, const std::array<double, 8>& V = {},
                            bus::DriveMode mode = bus::DriveMode::Operate) {
    bus::DriveVoltages d;
    d.seq = drive_seq++;
    d.answers_seq = answers;
    d.mode = mode;
    d.V = V;
    bus::CanFrame f;
    EXPECT_EQ(codec.encode(d, f), bus::CodecStatus::Ok);
    return f;
  }
  void drive(std::uint16_t answers, const std::array<double, 8>& V = {},
             bus::DriveMode mode = bus::DriveMode::Operate) {
    emu.on_frame(drive_frame(answers, V, mode), wall);
  }
  // Lockstep: answer the last sample, n times; returns the samples received.
  std::vector<bus::CapacitanceSample> run(int n, const std::array<double, 8>& V = {},
                                          bus::DriveMode mode = bus::DriveMode::Operate) {
    std::vector<bus::CapacitanceSample> all;
    for (int i = 0; i < n; ++i) {
      drive(emu.last_sample_seq(), V, mode);
      wall += 1e-5;
      for (auto& s : take()) all.push_back(s);
    }
    return all;
  }
  void command(bus::CommandCode code, std::uint8_t arg_u8 = 0, double a0 = 0, double a1 = 0,
               double a2 = 0) {
    bus::Command c;
    c.code = code;
    c.arg_u8 = arg_u8;
    c.arg = {a0, a1, a2};
    bus::CanFrame f;
    ASSERT_EQ(codec.encode(c, f), bus::CodecStatus::Ok);
    emu.on_frame(f, wall);
  }
  int bad = 0;
};

std::size_t bad(const Emulator& e, bus::CodecStatus s) {
  return e.stats().bad_frames[static_cast<std::size_t>(s)];
}

Eigen::Vector2d decoded_deflection(const ElectrodeGeometry& el, const bus::CapacitanceSample& s) {
  std::array<double, 8> C;
  for (int k = 0; k < 8; ++k) C[k] = s.C_fF[k] * 1e-15;
  return deflection_from_capacitances(el, C);
}

}  // namespace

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

TEST(EmulatorFaults, DropSkipsSamplesUntilCleared) {
  Harness h(config());
  h.emu.start(0);
  h.take();
  h.command(bus::CommandCode::InjectFault, 1, 1.0);
  h.drive(0);
  EXPECT_EQ(h.emu.periods(), 1u);  // the period ran ...
  EXPECT_TRUE(h.take().empty());   // ... its sample was not sent
  EXPECT_EQ(h.emu.stats().faults.dropped, 1u);
  h.command(bus::CommandCode::InjectFault, 0);
  // Lockstep recovers through the deadline: the last sample is re-sent while tripped.
  h.wall = 0.6;
  h.emu.poll(h.wall);
  auto s = h.take();
  ASSERT_EQ(s.size(), 1u);
  EXPECT_EQ(s[0].seq, 1);
  EXPECT_TRUE(s[0].status & kSampleDriveDeadline);
  EXPECT_FALSE(s[0].status & bus::kSampleFaultInjected);

  // A probability: about that fraction is dropped (realtime, one sample per tick).
  auto c = config();
  c.emulator.mode = Mode::Realtime;
  c.emulator.control_rate_Hz = 20000;
  Harness r(c);
  r.emu.start(0);
  r.take();
  r.command(bus::CommandCode::InjectFault, 1, 0.25);
  for (int i = 1; i <= 2000; ++i) r.emu.tick(i * 5e-5);
  r.wall = 1;
  s = r.take();
  EXPECT_EQ(s.size() + r.emu.stats().faults.dropped, 2000u);
  EXPECT_NEAR(static_cast<double>(r.emu.stats().faults.dropped), 500, 80);
  for (const auto& x : s) EXPECT_TRUE(x.status & bus::kSampleFaultInjected);
  r.command(bus::CommandCode::InjectFault, 1, 1.5);  // not a probability
  EXPECT_EQ(r.emu.stats().commands_rejected, 1u);
}

TEST(EmulatorFaults, CorruptSendsFramesWithABadCheck) {
  Harness h(config());
  h.emu.start(0);
  h.take();
  h.command(bus::CommandCode::InjectFault, 3, 1.0);
  for (int i = 0; i < 20; ++i) {
    h.drive(h.emu.last_sample_seq());
    bus::CanFrame f;
    ASSERT_TRUE(h.emu.pop_output(h.wall, f));
    bus::CapacitanceSample s;
    EXPECT_EQ(h.codec.decode(f, s), bus::CodecStatus::BadCheck);
  }
  EXPECT_EQ(h.emu.stats().faults.corrupted, 20u);
  h.command(bus::CommandCode::InjectFault, 0);
  h.drive(h.emu.last_sample_seq());
  EXPECT_EQ(h.take().size(), 1u);
  EXPECT_EQ(h.bad, 0);
}

TEST(EmulatorFaults, DelayHoldsTheAnswerBack) {
  Harness h(config());
  h.emu.start(0);
  h.take();
  h.wall = 1.0;
  h.command(bus::CommandCode::InjectFault, 2, 0, 0, 0.015625);  // exact in float32
  h.drive(0);
  EXPECT_TRUE(h.take().empty());
  EXPECT_DOUBLE_EQ(h.emu.next_event_wall_s(), 1.015625);
  h.wall = 1.0156;
  EXPECT_TRUE(h.take().empty());
  h.wall = 1.015625;
  auto s = h.take();
  ASSERT_EQ(s.size(), 1u);
  EXPECT_EQ(s[0].seq, 1);
  EXPECT_TRUE(s[0].status & bus::kSampleFaultInjected);
  EXPECT_EQ(h.emu.stats().faults.delayed, 1u);
  h.command(bus::CommandCode::InjectFault, 2, 0, 0, 60);  // beyond 10 s: refused
  EXPECT_EQ(h.emu.stats().commands_rejected, 1u);
}

// The outbox is a ring that grows only when a delay holds more frames than it has
// slots: every held frame comes out, in order, none counted as overflow; past the
// maximum the oldest is dropped and counted.
TEST(EmulatorFaults, ALongDelayHoldsEveryFrameInOrderUpToTheOutboxLimit) {
  auto c = config();
  c.emulator.mode = Mode::Realtime;
  c.emulator.control_rate_Hz = 20000;
  c.emulator.deadline_s = 100;
  Harness h(c);
  h.command(bus::CommandCode::InjectFault, 2, 0, 0, 8.0);  // every sample 8 s late
  h.emu.start(0);
  const int n = 1000;  // far more than the ring's first 64 slots
  for (int i = 1; i <= n; ++i) h.emu.tick(i * 5e-5);
  EXPECT_EQ(h.emu.outbox_size(), static_cast<std::size_t>(n + 1));
  h.wall = 7.9;
  EXPECT_TRUE(h.take().empty());
  h.wall = 9.0;
  auto s = h.take();
  ASSERT_EQ(s.size(), static_cast<std::size_t>(n + 1));
  for (int i = 0; i <= n; ++i) ASSERT_EQ(s[i].seq, i) << i;
  EXPECT_EQ(h.emu.stats().outbox_overflow, 0u);

  Harness full(c);
  full.command(bus::CommandCode::InjectFault, 2, 0, 0, 8.0);
  full.emu.start(0);
  const int extra = 10;
  const int m = 65536 + extra - 1;  // m + 1 samples: `extra` more than the outbox holds
  for (int i = 1; i <= m; ++i) full.emu.tick(i * 5e-5);
  EXPECT_EQ(full.emu.outbox_size(), 65536u);
  EXPECT_EQ(full.emu.stats().outbox_overflow, static_cast<std::uint64_t>(extra));
  full.wall = 20.0;
  auto t = full.take();
  ASSERT_EQ(t.size(), 65536u);
  EXPECT_EQ(t.front().seq, static_cast<std::uint16_t>(extra));  // the oldest went first
  EXPECT_EQ(t.back().seq, static_cast<std::uint16_t>(m));
}

TEST(EmulatorFaults, SilenceSendsNothingThenResumes) {
  Harness h(config());
  h.emu.start(0);
  h.take();
  h.wall = 1.0;
  h.command(bus::CommandCode::InjectFault, 4, 0, 0.25);  // exact in float32
  h.drive(0);  // processed, but the answer is swallowed
  EXPECT_EQ(h.emu.periods(), 1u);
  EXPECT_TRUE(h.take().empty());
  h.wall = 1.15;
  h.emu.poll(h.wall);
  EXPECT_TRUE(h.take().empty());
  EXPECT_DOUBLE_EQ(h.emu.next_event_wall_s(), 1.25);
  h.wall = 1.25;
  h.emu.poll(h.wall);  // silence over: the swallowed sample goes out
  auto s = h.take();
  ASSERT_EQ(s.size(), 1u);
  EXPECT_EQ(s[0].seq, 1);
  EXPECT_FALSE(h.emu.deadline_tripped());
  EXPECT_EQ(h.emu.stats().faults.silenced, 1u);
  h.drive(1);
  EXPECT_EQ(h.take().size(), 1u);
}

// --- configuration -------------------------------------------------------------------

namespace {
std::string config_error(const std::string& text) {
  try {
    parse_emulator_config(text, "emu.toml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}
}  // namespace

TEST(EmulatorConfig, ReadsEveryKeyAndSkipsOtherComponentsTables) {
  const auto c = parse_emulator_config(R"(
[device]
h_rel = 0.05
alpha_deg = 20
Q = 5000
[rotation]
rate_rad_per_s = 42
[bus]
udp_ports = [40000, 40001, 40002]
[emulator]
mode = "realtime"
control_rate_Hz = 100000
noise_m = 2e-9
capacitance_quantum_fF = 1e-5
time_scale = 0.1
deadline_s = 0.25
voltage_limit_V = 12
seed = 7
x0_m = 1e-7
node = 2
[runner]
anything = 1
[demo]
also = "fine"
)",
                                       "emu.toml");
  EXPECT_EQ(c.emulator.mode, Mode::Realtime);
  EXPECT_EQ(c.emulator.control_rate_Hz, 100000);
  EXPECT_EQ(c.emulator.noise_m, 2e-9);
  EXPECT_EQ(c.emulator.capacitance_quantum_fF, 1e-5);
  EXPECT_EQ(c.emulator.time_scale, 0.1);
  EXPECT_EQ(c.emulator.deadline_s, 0.25);
  EXPECT_EQ(c.emulator.voltage_limit_V, 12);
  EXPECT_EQ(c.emulator.seed, 7u);
  EXPECT_EQ(c.emulator.x0_m, 1e-7);
  EXPECT_EQ(c.emulator.node, 2u);
  EXPECT_EQ(c.bus.udp_ports.size(), 3u);
  EXPECT_NEAR(c.model.device.h_N_per_m / c.model.device.kn_N_per_m, 0.05, 1e-12);
  EXPECT_DOUBLE_EQ(c.model.rotation.rate(0), 42);
  // No [emulator] table: the defaults.
  const auto d = parse_emulator_config("", "empty.toml");
  EXPECT_EQ(d.emulator.mode, Mode::Lockstep);
  EXPECT_EQ(d.emulator.control_rate_Hz, 200000);
  EXPECT_EQ(d.emulator.node, 1u);
}

TEST(EmulatorConfig, ErrorsNameTheFileLineAndField) {
  EXPECT_EQ(config_error("[emulator]\nmode = \"fast\"\n").rfind("emu.toml:2: emulator.mode:", 0), 0u)
      << config_error("[emulator]\nmode = \"fast\"\n");
  EXPECT_NE(config_error("[emulator]\nbogus = 1\n").find("emu.toml:2: emulator.bogus: unknown key"),
            std::string::npos);
  EXPECT_NE(config_error("[emulator]\ncontrol_rate_Hz = -5\n").find("emulator.control_rate_Hz"),
            std::string::npos);
  EXPECT_NE(config_error("[emulator]\ncontrol_rate_Hz = \"fast\"\n").find("must be a number"),
            std::string::npos);
  EXPECT_NE(config_error("[emulator]\nnoise_m = nan\n").find("emulator.noise_m"), std::string::npos);
  EXPECT_NE(config_error("[emulator]\ntime_scale = 0\n").find("emulator.time_scale"),
            std::string::npos);
  EXPECT_NE(config_error("[emulator]\ndeadline_s = inf\n").find("emulator.deadline_s"),
            std::string::npos);
  EXPECT_NE(config_error("[emulator]\nvoltage_limit_V = -1\n").find("emulator.voltage_limit_V"),
            std::string::npos);
  EXPECT_NE(config_error("[emulator]\nseed = 1.5\n").find("emulator.seed"), std::string::npos);
  EXPECT_NE(config_error("[emulator]\nx0_m = 1.5e-6\n").find("emulator.x0_m"), std::string::npos);
  EXPECT_NE(config_error("[emulator]\nnode = 2\n").find("emulator.node: must index bus.udp_ports"),
            std::string::npos);
  EXPECT_NE(config_error("emulator = 3\n").find("emulator: must be a table"), std::string::npos);
  // The other tables' errors come through too.
  EXPECT_NE(config_error("[device]\nm_kg = -1\n").find("m_kg"), std::string::npos);
  EXPECT_NE(config_error("[bus]\ndrive_id = 0x999\n").find("bus.drive_id"), std::string::npos);
  EXPECT_NE(config_error("[emulatr]\nmode = \"lockstep\"\n").find("emulatr: unknown table"),
            std::string::npos);
  EXPECT_NE(config_error("[emulator\n").find("emu.toml:1"), std::string::npos);
  try {
    load_emulator_config("/nonexistent/emu.toml");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot open"), std::string::npos);
  }
}

TEST(EmulatorConfig, TheDemoConfigurationIsThePapersDevice) {
  const fs::path p = fs::path(__FILE__).parent_path().parent_path() / "config/emulator-demo.toml";
  const auto c = load_emulator_config(p.string());
  const DeviceParams& d = c.model.device;
  EXPECT_NEAR(d.h_N_per_m / d.kn_N_per_m, 0.10, 1e-12);
  EXPECT_NEAR(rad2deg(d.alpha_rad), 10.0, 1e-12);
  EXPECT_NEAR(d.Q(), 10000, 1e-6);
  EXPECT_NEAR(d.natural_frequency_Hz(), 9785, 5);
  EXPECT_DOUBLE_EQ(c.model.rotation.rate(0.003), 300.0);
  EXPECT_EQ(c.emulator.mode, Mode::Lockstep);
  EXPECT_EQ(c.emulator.control_rate_Hz, 200000);
  EXPECT_EQ(c.bus.transport, "udp");
  EXPECT_EQ(c.emulator.node, 1u);
  Emulator e(c);  // and it runs
  e.start(0);
  EXPECT_EQ(e.outbox_size(), 1u);
}

// --- two processes over the UDP bus ----------------------------------------------------

namespace {
bus::UdpBusOptions any_port() {
  bus::UdpBusOptions o;
  o.ports = {0, 1};  // self = 0: bind any free port
  return o;
}
fs::path emulator_binary() {
  if (const char* p = std::getenv("GYRO_EMULATOR")) return p;
  return fs::read_symlink("/proc/self/exe").parent_path() / "gyro-emulator";
}
std::uint16_t free_udp_port() {
  std::string err;
  auto b = bus::UdpBus::open(any_port(), err);
  return b ? b->local_port() : 0;
}
}  // namespace

TEST(EmulatorProcess, LockstepOverUdpThenStopCommand) {
  const fs::path bin = emulator_binary();
  if (!fs::exists(bin)) GTEST_SKIP() << "no " << bin;
  std::string err;
  auto runner = bus::UdpBus::open(any_port(), err);
  ASSERT_TRUE(runner) << err;
  const std::uint16_t emu_port = free_udp_port();
  ASSERT_NE(emu_port, 0);
  runner->set_ports({runner->local_port(), emu_port});
  const fs::path dir = fs::temp_directory_path() / ("gyro_emu_test_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path cfg = dir / "emu.toml", stats = dir / "stats.json";
  {
    std::ofstream f(cfg);
    f << "[device]\nh_rel = 0.1\nalpha_deg = 10\nQ = 10000\n[rotation]\nrate_rad_per_s = 300\n"
      << "[bus]\nudp_ports = [" << runner->local_port() << ", " << emu_port << "]\n"
      << "[emulator]\nx0_m = 1e-7\nnode = 1\n";
  }
  const std::string a0 = bin.string(), a1 = "--config", a2 = cfg.string(), a3 = "--stats-json",
                    a4 = stats.string();
  char* argv[] = {const_cast<char*>(a0.c_str()), const_cast<char*>(a1.c_str()),
                  const_cast<char*>(a2.c_str()), const_cast<char*>(a3.c_str()),
                  const_cast<char*>(a4.c_str()), nullptr};
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, (dir / "stdout.txt").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&fa, 2, (dir / "stderr.txt").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  pid_t pid = 0;
  ASSERT_EQ(posix_spawn(&pid, a0.c_str(), &fa, nullptr, argv, environ), 0);
  posix_spawn_file_actions_destroy(&fa);

  bus::FrameCodec codec;
  const ElectrodeGeometry el = paper_device().el;
  int periods = 0;
  std::uint16_t seq = 0;
  double max_x = 0;
  const auto t0 = std::chrono::steady_clock::now();
  while (periods < 2000 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(20)) {
    bus::CanFrame f;
    if (runner->receive(f, std::chrono::milliseconds(200)) != bus::IoStatus::Ok) continue;
    bus::CapacitanceSample s;
    if (codec.decode(f, s) != bus::CodecStatus::Ok) continue;
    if (s.seq != static_cast<std::uint16_t>(periods)) continue;  // a re-send of sample 0
    max_x = std::max(max_x, std::abs(decoded_deflection(el, s).x()));
    bus::DriveVoltages d;
    d.seq = seq++;
    d.answers_seq = s.seq;
    d.mode = bus::DriveMode::Free;
    ASSERT_EQ(codec.encode(d, f), bus::CodecStatus::Ok);
    ASSERT_EQ(runner->send(f), bus::IoStatus::Ok);
    ++periods;
  }
  EXPECT_EQ(periods, 2000);
  EXPECT_GT(max_x, 0.09e-6);  // the released mass, read through the capacitances
  bus::Command stop;
  stop.code = bus::CommandCode::Stop;
  bus::CanFrame f;
  ASSERT_EQ(codec.encode(stop, f), bus::CodecStatus::Ok);
  runner->send(f);
  int status = 0;
  pid_t done = 0;
  for (int i = 0; i < 100 && done == 0; ++i) {
    done = waitpid(pid, &status, WNOHANG);
    if (done == 0) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (done == 0) {
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
    FAIL() << "gyro-emulator did not stop";
  }
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  std::ifstream sf(stats);
  std::stringstream ss;
  ss << sf.rdbuf();
  const std::string j = ss.str();
  EXPECT_NE(j.find("\"stop_reason\": \"stop command\""), std::string::npos) << j;
  EXPECT_NE(j.find("\"periods\": 2000"), std::string::npos) << j;
  EXPECT_NE(j.find("\"stale_drives\": 0"), std::string::npos) << j;
  EXPECT_NE(j.find("\"total\": 0"), std::string::npos) << j;
  fs::remove_all(dir);
}
