// The energy-derived eight-electrode actuator.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "gyro/model/electrostatics.hpp"

using namespace gyro;

TEST(Electrostatics, ZeroNetForceAtRestForAnyTrim) {
  ElectrodeGeometry el;
  for (double vq : {-0.3, 0.0, 0.7}) {
    DriveVoltages v{.V_DC = 4.2, .v_xx = 0.4, .v_yy = -0.1, .v_q = vq};
    const Eigen::Vector2d F = electrostatic_force(el, Eigen::Vector2d::Zero(), electrode_voltages(v));
    EXPECT_LT(F.norm(), 1e-22) << "vq=" << vq;
  }
}

TEST(Electrostatics, StiffnessMatchesEq31ByFiniteDifferences) {
  ElectrodeGeometry el;
  DriveVoltages v{.V_DC = 4.2, .v_xx = 0.35, .v_yy = 0.0, .v_q = -0.6};
  const auto V = electrode_voltages(v);
  const double h = 1e-10;
  Eigen::Matrix2d Kfd;
  for (int j = 0; j < 2; ++j) {
    Eigen::Vector2d dq = Eigen::Vector2d::Zero();
    dq[j] = h;
    Kfd.col(j) = -(electrostatic_force(el, dq, V) - electrostatic_force(el, -dq, V)) / (2 * h);
  }
  const Eigen::Matrix2d Ke = electrostatic_stiffness(el, v);
  EXPECT_LT((Kfd - Ke).norm() / Ke.norm(), 1e-7) << "FD:\n" << Kfd << "\neq31:\n" << Ke;
  EXPECT_NEAR(Ke(0, 1), Ke(1, 0), 1e-18);  // symmetric: conservative
}

TEST(Electrostatics, FeedbackForceMapIsExactAtRest) {
  ElectrodeGeometry el;
  DriveVoltages v{.V_DC = 4.2, .v_xx = 0.35, .v_q = -0.6};
  v.v_x = 0.013;
  v.v_y = -0.021;
  const Eigen::Vector2d F = electrostatic_force(el, Eigen::Vector2d::Zero(), electrode_voltages(v));
  const Eigen::Vector2d Fl = feedback_force_map(el, v) * Eigen::Vector2d(v.v_x, v.v_y);
  EXPECT_LT((F - Fl).norm() / Fl.norm(), 1e-12);
}

TEST(Electrostatics, CapacitanceReadoutInvertsExactly) {
  ElectrodeGeometry el;
  const Eigen::Vector2d q(0.123e-6, -0.045e-6);
  const Eigen::Vector2d r = deflection_from_capacitances(el, capacitances(el, q));
  EXPECT_NEAR(r.x(), q.x(), 1e-20);
  EXPECT_NEAR(r.y(), q.y(), 1e-20);
}

TEST(Electrostatics, ForceIsGradientOfEnergy) {
  ElectrodeGeometry el;
  const auto V = electrode_voltages({.V_DC = 3.0, .v_xx = 0.2, .v_yy = 0.1, .v_q = 0.4, .v_x = 0.3, .v_y = -0.2});
  const Eigen::Vector2d q(0.3e-6, -0.2e-6);
  auto W = [&](const Eigen::Vector2d& p) {
    const auto C = capacitances(el, p);
    double w = 0;
    for (int k = 0; k < 4; ++k) w += 0.5 * (C[k] * V.Vx[k] * V.Vx[k] + C[4 + k] * V.Vy[k] * V.Vy[k]);
    return w;
  };
  const double h = 1e-11;
  const Eigen::Vector2d F = electrostatic_force(el, q, V);
  for (int j = 0; j < 2; ++j) {
    Eigen::Vector2d dq = Eigen::Vector2d::Zero();
    dq[j] = h;
    EXPECT_NEAR((W(q + dq) - W(q - dq)) / (2 * h), F[j], 1e-6 * F.norm());
  }
}

// The front ends' read-out: the model's capacitances in fF, rounded to the quantum, and a
// deflection beyond 0.999 d (or a non-finite one) clipped and flagged.
TEST(Electrostatics, MeasuredCapacitancesQuantiseAndClip) {
  const ElectrodeGeometry el;
  const Eigen::Vector2d q(0.3e-6, -0.2e-6);
  bool clipped = true;
  const auto exact = measured_capacitances_fF(el, q, 0, clipped);
  EXPECT_FALSE(clipped);
  const auto C = capacitances(el, q);
  for (std::size_t k = 0; k < 8; ++k) EXPECT_NEAR(exact[k], C[k] * 1e15, 1e-12 * exact[k]);
  const auto rounded = measured_capacitances_fF(el, q, 1e-3, clipped);
  for (std::size_t k = 0; k < 8; ++k) {
    EXPECT_LE(std::abs(rounded[k] - exact[k]), 0.5e-3 + 1e-12);
    EXPECT_NEAR(std::remainder(rounded[k], 1e-3), 0.0, 1e-9);
  }
  const auto far = measured_capacitances_fF(el, Eigen::Vector2d(5e-6, 0), 0, clipped);
  EXPECT_TRUE(clipped);
  std::array<double, 8> far_F{};
  for (std::size_t k = 0; k < 8; ++k) far_F[k] = far[k] * 1e-15;
  EXPECT_NEAR(deflection_from_capacitances(el, far_F).x(), 0.999 * el.d_m, 1e-15);
  const auto nan = measured_capacitances_fF(el, Eigen::Vector2d(std::nan(""), 0), 0, clipped);
  EXPECT_TRUE(clipped);
  for (double c : nan) EXPECT_TRUE(std::isfinite(c));
}
