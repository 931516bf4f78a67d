// Orbital read-out (a, b, phi, P).
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "gyro/model/readout.hpp"

using namespace gyro;

TEST(Readout, OrbitalParametersOfKnownEllipse) {
  const double w = 6e4, a = 0.1e-6, b = 0.02e-6, phi = deg2rad(30), th = 0.7;
  const double c = std::cos(phi), s = std::sin(phi);
  State u(a * c * std::cos(th) - b * s * std::sin(th), a * s * std::cos(th) + b * c * std::sin(th),
          -w * a * c * std::sin(th) - w * b * s * std::cos(th),
          -w * a * s * std::sin(th) + w * b * c * std::cos(th));
  const Orbit o = orbit(u, w);
  EXPECT_NEAR(o.a_m, a, 1e-15);
  EXPECT_NEAR(o.b_m, b, 1e-15);
  EXPECT_NEAR(o.phi_rad, phi, 1e-9);
  EXPECT_NEAR(o.gamma_rad, th, 1e-9);
  EXPECT_NEAR(o.P_m2_per_s, w * a * b, 1e-20);
}

namespace {
// An ellipse of semi-axes a, b at angle phi, orbital phase w t: position and velocity
// (the velocity of the orbit itself, as an inertial observer sees it).
State ellipse(double t, double w, double a, double b, double phi) {
  const double c = std::cos(phi), s = std::sin(phi), ct = std::cos(w * t), st = std::sin(w * t);
  return {a * c * ct - b * s * st, a * s * ct + b * c * st, -w * (a * c * st + b * s * ct),
          w * (-a * s * st + b * c * ct)};
}
}  // namespace

// The averaged orbit of an ellipse sampled 26.5 times a period (not a whole number), read
// with a frequency 1 % off: its angle and semi-axes, with no twice-per-cycle ripple,
// where eq. (4) on one state at that frequency ripples.
TEST(Readout, AveragedPatternOfAnEllipseHasNoRipple) {
  const double w = 2 * kPi * 7541, dt = 5e-6, a = 0.1e-6, b = 0.01e-6, phi = deg2rad(-40);
  AveragedPattern ap(21, dt);
  EXPECT_EQ(ap.delay_samples(), 21u);
  double worst = 0, lo = 1e9, hi = -1e9;
  for (int k = 0; k < 400; ++k) {
    const State u = ellipse(k * dt, w, a, b, phi);
    ap.update(u.head<2>(), u.tail<2>(), 1.01 * w);
    const double p = orbit(u, 1.01 * w).phi_rad;
    lo = std::min(lo, p), hi = std::max(hi, p);
    if (!ap.ready()) continue;
    worst = std::max(worst, std::abs(ap.phi_rad() - phi));
    EXPECT_NEAR(ap.a_m(), a, 0.02 * a);
    EXPECT_NEAR(ap.b_m(), b, 0.02 * b);
  }
  EXPECT_LT(worst, 2e-5);
  EXPECT_GT(hi - lo, 20 * worst);  // eq. (4)'s ripple at the same frequency
}

// A line pattern turning in the device frame at -300 rad/s (its device-frame velocity has
// the turn in it; the inertial velocity does not): the angle refers to the window's
// centre, delay_samples back, with no ripple.
TEST(Readout, AveragedPatternOfATurningLineRefersToTheWindowCentre) {
  const double w = 2 * kPi * 7541, dt = 5e-6, a = 0.1e-6, Omega = 300;
  AveragedPattern ap(21, dt);
  PatternAngleTracker tr;
  for (int k = 0; k < 2000; ++k) {
    const double t = k * dt;
    const State u = ellipse(t, w, a, 0, -Omega * t);  // inertial motion seen in the turning frame
    ap.update(u.head<2>(), u.tail<2>(), w);
    if (!ap.ready()) continue;
    const double centre = (k - static_cast<int>(ap.delay_samples())) * dt;
    EXPECT_NEAR(tr.update(ap.phi_rad()), -Omega * centre, 1e-6) << k;
  }
  EXPECT_THROW(AveragedPattern(0, dt), std::invalid_argument);
  EXPECT_THROW(AveragedPattern(21, 0.0), std::invalid_argument);
}

// The read-out chain: the identity by default; offsets add; the y pick-off is
// g (y cos s + x sin s).
TEST(Readout, ReadoutChainMapsTheDeflection) {
  const Eigen::Vector2d q(1e-7, -4e-8);
  ReadoutChain none;
  EXPECT_TRUE(none.identity());
  EXPECT_EQ(none.apply(q), q);
  ReadoutChain c{3e-9, -2e-9, 1.1, deg2rad(5)};
  EXPECT_FALSE(c.identity());
  const Eigen::Vector2d m = c.apply(q);
  EXPECT_DOUBLE_EQ(m.x(), 1e-7 + 3e-9);
  EXPECT_NEAR(m.y(), 1.1 * (-4e-8 * std::cos(deg2rad(5)) + 1e-7 * std::sin(deg2rad(5))) - 2e-9, 1e-22);
}
