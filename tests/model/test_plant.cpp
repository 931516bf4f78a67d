// The plant's equations of motion (integrated by the RKF78 reference): energy, damping,
// and the rotating frame's kinematics.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "gyro/model/integrator.hpp"
#include "gyro/model/readout.hpp"

using namespace gyro;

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
