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

// The describing function of the plates for a line orbit: at a -> 0 it is K_e at rest
// (n^T K_e n along, n_perp^T K_e n across); at a finite amplitude an x-only pair at bias
// V (k_e = -4 eps0 t g V^2 / d^3 per axis with no overlap terms) softens by
// 1 + 3/2 (a/d)^2 + 15/8 (a/d)^4 + ... (the cos phi coefficient of the series of
// 1/(d - x)^2 - 1/(d + x)^2), against a 64-point reference of the same integral.
TEST(Electrostatics, OrbitStiffnessIsTheDescribingFunction) {
  ElectrodeGeometry el;
  DriveVoltages v{.V_DC = 4.2, .v_xx = 0.35, .v_yy = -0.2, .v_q = -0.6};
  const auto V = electrode_voltages(v);
  const Eigen::Matrix2d Ke = electrostatic_stiffness_at_rest(el, V);
  for (double th : {0.0, 0.4, 1.3, 2.9}) {
    const Eigen::Vector2d n(std::cos(th), std::sin(th)), p(-n.y(), n.x());
    const OrbitStiffness s0 = orbit_stiffness(el, V, th, 0.0), s1 = orbit_stiffness(el, V, th, 1e-12);
    EXPECT_NEAR(s0.along_N_per_m, n.dot(Ke * n), 1e-12);
    EXPECT_NEAR(s0.across_N_per_m, p.dot(Ke * n), 1e-12);
    EXPECT_NEAR(s1.along_N_per_m, s0.along_N_per_m, 1e-9 * std::abs(s0.along_N_per_m));
    EXPECT_NEAR(s1.across_N_per_m, s0.across_N_per_m, 1e-9 * Ke.norm());
  }
  // One axis, no overlap term: the series.
  ElectrodeGeometry x_only = el;
  x_only.N = 0;
  ElectrodeVoltages Vx{};
  Vx.Vx = {4.2, 4.2, 4.2, 4.2};
  const double k0 = orbit_stiffness(x_only, Vx, 0.0, 0.0).along_N_per_m;
  for (double r : {0.05, 0.1, 0.2}) {
    const double k = orbit_stiffness(x_only, Vx, 0.0, r * x_only.d_m).along_N_per_m;
    const double series = 1 + 1.5 * r * r + 15.0 / 8 * std::pow(r, 4) + 35.0 / 16 * std::pow(r, 6);
    EXPECT_NEAR(k / k0, series, 3 * std::pow(r, 8)) << "a/d = " << r;
    EXPECT_NEAR(orbit_stiffness(x_only, Vx, 0.0, r * x_only.d_m).across_N_per_m, 0.0, 1e-15);
  }
  // Along y the x-only plates act not at all; at 45 deg they act on half the amplitude.
  EXPECT_NEAR(orbit_stiffness(x_only, Vx, kPi / 2, 0.2e-6).along_N_per_m, 0.0, 1e-15);
  const double k45 = orbit_stiffness(x_only, Vx, kPi / 4, 0.2e-6).along_N_per_m;
  const double r45 = 0.2e-6 * std::sqrt(0.5) / x_only.d_m;
  EXPECT_NEAR(k45 / (0.5 * k0), 1 + 1.5 * r45 * r45 + 15.0 / 8 * std::pow(r45, 4), 1e-6);
}
