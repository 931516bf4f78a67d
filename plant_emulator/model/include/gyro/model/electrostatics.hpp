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

// Inverse of the capacitance model for a front end: x from the x electrodes' differential
// (C_x1 + C_x2 vs C_x3 + C_x4), y likewise.  Exact for the model above.
Eigen::Vector2d deflection_from_capacitances(const ElectrodeGeometry& el,
                                             const std::array<double, 8>& C_F);

// Electrostatic force (N) on the proof mass at deflection q, from the energy.
Eigen::Vector2d electrostatic_force(const ElectrodeGeometry& el, const Eigen::Vector2d& q_m,
                                    const ElectrodeVoltages& V);

// Linearised electrostatic stiffness K_e = -dF/dq at rest for the feedforward voltages
// (eq. 31, with N in Phi2): K_e = 4 eps0 t / d^2 [[Phi1, Phi2], [Phi2, Phi3]].
Eigen::Matrix2d electrostatic_stiffness(const ElectrodeGeometry& el, const DriveVoltages& v);

// K_e = -dF/dq at rest for any eight voltages: with the table's voltages and v_x = v_y = 0
// it is eq. (31); feedback voltages add 4 eps0 t g (v_x^2, v_y^2) / d^3 on the diagonal.
// What ExponentialIntegrator folds into the exactly propagated linear part.
Eigen::Matrix2d electrostatic_stiffness_at_rest(const ElectrodeGeometry& el, const ElectrodeVoltages& V);

// Linear force map at rest: F = G (v_x, v_y), G = 4 eps0 t/d^2 [[g A, -N d vq],[-N d vq, g B]].
Eigen::Matrix2d feedback_force_map(const ElectrodeGeometry& el, const DriveVoltages& v);

}  // namespace gyro
