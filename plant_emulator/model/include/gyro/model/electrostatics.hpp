// Eight-electrode nonlinear parallel-plate actuator of §V, derived from energy
// (docs/design.md §3): electrode k of axis i has C = eps0 t (g -/+ N j) / (d -/+ i),
// W = 1/2 sum C V^2, F = dW/dq at constant voltage.  All functions are pure and real-time
// safe (no allocation, no exceptions).
#pragma once

#include <Eigen/Dense>
#include <array>

#include "gyro/model/device.hpp"

namespace gyro {

// Voltages on the eight electrodes.  Index 0..3 = electrodes 1..4 of each axis.
// Electrode i,1: gap d - i, overlap g - N j;  i,2: gap d - i, overlap g + N j;
//           i,3: gap d + i, overlap g - N j;  i,4: gap d + i, overlap g + N j.
struct ElectrodeVoltages {
  std::array<double, 4> Vx{};
  std::array<double, 4> Vy{};
};

// The control parameters of §V: bias V_DC, feedforward trim (v_xx, v_yy, v_q) and the
// state-dependent feedback (v_x, v_y).
struct DriveVoltages {
  double V_DC = 0, v_xx = 0, v_yy = 0, v_q = 0, v_x = 0, v_y = 0;
};

// The voltage table of docs/design.md §3 (corrected from the paper): with A = V_DC + v_xx,
// B = V_DC + v_yy, Vx = (A+vq+vx, A-vq+vx, A-vq-vx, A+vq-vx),
// Vy = (B+vq+vy, B-vq+vy, B-vq-vy, B+vq-vy).  Zero net force at rest for any vq.
ElectrodeVoltages electrode_voltages(const DriveVoltages& v);

// Electrode capacitances (F) at deflection q: {x1..x4, y1..y4}.  What a front end measures.
std::array<double, 8> capacitances(const ElectrodeGeometry& el, const Eigen::Vector2d& q_m);

// What a C/V front end reads: the capacitances (fF) at a deflection q_m that already
// carries the read-out noise, the deflection clipped just inside the gap (0.999 d, a
// finite stand-in for a non-finite one) and each value rounded to quantum_fF (0: not
// rounded).  `clipped` is set when a channel clipped.  Real-time safe.  The sample-mode
// emulator puts these on the bus, the front-end board demodulates them.
std::array<double, 8> measured_capacitances_fF(const ElectrodeGeometry& el, Eigen::Vector2d q_m,
                                               double quantum_fF, bool& clipped);

// Inverse of the capacitance model for a front end: x from the x electrodes' differential
// (C_x1 + C_x2 vs C_x3 + C_x4), y likewise.  Exact for the model above.
Eigen::Vector2d deflection_from_capacitances(const ElectrodeGeometry& el,
                                             const std::array<double, 8>& C_F);

// Electrostatic force (N) on the proof mass at deflection q, from the energy.  Inline: it
// is the plant's hot path (4 evaluations per Lawson step, 13 per RKF78 step).
inline Eigen::Vector2d electrostatic_force(const ElectrodeGeometry& el, const Eigen::Vector2d& q_m,
                                           const ElectrodeVoltages& V);

// Linearised electrostatic stiffness K_e = -dF/dq at rest for the feedforward voltages
// (eq. 31, with N in Phi2): K_e = 4 eps0 t / d^2 [[Phi1, Phi2], [Phi2, Phi3]].
Eigen::Matrix2d electrostatic_stiffness(const ElectrodeGeometry& el, const DriveVoltages& v);

// K_e = -dF/dq at rest for any eight voltages: with the table's voltages and v_x = v_y = 0
// it is eq. (31); feedback voltages add 4 eps0 t g (v_x^2, v_y^2) / d^3 on the diagonal.
// What ExponentialIntegrator folds into the exactly propagated linear part.
Eigen::Matrix2d electrostatic_stiffness_at_rest(const ElectrodeGeometry& el, const ElectrodeVoltages& V);

// The electrodes' stiffness as a straight-line orbit q = a n cos(phi) sees it, n at
// theta: the in-phase fundamental of the force per metre, K n = -F_1 / a (the describing
// function), resolved along n and across it.  At a -> 0 it is n^T K_e n and
// n_perp^T K_e n of electrostatic_stiffness_at_rest; at a finite amplitude each axis'
// plates stiffen as 1 + 3/2 (a_i/d)^2 + ..., a_i = a cos theta on x and a sin theta on y:
// an anisotropy of period 90 deg in theta that no trim at rest removes.  What front-end
// mode's re-trim subtracts from the frequency and the quadrature effort it fits.
// Trapezoidal over 32 points of phi (spectrally accurate for this smooth periodic force).
// Pure and real-time safe; a_m must be < d_m (not checked here: the caller's pattern is).
struct OrbitStiffness {
  double along_N_per_m = 0, across_N_per_m = 0;
};
OrbitStiffness orbit_stiffness(const ElectrodeGeometry& el, const ElectrodeVoltages& V, double theta_rad,
                               double a_m);

// Linear force map at rest: F = G (v_x, v_y), G = 4 eps0 t/d^2 [[g A, -N d vq],[-N d vq, g B]].
Eigen::Matrix2d feedback_force_map(const ElectrodeGeometry& el, const DriveVoltages& v);

inline Eigen::Vector2d electrostatic_force(const ElectrodeGeometry& el, const Eigen::Vector2d& q,
                                           const ElectrodeVoltages& V) {
  // F_i = 1/2 sum_k V_k^2 dC_k/dq_i.  Each axis' electrodes pull along their own axis
  // (1/(d -/+ i)^2 terms) and, through the overlap g -/+ N j, along the other axis.
  const double e = el.eps0_F_per_m * el.t_m, g = el.g_m, d = el.d_m, N = el.N;
  const double x = q.x(), y = q.y();
  const auto& a = V.Vx;
  const auto& b = V.Vy;
  const double a1 = a[0] * a[0], a2 = a[1] * a[1], a3 = a[2] * a[2], a4 = a[3] * a[3];
  const double b1 = b[0] * b[0], b2 = b[1] * b[1], b3 = b[2] * b[2], b4 = b[3] * b[3];
  // The four reciprocal gaps from one division (a division costs as much as ten products).
  const double Px = (d - x) * (d + x), Py = (d - y) * (d + y);
  const double inv = 1.0 / (Px * Py);
  const double ix = Py * inv, iy = Px * inv;  // 1/Px, 1/Py
  const double imx = (d + x) * ix, ipx = (d - x) * ix;
  const double imy = (d + y) * iy, ipy = (d - y) * iy;
  const double Fx = (g - N * y) * imx * imx * a1 + (g + N * y) * imx * imx * a2 -
                    (g - N * y) * ipx * ipx * a3 - (g + N * y) * ipx * ipx * a4 +
                    N * (-imy * b1 + imy * b2 - ipy * b3 + ipy * b4);
  const double Fy = (g - N * x) * imy * imy * b1 + (g + N * x) * imy * imy * b2 -
                    (g - N * x) * ipy * ipy * b3 - (g + N * x) * ipy * ipy * b4 +
                    N * (-imx * a1 + imx * a2 - ipx * a3 + ipx * a4);
  return {0.5 * e * Fx, 0.5 * e * Fy};
}

}  // namespace gyro
