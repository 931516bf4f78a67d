// The plant: 2-DOF lumped mass of eq. (9) in the rotating frame, with anisoelasticity,
// damping, the model extensions of docs/design.md §3, and the nonlinear electrodes.
// Drake-style: the plant is a const, pure function of (parameters, state, input, time);
// the caller owns state and time, so the emulator, the offline simulator and the tests all
// call the same code.  The equations themselves are motion.hpp's (one definition, shared
// with the discrepancy fit); the plant adds the electrodes and the rotation profile.
#pragma once

#include <Eigen/Dense>

#include "gyro/model/device.hpp"
#include "gyro/model/electrostatics.hpp"
#include "gyro/model/motion.hpp"
#include "gyro/model/rotation.hpp"

namespace gyro {

// What acts on the plant during one hold interval (zero-order hold).
struct PlantInput {
  ElectrodeVoltages V{};                              // electrode voltages (nonlinear force)
  Eigen::Vector2d F_ext_N = Eigen::Vector2d::Zero();  // ideal force actuator (studies)
};

struct PlantOptions {
  // Full rigid-frame kinematics (centrifugal Omega^2 q and Euler dOmega/dt x q terms) in
  // addition to the Coriolis term of eq. (9).  With them an isotropic oscillator precesses
  // with gain exactly 1; the paper's eq. (9) keeps Coriolis only.
  bool full_kinematics = true;
  bool electrostatics = true;  // false: ignore V (mechanical model only)
};

class Plant {
 public:
  Plant(DeviceParams p, RotationProfile rot, PlantOptions opt = {});

  const DeviceParams& params() const { return p_; }
  const RotationProfile& rotation() const { return rot_; }
  const PlantOptions& options() const { return opt_; }
  const MotionCoefficients& coefficients() const { return c_; }

  // du/dt.  Pure, real-time safe.  Near pull-in (|x| or |y| >= d) the force is undefined;
  // callers check `in_gap()` first (the integrator does).
  State derivatives(double t_s, const State& u, const PlantInput& in) const;

  // What the input applies (N): the ideal actuator plus, unless disabled, the electrodes.
  Eigen::Vector2d applied_force_N(const Eigen::Vector2d& q_m, const PlantInput& in) const {
    if (!opt_.electrostatics) return in.F_ext_N;
    return in.F_ext_N + electrostatic_force(p_.el, q_m, in.V);
  }
  FrameRate frame(double t_s) const { return {rot_.rate(t_s), rot_.rate_dot(t_s)}; }

  bool in_gap(const State& u) const;

  // Total mechanical energy per unit mass about the rest point, for the undamped unforced
  // linear model: 1/2 (v^2 + q^T K q / m).
  double energy_per_mass(double t_s, const State& u) const;

 private:
  DeviceParams p_;
  RotationProfile rot_;
  PlantOptions opt_;
  MotionCoefficients c_;  // resolved once: the RHS is the hot path
};

}  // namespace gyro
