// The settings the runner sends a front end (docs/frontend.md §4, FeCommand), computed
// from the nominal model: the capture's deflection voltage, the PLL's centre frequency and
// the gains of the energy and quadrature loops.  Configure-time functions (called once per
// state entry, not per tick): they throw std::invalid_argument on input they cannot use.
//
// The loops' design, from the averaged dynamics (a pattern of amplitude a at omega, mass
// m; a force F cos psi or F (-sin psi) changes the matching amplitude at F / (2 m omega)):
//  - Energy loop: u_E (V) drives v = u_E (-sin psi) (cos theta, sin theta), a force of
//    G_par u_E in phase with the velocity along the pattern, so da/dt = b_E u_E with
//    b_E = G_par / (2 m omega).  With e = a_ref - a and u_E = kp e + ki int e, the loop is
//    b_E (kp + ki/s) / s: crossover omega_c = b_E kp, the PI zero at omega_c / zero_ratio.
//  - Quadrature loop: u_Q (V/m) drives a force of G_perp u_Q a across the pattern in phase
//    with its displacement, so the quadrature q grows at G_perp u_Q a / (2 m omega) and
//    epsilon = Q/E = 2 q / a at b_Q u_Q with b_Q = G_perp / (m omega).  The front end's
//    u_Q = -(kp epsilon + ki int epsilon), so the loop is b_Q (kp + ki/s) / s as well.
//  G_par and G_perp depend on the pattern angle when the trim makes A and B differ; the
//  gains use the mean of the two, trace(G)/2, so the crossover moves by the ratio of
//  G_par to that mean as the pattern turns (about +-20 % for the paper's 10 % device).
#pragma once

#include "gyro/model/device.hpp"
#include "gyro/model/electrostatics.hpp"

namespace gyro {

struct LoopGains {
  double kp = 0;  // energy: V/m; quadrature: V/m per unit epsilon
  double ki = 0;  // ... per second
};

// The force per volt along the unit direction at axis_rad, n^T G n (N/V), G the
// feedback_force_map of the DC voltages `dc`.  Pure.
double force_per_volt_along(const ElectrodeGeometry& el, const DriveVoltages& dc, double axis_rad);
// trace(G)/2: the loops' mean force per volt (N/V).  Pure.
double mean_force_per_volt(const ElectrodeGeometry& el, const DriveVoltages& dc);
// The device's isotropic stiffness at the DC voltages: k_n + trace(K_e)/2 (N/m).  Pure.
double stiffness_at_dc(const DeviceParams& dev, const DriveVoltages& dc);

// The electrode voltages of a capture's hold (docs/frontend.md §5, r = 1): the DC
// voltages `dc`, plus v sqrt(|cos axis|) on the x pair that pulls towards the axis (x1, x2
// when cos axis >= 0, else x3, x4) and v sqrt(|sin axis|) on the y pair likewise.  Pure.
ElectrodeVoltages capture_voltages(const DriveVoltages& dc, double v_V, double axis_rad);
// StartCapture's deflection voltage (V): the v whose capture_voltages hold the device
// `mech` (its k_n, h, alpha: the nominal one before the calibration, the identified one
// after) deflected along the axis by x_m.  Solved on the exact electrostatics, the static
// balance along the axis n.F_el(x n; V) = n.K_mech x n, by a secant from the estimate at
// rest (F = eps0 t g (v^2 + 2 A v) / d^2 along x with A = V_DC + v_xx, and likewise).  At
// 0 V DC this is the sample mode's balance k_n x0 = eps0 t g v^2 / (d - x0)^2.  Throws when
// no balance exists below half the gap (the bias pulls the mass in).
double capture_deflection_V(const DeviceParams& mech, const DriveVoltages& dc, double x_m, double axis_rad);
// sqrt(k/m) / (2 pi): SetPll's centre frequency for the tuned stiffness.
double tuned_frequency_Hz(double k_N_per_m, double m_kg);
// The PI gains for a crossover at crossover_Hz and the zero at crossover / zero_ratio,
// for the plants of the header.  G_N_per_V is the mean force per volt.
LoopGains energy_loop_gains(double G_N_per_V, double m_kg, double omega_rad_s, double crossover_Hz,
                            double zero_ratio = 4.0);
LoopGains quadrature_loop_gains(double G_N_per_V, double m_kg, double omega_rad_s, double crossover_Hz,
                                double zero_ratio = 4.0);

}  // namespace gyro
