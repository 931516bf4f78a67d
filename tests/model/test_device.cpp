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

// The in-run perturbation adds in the (xi2, xi3) plane: 1 % at 30 deg twice is 2 % at 30
// deg; 1 % at 0 and 1 % at 45 deg is sqrt(2) % at 22.5 deg.  A perturbation that leaves a
// principal stiffness <= 0, or a non-finite one, is refused and changes nothing.
TEST(Model, AnisoelasticPerturbationsAdd) {
  DeviceParams p = paper_device(0.1, 10);
  ASSERT_TRUE(add_anisoelastic_perturbation(p, 0.01, deg2rad(30)));
  ASSERT_TRUE(add_anisoelastic_perturbation(p, 0.01, deg2rad(30)));
  EXPECT_NEAR(p.perturb_h_N_per_m, 0.02 * p.kn_N_per_m, 1e-15);
  EXPECT_NEAR(rad2deg(p.perturb_alpha_rad), 30, 1e-12);
  DeviceParams q = paper_device();
  ASSERT_TRUE(add_anisoelastic_perturbation(q, 0.01, 0));
  ASSERT_TRUE(add_anisoelastic_perturbation(q, 0.01, deg2rad(45)));
  EXPECT_NEAR(q.perturb_h_N_per_m, std::sqrt(2.0) * 0.01 * q.kn_N_per_m, 1e-15);
  EXPECT_NEAR(rad2deg(q.perturb_alpha_rad), 22.5, 1e-12);
  const DeviceParams before = q;
  EXPECT_FALSE(add_anisoelastic_perturbation(q, 1.5, 0));
  EXPECT_FALSE(add_anisoelastic_perturbation(q, std::nan(""), 0));
  EXPECT_FALSE(add_anisoelastic_perturbation(q, 0.01, kInf));
  EXPECT_EQ(q.perturb_h_N_per_m, before.perturb_h_N_per_m);
  EXPECT_EQ(q.perturb_alpha_rad, before.perturb_alpha_rad);
}
