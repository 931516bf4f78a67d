// plant_emulator/frontend/src/period_average.cpp: the one-period average with an exact
// null at twice the reference, for whole and fractional periods.
#include <gtest/gtest.h>

#include <cmath>

#include "gyro/frontend/period_average.hpp"
#include "gyro/model/device.hpp"

using namespace gyro;
using namespace gyro::fe;
using Vec4 = PeriodAverage::Vec4;

namespace {
// The average's output for a sinusoid at `cycles_per_sample`, after the window filled.
double max_output(double N, double cycles_per_sample, double phase) {
  PeriodAverage avg(64);
  EXPECT_TRUE(avg.set_window(1.0, N));
  double worst = 0;
  for (int k = 0; k < 200; ++k) {
    const double s = std::cos(2 * kPi * cycles_per_sample * k + phase);
    const Vec4 y = avg.push(Vec4(s, -s, 2 * s, 0));
    if (k > 40) worst = std::max(worst, std::abs(y[0]));
  }
  return worst;
}
}  // namespace

TEST(PeriodAverage, NullsTwiceTheReferenceExactly) {
  for (double N : {4.0, 6.5, 20.0, 20.44, 20.9999, 21.0001, 33.3}) {
    for (double phase : {0.0, 0.7, 2.0}) {
      EXPECT_LT(max_output(N, 2.0 / N, phase), 1e-13) << "N = " << N << " phase " << phase;
    }
  }
}

// What a plain boxcar with a fractional last weight would leave (the reason for c).
TEST(PeriodAverage, FractionalBoxcarWouldLeaveARipple) {
  const double N = 20.44, f = 2.0 / N;
  double worst = 0;
  for (int k0 = 0; k0 < 50; ++k0) {
    double s = 0;
    for (int k = 0; k < 20; ++k) s += std::cos(2 * kPi * f * (k0 + k));
    s += 0.44 * std::cos(2 * kPi * f * (k0 + 20));
    worst = std::max(worst, std::abs(s / N));
  }
  EXPECT_GT(worst, 3e-3);
}

TEST(PeriodAverage, UnitDcGainAndDelayOfHalfTheWindow) {
  for (double N : {7.3, 20.0, 20.44}) {
    PeriodAverage avg(64);
    ASSERT_TRUE(avg.set_window(1.0, N));
    EXPECT_EQ(avg.n(), static_cast<std::size_t>(std::floor(N)));
    EXPECT_GE(avg.end_weight(), 0.5);
    EXPECT_LE(avg.end_weight(), 1.0);
    // A ramp comes out delayed by exactly n/2 samples (the window is symmetric).
    Vec4 y = Vec4::Zero();
    for (int k = 0; k < 100; ++k) y = avg.push(Vec4::Constant(3.0 + 0.01 * k));
    EXPECT_NEAR(y[2], 3.0 + 0.01 * (99 - avg.delay_samples()), 1e-12);
  }
}

TEST(PeriodAverage, EndWeightRunsFromTrapezoidToBoxcar) {
  PeriodAverage avg(64);
  ASSERT_TRUE(avg.set_window(1.0, 20.0));
  EXPECT_NEAR(avg.end_weight(), 0.5, 1e-9);
  ASSERT_TRUE(avg.set_window(1.0, 20.999999));
  EXPECT_NEAR(avg.end_weight(), 1.0, 1e-5);
}

// A new window mid-stream gives what a fresh average of the same samples gives.
TEST(PeriodAverage, WindowChangeUsesTheStoredSamples) {
  PeriodAverage a(64), b(64);
  ASSERT_TRUE(a.set_window(1.0, 20.3));
  ASSERT_TRUE(b.set_window(1.0, 22.7));
  Vec4 ya, yb;
  for (int k = 0; k < 80; ++k) {
    const Vec4 s(std::sin(0.3 * k), std::cos(0.11 * k), k, 1);
    if (k == 50) ASSERT_TRUE(a.set_window(1.0, 22.7));
    ya = a.push(s);
    yb = b.push(s);
  }
  EXPECT_LT((ya - yb).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(PeriodAverage, RefusesWindowsOutOfRange) {
  PeriodAverage avg(30);
  EXPECT_FALSE(avg.set_window(1.0, 3.9));   // the ripple would alias
  EXPECT_FALSE(avg.set_window(1.0, 30.5));  // 31 taps needed, 30 stored
  EXPECT_TRUE(avg.set_window(1.0, 29.9));  // 30 taps
  EXPECT_FALSE(avg.set_window(0.0, 20));
  EXPECT_FALSE(avg.set_window(std::nan(""), 20));
  EXPECT_EQ(avg.n(), 29u);
  EXPECT_THROW(PeriodAverage(2), std::invalid_argument);
}
