// Physics of the device model: tests that fail if the physics were wrong.
#include <gtest/gtest.h>

#include "gyro/model/config.hpp"
#include "gyro/model/electrostatics.hpp"
#include "gyro/model/integrator.hpp"
#include "gyro/model/readout.hpp"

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

TEST(Model, EnergyConservedUndampedUnforced) {
  Plant plant(paper_device(0.10, 10), RotationProfile{}, {.full_kinematics = true, .electrostatics = false});
  Integrator integ;
  State u(0.1e-6, 0.02e-6, 0.0, 0.0);
  const double E0 = plant.energy_per_mass(0, u);
  double t = 0;
  for (int k = 0; k < 10000; ++k, t += 1e-6) ASSERT_EQ(integ.advance(plant, u, t, 1e-6, {}), StepStatus::Ok);
  EXPECT_NEAR(plant.energy_per_mass(t, u) / E0, 1.0, 1e-9);
}

TEST(Model, DampingDecaysAtQ) {
  DeviceParams p;
  p.set_Q(1000);
  Plant plant(p, RotationProfile{}, {.electrostatics = false});
  Integrator integ;
  State u(0.1e-6, 0, 0, 0);
  const double E0 = plant.energy_per_mass(0, u);
  const double T = 10e-3;
  ASSERT_EQ(integ.advance(plant, u, 0, T, {}), StepStatus::Ok);
  // energy decays as exp(-wn t / Q)
  EXPECT_NEAR(plant.energy_per_mass(T, u) / E0, std::exp(-p.omega_n() * T / 1000), 2e-3);
}

TEST(Model, IsotropicPrecessionGainIsOne) {
  const double W = 200.0;  // rad/s
  Plant plant(DeviceParams{}, RotationProfile::constant(W), {.electrostatics = false});
  Integrator integ;
  // At rest in the inertial frame: rotating-frame velocity -Omega x q.
  State u(0.1e-6, 0, 0, -W * 0.1e-6);
  PatternAngleTracker phi, phi_raw;
  double t = 0;
  const double dt = 1e-6;
  for (int k = 0; k < 10000; ++k, t += dt) {
    ASSERT_EQ(integ.advance(plant, u, t, dt, {}), StepStatus::Ok);
    // eq. (4) on inertial-equivalent velocities v + Omega x q is exact ...
    State ui = u;
    ui[2] -= W * u[1];
    ui[3] += W * u[0];
    phi.update(orbit(ui, plant.params().omega_n()).phi_rad);
    // ... and on the rotating-frame velocities a front end sees, off by O(Omega/wn).
    phi_raw.update(orbit(u, plant.params().omega_n()).phi_rad);
  }
  EXPECT_NEAR(phi.value() / (-W * t), 1.0, 1e-7);
  EXPECT_NEAR(phi_raw.value() / (-W * t), 1.0, 5 * W / plant.params().omega_n());
}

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

TEST(Config, ParsesPaperDeviceAndRotation) {
  const auto c = parse_model_config(R"(
[device]
h_rel = 0.10
alpha_deg = 10
Q = 5000
[electrodes]
N = 52
[rotation]
rate_rad_per_s = 100
[[rotation.sine]]
amplitude_rad_per_s = 5
freq_Hz = 50
)", "t.toml");
  EXPECT_NEAR(c.device.h_N_per_m, 0.155, 1e-15);
  EXPECT_NEAR(c.device.Q(), 5000, 1e-9);
  EXPECT_EQ(c.rotation.terms().size(), 2u);
}

TEST(Config, BadInputNamesTheField) {
  auto msg = [](const std::string& text) {
    try {
      parse_model_config(text, "bad.toml");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(msg("[device]\nm_kg = -1e-10\n").find("m_kg"), std::string::npos);
  EXPECT_NE(msg("[electrodes]\nd_m = 0\n").find("d_m"), std::string::npos);
  EXPECT_NE(msg("[electrodes]\nd_m = -2e-6\n").find("d_m"), std::string::npos);
  EXPECT_NE(msg("[device]\nkn_N_per_m = nan\n").find("kn_N_per_m: is NaN"), std::string::npos);
  EXPECT_NE(msg("[device]\nkn_N_per_mm = 1.5\n").find("bad.toml:2: device.kn_N_per_mm: unknown key"), std::string::npos);
  EXPECT_NE(msg("[devise]\n").find("devise"), std::string::npos);
  EXPECT_NE(msg("[device]\nm_kg = \"heavy\"\n").find("must be a number"), std::string::npos);
  EXPECT_NE(msg("[device\n").find("bad.toml:1"), std::string::npos);
  EXPECT_NE(msg("[[rotation.step]]\nrate_rad_per_s = 1\nrise_s = 0\n").find("rise_s"), std::string::npos);
  EXPECT_NE(msg("[device]\nh_rel = 1.2\n").find("h_N_per_m"), std::string::npos);
}
