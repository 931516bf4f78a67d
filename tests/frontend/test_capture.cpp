// plant_emulator/frontend/src/capture.cpp: the capture's phases, sample counts, zero,
// deflection fraction, record and refusals (docs/frontend.md §5), on synthetic read-outs.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "gyro/frontend/capture.hpp"

using namespace gyro::fe;

namespace {
constexpr double kFs = 1000;  // 1 ms a sample: durations in samples are easy to read

struct Step {
  CapturePhase phase;
  double fraction;
};

// Feeds samples x = k, y = -2k until the record is ready (or max steps).
std::vector<Step> run(Capture& c, int max_steps) {
  std::vector<Step> out;
  for (int k = 0; k < max_steps && !c.ready(); ++k) {
    const double f = c.step(k, -2.0 * k, static_cast<std::uint64_t>(k) * 1000000u);
    out.push_back({c.phase(), f});
  }
  return out;
}
}  // namespace

TEST(Capture, PhasesSamplesZeroAndRecord) {
  Capture c(kFs, 1.0);
  ASSERT_TRUE(c.set_timing({0.005, 0.004, 0.002}));
  ASSERT_TRUE(c.start(7, 0.003));
  EXPECT_EQ(c.phase(), CapturePhase::Settle);
  const std::vector<Step> s = run(c, 100);
  ASSERT_EQ(s.size(), 5u + 4u + 2u + 3u - 1u);  // the release sample is the record's first
  for (int k = 0; k < 4; ++k) EXPECT_EQ(s[k].phase, CapturePhase::Settle);
  // After the fifth settle sample, the ramp: fractions 1/4 .. 4/4 for the next intervals.
  EXPECT_EQ(s[4].phase, CapturePhase::Ramp);
  EXPECT_DOUBLE_EQ(s[4].fraction, 0.25);
  EXPECT_DOUBLE_EQ(s[5].fraction, 0.5);
  EXPECT_DOUBLE_EQ(s[6].fraction, 0.75);
  EXPECT_DOUBLE_EQ(s[7].fraction, 1.0);
  EXPECT_EQ(s[8].phase, CapturePhase::Hold);
  EXPECT_DOUBLE_EQ(s[8].fraction, 1.0);
  EXPECT_EQ(s[9].phase, CapturePhase::Hold);
  EXPECT_EQ(s[10].phase, CapturePhase::Record);  // release: the deflection is off
  EXPECT_DOUBLE_EQ(s[10].fraction, 0.0);
  EXPECT_EQ(s[12].phase, CapturePhase::Transfer);
  EXPECT_TRUE(c.ready());
  const RecordHeader& h = c.header();
  EXPECT_EQ(h.n_samples, 3u);
  EXPECT_EQ(h.fs_Hz, kFs);
  EXPECT_EQ(h.release_ns, 10000000u);  // sample 10
  EXPECT_FLOAT_EQ(h.zero_x_m, 2.0f);   // mean of 0..4
  EXPECT_FLOAT_EQ(h.zero_y_m, -4.0f);
  const std::vector<float> want{8, -16, 9, -18, 10, -20};  // (k - 2, -2k + 4), k = 10..12
  EXPECT_EQ(c.xy(), want);
  EXPECT_EQ(c.record_id(), 7);
  c.consumed();
  EXPECT_EQ(c.phase(), CapturePhase::Idle);
  EXPECT_EQ(c.xy(), want);  // still there for re-sends
}

TEST(Capture, ZeroLengthRampAndHoldReleaseAtOnce) {
  Capture c(kFs, 1.0);
  ASSERT_TRUE(c.set_timing({0.002, 0, 0}));
  ASSERT_TRUE(c.start(1, 0.002));
  const std::vector<Step> s = run(c, 100);
  ASSERT_EQ(s.size(), 3u);
  EXPECT_EQ(s[1].phase, CapturePhase::Record);  // settled on sample 1, released there
  EXPECT_EQ(c.header().release_ns, 1000000u);
  EXPECT_TRUE(c.ready());
}

TEST(Capture, RestartDropsTheRecordAndAbortStops) {
  Capture c(kFs, 1.0);
  ASSERT_TRUE(c.set_timing({0.001, 0.001, 0.001}));
  ASSERT_TRUE(c.start(1, 0.005));
  for (int k = 0; k < 4; ++k) c.step(1, 1, 0);
  EXPECT_EQ(c.phase(), CapturePhase::Record);
  EXPECT_EQ(c.xy().size(), 4u);  // samples 2 (the release) and 3
  ASSERT_TRUE(c.start(2, 0.005));  // restart
  EXPECT_EQ(c.phase(), CapturePhase::Settle);
  EXPECT_TRUE(c.xy().empty());
  c.abort();
  EXPECT_FALSE(c.active());
  EXPECT_DOUBLE_EQ(c.step(1, 1, 0), 0.0);
}

TEST(Capture, RefusesBadTimingAndRecords) {
  Capture c(kFs, 0.05);
  EXPECT_FALSE(c.set_timing({0, 0.001, 0.001}));  // settle < one sample
  EXPECT_FALSE(c.set_timing({0.001, -1, 0}));
  EXPECT_FALSE(c.set_timing({0.001, 0, std::nan("")}));
  EXPECT_FALSE(c.set_timing({0.001, 11, 0}));
  EXPECT_FALSE(c.start(1, 0));
  EXPECT_FALSE(c.start(1, 0.051));  // beyond max_record_s
  EXPECT_FALSE(c.start(1, std::nan("")));
  EXPECT_EQ(c.phase(), CapturePhase::Idle);
  EXPECT_TRUE(c.start(1, 0.05));
  EXPECT_THROW(Capture(kFs, 0), std::invalid_argument);
}
