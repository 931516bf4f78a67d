// drivers/bus/src/lockstep.cpp: the handshake rules the runner, the emulator and the test
// devices share (which drive answers which sample, repeats, stale and ahead numbers, the
// retry and re-send timers), checked as pure functions, including across the 16-bit wrap.
#include <gtest/gtest.h>

#include "gyro/bus/lockstep.hpp"

using namespace gyro::bus;
using namespace gyro::bus::lockstep;

namespace {
DeviceSeqState running(std::uint16_t last_sample, std::uint16_t last_drive) {
  return DeviceSeqState{true, true, last_sample, last_drive};
}
}  // namespace

TEST(Lockstep, ADriveAnsweringTheNewestSampleIsTheAnswer) {
  EXPECT_EQ(classify_lockstep_drive(running(7, 6), 7, 7), DriveVerdict::Answer);
  // Before the first drive any drive answering sample 0 starts the exchange.
  EXPECT_EQ(classify_lockstep_drive(DeviceSeqState{true, false, 0, 0}, 123, 0), DriveVerdict::Answer);
  // The drive's own counter is not checked in lockstep: a restarted runner's drives count.
  EXPECT_EQ(classify_lockstep_drive(running(7, 6), 0, 7), DriveVerdict::Answer);
}

TEST(Lockstep, TheRunnersRetryOfThePreviousDriveIsARepeat) {
  // Drive 6 answered sample 6, sample 7 went out and was lost: drive 6 comes again.
  EXPECT_EQ(classify_lockstep_drive(running(7, 6), 6, 6), DriveVerdict::Repeat);
  // Another drive answering sample 6 (a duplicate of an older one, another node's) is not.
  EXPECT_EQ(classify_lockstep_drive(running(7, 6), 5, 6), DriveVerdict::Stale);
  // Before any drive there is no previous drive to repeat.
  EXPECT_EQ(classify_lockstep_drive(DeviceSeqState{true, false, 1, 0}, 0, 0), DriveVerdict::Stale);
  // Across the wrap: sample 0 follows 65535.
  EXPECT_EQ(classify_lockstep_drive(running(0, 41), 41, 65535), DriveVerdict::Repeat);
  EXPECT_EQ(classify_lockstep_drive(running(0, 41), 42, 0), DriveVerdict::Answer);
}

TEST(Lockstep, EverythingElseIsStale) {
  EXPECT_EQ(classify_lockstep_drive(running(7, 6), 6, 5), DriveVerdict::Stale);  // older
  EXPECT_EQ(classify_lockstep_drive(running(7, 6), 8, 8), DriveVerdict::Stale);  // never sent
  EXPECT_EQ(classify_lockstep_drive(DeviceSeqState{false, false, 0, 0}, 0, 0), DriveVerdict::Stale);  // not started
}

TEST(Lockstep, RealtimeAcceptsLateAnswersToProducedSamplesWithAForwardDriveSeq) {
  DeviceSeqState s{true, true, 10, 3};
  auto v = classify_realtime_drive(s, 11, 4, 10);
  EXPECT_TRUE(v.accept);
  EXPECT_EQ(v.lag, 0);
  v = classify_realtime_drive(s, 11, 4, 7);  // three samples late: fine, counted late
  EXPECT_TRUE(v.accept);
  EXPECT_EQ(v.lag, 3);
  EXPECT_FALSE(classify_realtime_drive(s, 11, 4, 11).accept);  // a sample not yet produced
  EXPECT_FALSE(classify_realtime_drive(s, 11, 3, 10).accept);  // its own seq did not move
  EXPECT_FALSE(classify_realtime_drive(s, 11, 2, 10).accept);  // ... or went backwards
  // Right after start only sample 0 exists: answering "65535" is not a late answer.
  DeviceSeqState fresh{true, false, 0, 0};
  EXPECT_TRUE(classify_realtime_drive(fresh, 1, 0, 0).accept);
  EXPECT_FALSE(classify_realtime_drive(fresh, 1, 0, 65535).accept);
  EXPECT_FALSE(classify_realtime_drive(DeviceSeqState{}, 0, 0, 0).accept);  // not started
}

TEST(Lockstep, TheDeviceResendsOnItsOwnOnlyBeforeTheFirstDriveOrWhileTripped) {
  EXPECT_TRUE(device_resends_unprompted(false, false));
  EXPECT_TRUE(device_resends_unprompted(true, true));
  EXPECT_FALSE(device_resends_unprompted(true, false));
}

TEST(Lockstep, TimersAreDueAtTheirTimeDespiteRounding) {
  double t = 0;
  for (int i = 0; i < 10; ++i) t += 0.01;  // 0.09999999999999999
  EXPECT_LT(t, 0.1);
  EXPECT_TRUE(timer_due(t, 0.0, 0.1));
  EXPECT_FALSE(timer_due(0.0999, 0.0, 0.1));
}

TEST(Lockstep, SampleGateUsesOnlyTheNextNumber) {
  SampleGate g(true);
  EXPECT_FALSE(g.have_sample());
  EXPECT_FALSE(g.ahead(500));  // nothing yet: any number can be the first
  EXPECT_EQ(g.admit(500), SampleVerdict::Use);
  EXPECT_EQ(g.last_used(), 500);
  EXPECT_FALSE(g.ahead(501));
  EXPECT_TRUE(g.ahead(502));   // the next but one: not this device's
  EXPECT_TRUE(g.ahead(500 + 0x7FFF));
  EXPECT_FALSE(g.ahead(500 + 0x8000));  // half the range on: behind, not ahead
  EXPECT_FALSE(g.ahead(499));
  EXPECT_EQ(g.admit(500), SampleVerdict::Stale);  // repeated
  EXPECT_EQ(g.admit(501), SampleVerdict::Use);
  EXPECT_EQ(g.admit(499), SampleVerdict::Stale);  // old
  EXPECT_EQ(g.last_used(), 501);
  EXPECT_EQ(g.lost(), 0u);
}

TEST(Lockstep, SampleGateAcrossTheWrapAndAfterANewSource) {
  SampleGate g(true);
  EXPECT_EQ(g.admit(65535), SampleVerdict::Use);
  EXPECT_FALSE(g.ahead(0));
  EXPECT_TRUE(g.ahead(1));
  EXPECT_EQ(g.admit(0), SampleVerdict::Use);
  // A restarted source starts again from 0: stale until the runner accepts a new source.
  EXPECT_EQ(g.admit(0), SampleVerdict::Stale);
  g.reset();
  EXPECT_FALSE(g.have_sample());
  EXPECT_FALSE(g.ahead(9));
  EXPECT_EQ(g.admit(9), SampleVerdict::Use);
}

TEST(Lockstep, RealtimeSampleGateTakesGapsAndCountsThemLost) {
  SampleGate g(false);
  EXPECT_EQ(g.admit(1), SampleVerdict::Use);
  EXPECT_FALSE(g.ahead(5));  // realtime: a jump is samples lost, not a refusal
  EXPECT_EQ(g.admit(5), SampleVerdict::Use);
  EXPECT_EQ(g.lost(), 3u);
  EXPECT_EQ(g.admit(3), SampleVerdict::Stale);  // the late one fills a gap but is not used
  EXPECT_EQ(g.lost(), 2u);
}

TEST(Lockstep, DriveRetryAfterTheRetryTimeAndOnlyWithADriveAndASample) {
  DriveRetry r(0.25);  // binary-exact times: the runner's clock has no slack
  r.on_drive(1.0);
  EXPECT_FALSE(r.due(1.2499, true, true));
  EXPECT_TRUE(r.due(1.25, true, true));
  EXPECT_FALSE(r.due(1.25, false, true));  // nothing sent yet
  EXPECT_FALSE(r.due(1.25, true, false));  // no device yet (or a new source after re-arm)
  r.on_drive(1.25);                        // the retry itself restarts the clock
  EXPECT_FALSE(r.due(1.4999, true, true));
  EXPECT_TRUE(r.due(1.5, true, true));
  DriveRetry never(0);
  EXPECT_FALSE(never.due(100.0, true, true));
}

TEST(Lockstep, ADriveAnswersTheSampleItWasComputedFrom) { EXPECT_EQ(answers(4711), 4711); }
