// Device parameters of the 2-DOF lumped-mass whole-angle gyroscope (Painter & Shkel 2003,
// eqs. 9-11) and of its 8-electrode parallel-plate actuator (§V). Value types only: no I/O.
#pragma once

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <string>

namespace gyro {

inline constexpr double kPi = 3.14159265358979323846;
inline constexpr double kInf = std::numeric_limits<double>::infinity();
inline double deg2rad(double d) { return d * kPi / 180.0; }
inline double rad2deg(double r) { return r * 180.0 / kPi; }

// Parallel-plate electrode geometry of §V.  The paper gives g, d, eps0; t and N are not
// given.  The reported optimum bias 4.20 V for h/kn = 10 %, alpha = 10 deg pins t*N to about
// 1.03e-4 m (docs/design.md §3).  We choose t = 2 um and N = 52 (t*N = 1.04e-4 m), see
// tests/test_trim.cpp for the resulting optimum.
struct ElectrodeGeometry {
  double g_m = 1200e-6;          // total parallel-plate overlap, g = N*x0
  double d_m = 2e-6;             // parallel-plate gap
  double t_m = 2e-6;             // structural thickness
  double N = 52;                 // number of control electrode sets
  double eps0_F_per_m = 8.854e-12;
};

// Mechanical device.  Stiffness K = kn*I + h*[[cos2a, sin2a],[sin2a, -cos2a]] + xi4*S
// (S = [[0,1],[-1,0]]) plus an optional further anisoelastic perturbation (the paper's
// in-run 1 %).  Damping D = R(theta_tau) diag(2/tau1, 2/tau2) R^T (isotropic: tau = 2Q/wn).
// The extra fields (k3, dkn_per_s, mu) are the model extensions of docs/design.md §3; all zero
// means the paper's model exactly.
struct DeviceParams {
  double m_kg = 4.10e-10;
  double kn_N_per_m = 1.55;
  double h_N_per_m = 0.0;        // half the principal stiffness difference, 2h = K1 - K2
  double alpha_rad = 0.0;        // principal-axis misalignment
  double xi4_N_per_m = 0.0;      // skew-symmetric (non-conservative) stiffness, normally 0
  double perturb_h_N_per_m = 0.0;    // in-run anisoelastic perturbation h2
  double perturb_alpha_rad = 0.0;    // ... and its axis
  double tau1_s = kInf;          // damping time constants along the damping axes
  double tau2_s = kInf;
  double theta_tau_rad = 0.0;
  double k3_N_per_m3 = 0.0;      // isotropic cubic spring: F = -k3 r^2 q
  double dkn_per_s = 0.0;        // relative kn drift: kn(t) = kn (1 + dkn_per_s t)
  double mu_per_m2 = 0.0;        // amplitude-dependent damping: D (1 + mu r^2)
  ElectrodeGeometry el;

  double omega_n() const { return std::sqrt(kn_N_per_m / m_kg); }
  double natural_frequency_Hz() const { return omega_n() / (2.0 * kPi); }

  // Isotropic damping from a quality factor (Q = inf: undamped).
  void set_Q(double Q);
  // Isotropic-equivalent Q (mean decay rate); inf when undamped.
  double Q() const;
  // (kn, h, alpha) from the xi form of eq. (10): xi1 = kn, xi2 = h cos2a, xi3 = h sin2a.
  void set_xi(double xi1, double xi2, double xi3, double xi4);
  double xi1() const { return kn_N_per_m; }
  double xi2() const { return h_N_per_m * std::cos(2 * alpha_rad); }
  double xi3() const { return h_N_per_m * std::sin(2 * alpha_rad); }

  // Mechanical stiffness matrix at device time t (includes drift and perturbation).
  Eigen::Matrix2d K(double t_s = 0.0) const;
  // Damping matrix D (per unit mass, 1/s), without the amplitude factor.
  Eigen::Matrix2d D() const;

  // Throws std::invalid_argument naming the offending field.
  void validate() const;
};

// The paper's device (§V-C defaults) with anisoelasticity h = h_rel * kn at alpha.
DeviceParams paper_device(double h_rel = 0.0, double alpha_deg = 0.0);

// The anisoelastic part h*[[cos2a, sin2a],[sin2a,-cos2a]] (eq. 11).
Eigen::Matrix2d anisoelastic(double h, double alpha_rad);

// Adds a further in-run anisoelastic perturbation of delta_h_rel * kn at delta_alpha to
// p's (the sum of two anisoelastic matrices is one: added in the (xi2, xi3) plane).  False,
// and p unchanged, when an argument is not finite or a principal stiffness would not stay
// > 0 (the device would not be a resonator).  The emulators' AddPerturbation command.
bool add_anisoelastic_perturbation(DeviceParams& p, double delta_h_rel, double delta_alpha_rad);

}  // namespace gyro
