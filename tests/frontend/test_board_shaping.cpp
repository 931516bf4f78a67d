// plant_emulator/frontend/src/board.cpp, the loops' force shaping: on a trimmed device
// whose DC voltages make A != B, the board's loop voltages are shaped by trace(G)/2 G^-1,
// so the energy loop's force is along the pattern (and the quadrature loop's across it),
// and growing the pattern does not turn it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "gyro/frontend/board.hpp"
#include "gyro/model/electrostatics.hpp"
#include "gyro/trim/trim.hpp"

using namespace gyro;
using namespace gyro::fe;

namespace {
std::array<double, 8> dc_of(const DriveVoltages& v) {
  const ElectrodeVoltages V = electrode_voltages(v);
  return {V.Vx[0], V.Vx[1], V.Vx[2], V.Vx[3], V.Vy[0], V.Vy[1], V.Vy[2], V.Vy[3]};
}

// The paper's 10 % device, trimmed exactly, released from a line pattern of a_m at
// theta_deg, under `rate_deg_s`; PLL at the tuned frequency, energy loop (10 Hz) and,
// when quad_Hz > 0, the quadrature loop, both from the mean force per volt.
struct Trimmed {
  FrontEndBoardConfig cfg;
  TrimSolution trim;
  std::unique_ptr<FrontEndBoard> b;
  Trimmed(double a_m, double theta_deg, double rate_deg_s, double quad_Hz) {
    cfg.device = paper_device(0.10, 10);
    cfg.device.set_Q(1e4);
    cfg.rotation = RotationProfile::constant(deg2rad(rate_deg_s));
    cfg.u0 << a_m * std::cos(deg2rad(theta_deg)), a_m * std::sin(deg2rad(theta_deg)), 0, 0;
    trim = solve_optimal_trim(cfg.device);
    b = std::make_unique<FrontEndBoard>(cfg);
    EXPECT_TRUE(b->set_dc_voltages(dc_of(trim.v)));
    const double m = cfg.device.m_kg, w = std::sqrt(trim.k_tuned_N_per_m / m);
    const double G = 0.5 * feedback_force_map(cfg.device.el, trim.v).trace();
    const double wE = 2 * kPi * 10, wQ = 2 * kPi * quad_Hz;
    EXPECT_TRUE(b->set_pll(w / (2 * kPi), 50));
    EXPECT_TRUE(b->set_energy_loop(1e-7, wE * 2 * m * w / G, wE * wE * 2 * m * w / G / 4));
    EXPECT_TRUE(b->set_quad_loop(quad_Hz > 0, wQ * m * w / G, wQ * wQ * m * w / G / 4));
    EXPECT_TRUE(b->set_mode(Mode::Run));
  }
};
}  // namespace

TEST(FrontEndBoard, EnergyLoopsForceIsAlongThePattern) {
  Trimmed t(5e-8, 30, 0, 0);
  for (int k = 0; k < 40; ++k) t.b->tick();  // the PLL and the averages settle
  const Eigen::Matrix2d G = feedback_force_map(t.cfg.device.el, t.trim.v);
  const auto& dc = t.b->dc_voltages();
  double worst_force = 0, worst_voltage = 0;
  for (int k = 0; k < 20; ++k) {
    t.b->tick();
    const ElectrodeVoltages& V = t.b->applied_voltages();
    // x1 = dc + v_x, x3 = dc - v_x (and y likewise): the feedback voltages back.
    const Eigen::Vector2d v(0.5 * ((V.Vx[0] - dc[0]) - (V.Vx[2] - dc[2])), 0.5 * ((V.Vy[0] - dc[4]) - (V.Vy[2] - dc[6])));
    if (v.norm() < 1e-9) continue;
    const double th = t.b->true_orbit().phi_rad;
    const Eigen::Vector2d n_perp(-std::sin(th), std::cos(th));
    const Eigen::Vector2d F = G * v;
    worst_force = std::max(worst_force, std::abs(std::asin(n_perp.dot(F) / F.norm())));
    worst_voltage = std::max(worst_voltage, std::abs(std::asin(n_perp.dot(v) / v.norm())));
  }
  std::printf("energy loop at 30 deg: force %.3f deg off the pattern, voltage %.3f deg\n", rad2deg(worst_force),
              rad2deg(worst_voltage));
  EXPECT_LT(rad2deg(worst_force), 0.5);
  EXPECT_GT(rad2deg(worst_voltage), 5.0);  // what the force would be off by, unshaped
}

TEST(FrontEndBoard, GrowingThePatternDoesNotTurnIt) {
  // 10 nm to 0.1 um under 1000 deg/s: the pattern precesses with the rotation throughout.
  Trimmed t(1e-8, 0, 1000, 1000);
  const double th0 = t.b->true_pattern_angle_rad();
  for (int k = 0; k < 200; ++k) t.b->tick();  // 0.1 s
  const double turned = t.b->true_pattern_angle_rad() - th0, ideal = t.b->true_pattern_ideal_rad();
  std::printf("grown to %.3g m: turned %.3f deg, ideal %.3f deg\n", t.b->amplitude_m(), rad2deg(turned),
              rad2deg(ideal));
  EXPECT_GT(t.b->amplitude_m(), 0.9e-7);
  EXPECT_NEAR(rad2deg(turned), rad2deg(ideal), 1.0);  // 12 deg off, unshaped
}
