// DeviceParams: the paper's device and the xi form of eq. (10).
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "gyro/model/device.hpp"

using namespace gyro;

TEST(Model, NaturalFrequencyIsPapers98kHz) {
  DeviceParams p;
  EXPECT_NEAR(p.natural_frequency_Hz(), 9785.8, 0.1);
}

TEST(Model, XiFormRoundTrips) {
  DeviceParams p = paper_device(0.10, 10);
  DeviceParams q;
  q.set_xi(p.xi1(), p.xi2(), p.xi3(), 0);
  EXPECT_NEAR(q.h_N_per_m, p.h_N_per_m, 1e-15);
  EXPECT_NEAR(q.alpha_rad, p.alpha_rad, 1e-15);
  // The principal axis at alpha carries kn + h (eq. 11).
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(p.K());
  EXPECT_NEAR(es.eigenvalues()[1], p.kn_N_per_m + p.h_N_per_m, 1e-12);
  const Eigen::Vector2d e = es.eigenvectors().col(1);
  EXPECT_NEAR(std::abs(e.x()), std::cos(p.alpha_rad), 1e-12);
}
