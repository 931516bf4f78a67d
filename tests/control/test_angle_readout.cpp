// rt/control/src/angle_readout.cpp: the demodulated angle read-out (exact for a line,
// no twice-per-cycle ripple for a turning pattern, the noise divided down, the delay).
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "gyro/control/angle_readout.hpp"

using namespace gyro;

namespace {
constexpr double kW = 2 * kPi * 7541, kDt = 5e-6, kA = 0.1e-6;
// A line pattern at angle phi, orbital phase w t + beta.
Eigen::Vector2d line(double t, double phi, double beta = 0.3) {
  return kA * std::cos(kW * t + beta) * Eigen::Vector2d(std::cos(phi), std::sin(phi));
}
}  // namespace

TEST(AngleReadout, AFixedLineIsExactWithAReferenceOffFrequency) {
  AngleReadout r({.dt_s = kDt, .window_periods = 401});
  r.reset(1.02 * kW);  // 2 % off: the line is still a line
  EXPECT_FALSE(r.ready());
  for (int k = 0; k < 600; ++k) ASSERT_EQ(r.update(line(k * kDt, deg2rad(-35))), AngleReadoutStatus::Ok);
  ASSERT_TRUE(r.ready());
  EXPECT_NEAR(r.phi_rad(), deg2rad(-35), 1e-12);
  EXPECT_NEAR(r.b_m(), 0.0, 1e-3 * kA);
  EXPECT_EQ(r.delay_periods(), 200u);
  EXPECT_EQ(r.update(Eigen::Vector2d(NAN, 0)), AngleReadoutStatus::Rejected);
}

// -300 rad/s, the pattern turning 34 deg over the 2 ms window: the angle is the one at the
// window's centre, and the ripple one boxcar would leave ((dphi/dt) / (2 omega) = 0.18 deg)
// is gone.
TEST(AngleReadout, ATurningPatternIsReadAtTheWindowCentreWithoutRipple) {
  const double rate = -300;
  AngleReadout r({.dt_s = kDt, .window_periods = 401});
  r.reset(kW);
  double worst = 0;
  for (int k = 0; k < 3000; ++k) {
    r.update(line(k * kDt, rate * k * kDt));
    if (!r.ready()) continue;
    const double centre = (k - static_cast<double>(r.delay_periods())) * kDt;
    worst = std::max(worst, std::abs(r.phi_rad() - rate * centre));
  }
  EXPECT_LT(rad2deg(worst), 0.01);
  EXPECT_LT(r.phi_rad(), -0.7 * kPi);  // unwrapped through -pi/2
}

// 1 nm of white noise on a 0.1 um line: the angle's rms error over a 2 ms window is about
// sqrt(2 / N) noise / a = 0.04 deg, where one sample's is degrees.
TEST(AngleReadout, TheWindowDividesTheNoiseDown) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> nd(0, 1e-9);
  AngleReadout r({.dt_s = kDt, .window_periods = 401});
  r.reset(kW);
  double se = 0;
  int n = 0;
  for (int k = 0; k < 20000; ++k) {
    r.update(line(k * kDt, 0.4) + Eigen::Vector2d(nd(rng), nd(rng)));
    if (!r.ready() || k % 400) continue;
    se += (r.phi_rad() - 0.4) * (r.phi_rad() - 0.4);
    ++n;
  }
  const double rms_deg = rad2deg(std::sqrt(se / n));
  EXPECT_LT(rms_deg, 0.07);
  EXPECT_GT(rms_deg, 0.02);
}

TEST(AngleReadout, BadConfigurationsAreRefused) {
  EXPECT_THROW(AngleReadout({.dt_s = 0, .window_periods = 401}), std::invalid_argument);
  EXPECT_THROW(AngleReadout({.dt_s = kDt, .window_periods = 400}), std::invalid_argument);
}
