// plant_emulator/emulator/src/emulator.cpp, its injected faults: drop, corrupt, delay (and
// the outbox that holds delayed frames), silence.
#include <gtest/gtest.h>


#include "emulator_harness.hpp"

using namespace gyro;
using namespace gyro::emu;
using namespace gyro::emu::test;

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
  c.emulator.truth_every = 0;  // the outbox holds the samples only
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
