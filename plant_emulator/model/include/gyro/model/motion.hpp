// The equations of motion, defined once: eq. (9) of the paper in the rotating frame with
// anisoelasticity and damping, plus the model extensions of docs/design.md §3
// (anisodamping tau1, tau2, theta_tau; cubic stiffness k3; stiffness drift dkn_per_s;
// amplitude-dependent damping mu).  Per unit mass, with q = (x, y), v = q', r^2 = |q|^2:
//
//   q'' = -(K0/m) q - D v                                  linear_acceleration
//         - (kn dkn_per_s t + k3 r^2)/m q - mu r^2 D v     extension_acceleration
//         - 2 W J v + W^2 q - W' J q                       frame_acceleration
//         + F/m                                            applied force (electrodes, actuators)
//
//   K0 = kn I + h [[cos2a, sin2a], [sin2a, -cos2a]] + (in-run perturbation) + xi4 S
//   D  = R(theta_tau) diag(2/tau1, 2/tau2) R(theta_tau)^T,   J (x, y) = (-y, x).
//
// Everything here is inline on fixed-size Eigen types: the discrepancy fit evaluates these
// terms ~10^8 times per analysis.  Who integrates them, and how:
//   - Plant::derivatives (plant.hpp) sums them; Integrator (RKF78, error control) steps it
//     for the emulator, ExponentialIntegrator (exact linear part + Lawson RK4) for the
//     offline simulator;
//   - the discrepancy fit (gyro_discrepancy) propagates linear_system() exactly and
//     integrates extension_acceleration() and the electrode force by Lawson RK4 (lawson.hpp).
#pragma once

#include <Eigen/Dense>

#include "gyro/model/device.hpp"

namespace gyro {

// u = (x, y, xdot, ydot) in m and m/s, in the rotating (device) frame.
using State = Eigen::Vector4d;

// Unit rotation about the sense axis: J (x, y) = (-y, x).
inline Eigen::Vector2d J_times(const Eigen::Vector2d& q) { return {-q.y(), q.x()}; }

// D = R(theta_tau) diag(2/tau1, 2/tau2) R^T (1/s); tau = inf is an undamped axis.  A negative
// tau (a growing mode) is allowed: the fit may pass through one.
Eigen::Matrix2d damping_matrix(double tau1_s, double tau2_s, double theta_tau_rad);

// The coefficients of the equations, resolved once from the parameters.  No validation:
// the discrepancy fit explores values a device would refuse (DeviceParams::validate does
// that for the plant).
struct MotionCoefficients {
  double m_kg = 1;
  Eigen::Matrix2d K0_N_per_m = Eigen::Matrix2d::Zero();  // stiffness at t = 0
  Eigen::Matrix2d D_per_s = Eigen::Matrix2d::Zero();     // damping, without the amplitude factor
  double dk_N_per_m_s = 0;   // kn * dkn_per_s: K(t) = K0 + dk t I
  double k3_N_per_m3 = 0;
  double mu_per_m2 = 0;
  bool has_extensions() const { return dk_N_per_m_s != 0 || k3_N_per_m3 != 0 || mu_per_m2 != 0; }
};
MotionCoefficients motion_coefficients(const DeviceParams& p);

// The rotation at one instant: rate W and its derivative (Euler term).
struct FrameRate {
  double W_rad_per_s = 0;
  double W_dot_rad_per_s2 = 0;
};

inline Eigen::Vector2d linear_acceleration(const MotionCoefficients& c, const Eigen::Vector2d& q,
                                           const Eigen::Vector2d& v) {
  return -(c.K0_N_per_m * q) / c.m_kg - c.D_per_s * v;
}

inline Eigen::Vector2d extension_acceleration(const MotionCoefficients& c, double t_s,
                                              const Eigen::Vector2d& q, const Eigen::Vector2d& v) {
  const double r2 = q.squaredNorm();
  return -(c.dk_N_per_m_s * t_s + c.k3_N_per_m3 * r2) / c.m_kg * q - c.mu_per_m2 * r2 * (c.D_per_s * v);
}

// Coriolis always; centrifugal and Euler with full rigid-frame kinematics (with them an
// isotropic oscillator precesses with gain exactly 1; the paper's eq. (9) keeps Coriolis).
inline Eigen::Vector2d frame_acceleration(const FrameRate& w, bool full_kinematics,
                                          const Eigen::Vector2d& q, const Eigen::Vector2d& v) {
  Eigen::Vector2d a = -2.0 * w.W_rad_per_s * J_times(v);
  if (full_kinematics) a += w.W_rad_per_s * w.W_rad_per_s * q - w.W_dot_rad_per_s2 * J_times(q);
  return a;
}

// q'' for an applied force F (electrodes, ideal actuators).
inline Eigen::Vector2d acceleration(const MotionCoefficients& c, const FrameRate& w, bool full_kinematics,
                                    double t_s, const Eigen::Vector2d& q, const Eigen::Vector2d& v,
                                    const Eigen::Vector2d& F_N) {
  Eigen::Vector2d a = linear_acceleration(c, q, v) + frame_acceleration(w, full_kinematics, q, v) + F_N / c.m_kg;
  if (c.has_extensions()) a += extension_acceleration(c, t_s, q, v);
  return a;
}

// A step dW in the frame's rate at an instant keeps the inertial velocity: the
// rotating-frame velocity jumps by -dW J q (the integral of the Euler term over the
// step).  With the paper's Coriolis-only model there is no such term.  Real-time safe.
inline void keep_inertial_velocity(Eigen::Vector4d& u, double dW_rad_per_s, bool full_kinematics) {
  if (!full_kinematics) return;
  u[2] += dW_rad_per_s * u[1];
  u[3] -= dW_rad_per_s * u[0];
}

// The linear, time-invariant part as a first-order system u' = A u at a constant rate W
// (no Euler term), with a further linear stiffness K_extra (e.g. the electrodes' at rest,
// K_e = -dF/dq) folded in.  What the exact propagators exponentiate.
Eigen::Matrix4d linear_system(const MotionCoefficients& c, double W_rad_per_s, bool full_kinematics,
                              const Eigen::Matrix2d& K_extra_N_per_m = Eigen::Matrix2d::Zero());

// A frequency scale of linear_system (rad/s): the exponential is taken with velocities in
// units of it, which keeps A ~ w instead of mixing w^2 with 1.
double linear_frequency_scale(const MotionCoefficients& c, double W_rad_per_s);

}  // namespace gyro
