// Electrostatic "trimming" (§V-A): feedforward voltages v_q, v_xx, v_yy that cancel the
// identified anisoelasticity through the electrodes' negative electrostatic stiffness
// (eqs. 31-34), and the bias V_DC that maximises the trace of the tuned stiffness.
// Pure computation; not real-time (runs once per trim).
#pragma once

#include <Eigen/Dense>
#include <cstdint>
#include <stdexcept>

#include "gyro/model/device.hpp"
#include "gyro/model/electrostatics.hpp"

namespace gyro {

// Thrown when no trim exists that keeps the tuned stiffness above the margin; the
// message says why (the device would be unstable: pull-in).
struct TrimRefused : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct TrimSolution {
  DriveVoltages v;            // V_DC, v_xx, v_yy, v_q (v_x = v_y = 0)
  double k_tuned_N_per_m = 0; // diagonal of the tuned, diagonalised stiffness
  Eigen::Matrix2d K_total;    // K_i + K_n + K_e (eq. 31), linearised at rest
};

// Trim for a given bias: eqs. (33)/(34) for v_xx, v_yy, then eq. (32) for v_q.
// `mech` supplies kn, h, alpha (identified) and the electrode geometry.
// Throws TrimRefused if k_tuned <= margin_N_per_m; std::invalid_argument on bad input.
TrimSolution solve_trim(const DeviceParams& mech, double V_DC, double margin_N_per_m = 0.0);

// solve_trim without exceptions, for a loop that re-trims while it runs (front-end mode's
// re-trim at the same bias): the same solution in `out`, and a refusal as a status instead
// of TrimRefused.  BadInput: a non-finite or out-of-range field of `mech` (kn, h, alpha,
// the geometry), V_DC or margin, or a non-finite solution.  Real-time safe: no
// allocation, no exceptions.
enum class TrimStatus : std::uint8_t { Ok, Refused, BadInput };
TrimStatus solve_trim_status(const DeviceParams& mech, double V_DC, double margin_N_per_m,
                             TrimSolution& out) noexcept;

// Bias maximising trace(K) subject to (32)-(34), found numerically (Brent) on
// (0, V_max], V_max being where the isotropic softening alone reaches kn.
TrimSolution solve_optimal_trim(const DeviceParams& mech, double margin_N_per_m = 0.0);

}  // namespace gyro
