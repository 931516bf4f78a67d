// rt/runner/src/bus_side.cpp: what the runner reads and writes on the bus: bad frames
// counted by codec status and never used, error frames and bus-off, the lockstep retry
// recovering a lost sample or drive, and samples ahead or repeated never used.
#include <gtest/gtest.h>

#include "runner_bench.hpp"

using namespace gyro;
using namespace gyro::test;

TEST(Runner, BadFramesAreCountedNotUsed) {
  Bench b;
  b.step(5);
  auto& other = b.mb.node(2);
  bus::CanFrame f;
  bus::CapacitanceSample s;
  s.seq = 999;
  s.C_fF.fill(10.0);
  ASSERT_EQ(b.codec.encode(s, f), bus::CodecStatus::Ok);
  f.data[5] ^= 0xFF;  // bad check
  other.send(f);
  bus::CanFrame unknown;
  unknown.id = 0x7FF;
  unknown.fd = true;
  unknown.len = 8;
  other.send(unknown);
  bus::CanFrame shortf = f;
  shortf.len = 12;  // wrong length
  other.send(shortf);
  b.step(3);
  const auto& n = b.run->counters();
  EXPECT_EQ(n.bad_frames, 3u);
  EXPECT_EQ(n.bad_by_status[static_cast<int>(bus::CodecStatus::BadCheck)], 1u);
  EXPECT_EQ(n.bad_by_status[static_cast<int>(bus::CodecStatus::UnknownId)], 1u);
  EXPECT_EQ(n.bad_by_status[static_cast<int>(bus::CodecStatus::WrongLength)], 1u);
  EXPECT_EQ(b.run->state(), RunState::Idle);
  // A repeated (stale) sample is counted and ignored.
  bus::CapacitanceSample again;
  again.seq = b.dev->seq;
  const auto C = capacitances(b.truth.el, Eigen::Vector2d::Zero());
  for (int k = 0; k < 8; ++k) again.C_fF[k] = C[k] * 1e15;
  ASSERT_EQ(b.codec.encode(again, f), bus::CodecStatus::Ok);
  other.send(f);
  b.run->cycle(b.wall);
  EXPECT_EQ(b.run->counters().stale_samples, 1u);
}

TEST(Runner, ErrorFramesAreCountedAndBusOffFaultsSafe) {
  Bench b;
  auto& other = b.mb.node(2);
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  b.step(100);
  bus::CanFrame e;
  e.error = true;
  e.id = 0x008;  // CAN_ERR_PROT: a protocol violation somewhere on the bus
  e.len = 8;
  other.send(e);
  b.step(2);
  EXPECT_EQ(b.run->counters().error_frames, 1u);
  EXPECT_EQ(b.run->counters().bad_by_status[static_cast<int>(bus::CodecStatus::ErrorFrame)], 1u);
  EXPECT_EQ(b.run->state(), RunState::Calibrate);
  e.id = 0x040;  // CAN_ERR_BUSOFF
  other.send(e);
  drives_seen(b);
  b.step(3);
  EXPECT_EQ(b.run->state(), RunState::Fault);
  EXPECT_EQ(b.run->fault(), FaultCode::BusOff);
  EXPECT_EQ(b.run->counters().bus_off, 1u);
  const auto d = drives_seen(b);
  ASSERT_FALSE(d.empty());
  for (const auto& x : d) {
    EXPECT_EQ(x.mode, bus::DriveMode::Safe);
    for (double v : x.V) EXPECT_EQ(v, 0.0);
  }
  b.step(20);
  EXPECT_EQ(b.run->state(), RunState::Fault);  // latched
  b.run->command(bus::CommandCode::Rearm);
  EXPECT_EQ(b.run->state(), RunState::Idle);
}

TEST(Runner, LockstepRetryRecoversALostSample) {
  Bench b;
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  b.step(50);
  b.dev->drop_next = 3;  // the next sample and two retries of it are lost
  b.step();              // (the one already queued is used and answered)
  const auto samples = b.run->counters().samples;
  // 5 ms of wall per retry; the runner waits, repeats its drive, the device re-sends.
  for (int i = 0; i < 4000 && b.run->counters().samples == samples; ++i) b.step();
  EXPECT_EQ(b.run->counters().samples, samples + 1);
  EXPECT_EQ(b.run->counters().drive_resends, 3u);
  EXPECT_EQ(b.dev->repeats, 3);
  EXPECT_EQ(b.run->counters().samples_lost, 0u);
  EXPECT_EQ(b.run->state(), RunState::Calibrate);
  ASSERT_TRUE(b.run_until(RunState::Operate, 20000)) << to_string(b.run->fault());
  // A lost drive: the device never got it; the repeat is the drive itself.
  b.step(10);
  b.run->cycle(b.wall);  // uses a sample and answers it ...
  bus::CanFrame lost;    // ... but nothing it sent reaches the device
  while (b.mb.node(1).receive(lost, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok) {
  }
  b.wall += 1e-5;
  const auto s2 = b.run->counters().samples;
  for (int i = 0; i < 4000 && b.run->counters().samples == s2; ++i) b.step();
  EXPECT_EQ(b.run->counters().samples, s2 + 1);
  EXPECT_EQ(b.run->counters().drive_resends, 4u);
  EXPECT_EQ(b.run->state(), RunState::Operate);
}

TEST(Runner, LockstepSampleAheadOrRepeatedIsNeverUsed) {
  Bench b;
  b.step(20);
  auto& other = b.mb.node(2);
  // A valid, sealed sample from a third node, numbered ahead of the device.
  bus::CapacitanceSample s;
  s.seq = static_cast<std::uint16_t>(b.dev->seq + 5);
  const auto C = capacitances(b.truth.el, Eigen::Vector2d(0.5e-6, 0));
  for (int k = 0; k < 8; ++k) s.C_fF[k] = C[k] * 1e15;
  bus::CanFrame f;
  ASSERT_EQ(b.codec.encode(s, f), bus::CodecStatus::Ok);
  other.send(f);
  // An out-of-range one (deflection beyond the gap) with the number the device sends next.
  bus::CapacitanceSample o = s;
  o.seq = static_cast<std::uint16_t>(b.dev->seq + 1);
  o.C_fF.fill(0.0);
  o.C_fF[0] = 2000.0;
  ASSERT_EQ(b.codec.encode(o, f), bus::CodecStatus::Ok);
  other.send(f);
  const auto n0 = b.run->counters().samples;
  b.step(20);
  EXPECT_EQ(b.run->counters().sequence_errors, 1u);
  EXPECT_EQ(b.run->counters().bad_by_status[static_cast<int>(bus::CodecStatus::OutOfRange)], 1u);
  // the device's own samples are still in order and used, one per period
  EXPECT_EQ(b.run->counters().samples, n0 + 20);
  EXPECT_EQ(b.run->counters().stale_samples, 0u);
  EXPECT_EQ(b.run->counters().samples_lost, 0u);
}
