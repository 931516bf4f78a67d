// Rotation-rate profiles.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "gyro/model/rotation.hpp"
#include "gyro/model/device.hpp"

using namespace gyro;

TEST(Rotation, IntegralMatchesRate) {
  RotationProfile r = RotationProfile::constant(10);
  r.add({.kind = RotationTerm::Kind::Step, .a = 50, .t0 = 1e-3, .rise = 1e-4});
  r.add({.kind = RotationTerm::Kind::Ramp, .a = 1e4, .t0 = 2e-3, .t1 = 4e-3});
  r.add({.kind = RotationTerm::Kind::Sine, .a = 20, .f = 300, .phase = 0.3});
  double s = 0;
  const int n = 200000;
  const double T = 6e-3, dt = T / n;
  for (int k = 0; k < n; ++k) s += r.rate((k + 0.5) * dt) * dt;
  EXPECT_NEAR(r.integral(T), s, 1e-9);
  EXPECT_NEAR(r.rate_dot(3e-3), 1e4 + 20 * 2 * kPi * 300 * std::cos(2 * kPi * 300 * 3e-3 + 0.3), 1e-6);
}

// RotationHistory (the emulators' SetRotationProfile): the angle stays continuous across
// a change and then follows the new profile; the rate step is returned.
TEST(Rotation, HistoryKeepsTheAngleContinuous) {
  RotationHistory h(RotationProfile::constant(100));
  EXPECT_DOUBLE_EQ(h.ideal_angle(0.01), -1.0);
  RotationProfile sine = RotationProfile::constant(-50);
  sine.add({.kind = RotationTerm::Kind::Sine, .a = 20, .f = 300, .phase = 0.3});
  const double dW = h.change(sine, 0.01);
  EXPECT_DOUBLE_EQ(dW, sine.rate(0.01) - 100);
  EXPECT_NEAR(h.ideal_angle(0.01), -1.0, 1e-15);
  EXPECT_NEAR(h.integral(0.02) - h.integral(0.01), sine.integral(0.02) - sine.integral(0.01), 1e-15);
  EXPECT_EQ(h.profile().terms().size(), 2u);
}
