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
