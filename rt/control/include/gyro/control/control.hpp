// Control laws of the runtime (pure, real-time safe: no allocation, no exceptions on the
// update path, explicit inputs, status out).  PX4-style small classes with reset().
//  - QuadratureFeedback: eq. (13), the skew-symmetric stiffness xi4 = -gamma1 P
//    (docs/design.md §3: F = -xi4 S q has power xi4 P, so this sign removes ellipticity).
//  - EnergyController: eqs. (28)-(29), sign corrected so that it restores energy.
//  - force_to_feedback_voltages: exact inverse of the linearised force map (eq. 35 as
//    corrected: F_x pairs with B = V_DC + v_yy).
//  - DualStageController: feedforward trim + feedback, with voltage limits.
#pragma once

#include <Eigen/Dense>
#include <cstddef>
#include <vector>

#include "gyro/model/electrostatics.hpp"
#include "gyro/model/plant.hpp"

namespace gyro {

struct QuadratureFeedback {
  double gamma1 = 0;  // N s / m^3: F = gamma1 P (y, -x)

  // Gain that makes the ellipticity b decay at `rate_per_s` for a pattern of amplitude a0
  // (averaged eq. 12: db/dt = -gamma1 a^2 b / (2 m)).
  static QuadratureFeedback for_decay_rate(double m_kg, double rate_per_s, double a0_m) {
    return {2.0 * m_kg * rate_per_s / (a0_m * a0_m)};
  }
  Eigen::Vector2d force(const State& u) const {
    const double P = u[0] * u[3] - u[1] * u[2];
    const double xi4 = -gamma1 * P;
    // F = -xi4 S q, S = [[0, 1], [-1, 0]]
    return {-xi4 * u[1], xi4 * u[0]};
  }
};

struct EnergyController {
  double omega_n = 0;    // rad/s, used in the energy of eq. (29)
  double E0 = 0;         // nominal energy per unit mass (m^2/s^2)
  double gain_per_s = 0; // gamma2 E0: the relative energy error is corrected at this rate

  // E0 for an oscillation of amplitude a at omega_n.
  static double energy_for_amplitude(double omega_n, double a_m) { return 0.5 * omega_n * omega_n * a_m * a_m; }
  double delta_E(const State& u) const {  // eq. (29)
    return E0 - 0.5 * (omega_n * omega_n * (u[0] * u[0] + u[1] * u[1]) + u[2] * u[2] + u[3] * u[3]);
  }
  // F = m gamma2 dE v.  The paper prints F = -gamma2 dE v, which with dE = E0 - E drains
  // a device that is below its energy; the sign here restores it.
  Eigen::Vector2d force(const State& u, double m_kg) const {
    return m_kg * gain_per_s * (delta_E(u) / E0) * Eigen::Vector2d(u[2], u[3]);
  }
};

// The runner's quadrature loop: eq. (13) on the angular momentum P averaged over one
// carrier period, with an integral term: xi4 = -gamma1 (P_avg + integral_rate int P_avg dt).
//  - The average: P of an elliptical orbit is constant, but the estimator's noise in P at
//    twice the carrier frequency, multiplied by the displacement, is a force across the
//    pattern in phase with the velocity, which turns the pattern: a random walk of the
//    angle, and with the loop's delay a drag proportional to the gain (the rotating
//    frame's P = -Omega r^2 has a 2 omega part).  The mean over exactly one period (a
//    boxcar with a fractional last weight) removes 2 omega and keeps the DC the loop needs.
//  - The integral: a proportional loop leaves b/a ~ dw sin 2(theta - alpha) / (2 rate)
//    for a frequency split dw, and that ellipticity makes the pattern drift at about
//    dw b/a (lock-in for the paper's 1 % at 1000 deg/s).  The integral supplies the
//    skew stiffness that cancels the split's quadrature, so b -> 0 up to the split's
//    change as the pattern turns.  The loop's damping is sqrt(rate / (4 integral_rate)).
// Configure time allocates the ring for the longest period (min_omega); reset() and
// update() are real-time safe.
struct QuadratureLoopConfig {
  double dt_s = 0;                  // sample period
  double min_omega_rad_per_s = 0;   // the lowest carrier reset() will be given (sizes the ring)
  double gamma1 = 0;                // proportional gain (QuadratureFeedback::for_decay_rate)
  double integral_rate_per_s = 0;   // 0: proportional only
  double integral_limit_m2_per_s = kInf;  // |integral| clamp (anti-windup)
};

class QuadratureLoop {
 public:
  QuadratureLoop() = default;
  // Throws std::invalid_argument on a bad configuration.
  explicit QuadratureLoop(const QuadratureLoopConfig& cfg);
  // Start over (empty average, integral 0) at the carrier omega (the trimmed device's
  // frequency).  False, and the average spans the whole ring, when omega is below
  // min_omega_rad_per_s or not finite.
  bool reset(double omega_rad_per_s);
  // The force (N) for this period from the state estimate; `P_offset` is added to the
  // measured P before the average (e.g. Omega r^2, to act on the inertial P).
  Eigen::Vector2d update(const State& u, double P_offset_m2_per_s = 0);
  double P_mean_m2_per_s() const { return P_mean_; }
  double integral_m2_per_s() const { return integral_; }
  double xi4_N_per_m() const { return xi4_; }
  double period_samples() const { return n_frac_; }  // samples in one carrier period

 private:
  QuadratureLoopConfig cfg_;
  std::vector<double> ring_;  // the last n_ + 1 values of P (capacity: the longest period)
  std::size_t size_ = 0, head_ = 0, filled_ = 0, n_ = 0;
  double n_frac_ = 0, tail_w_ = 0;  // one period = n_ samples + tail_w_ of the one before
  double P_mean_ = 0, integral_ = 0, xi4_ = 0;
};

enum class ControlStatus { Ok, Saturated, Singular };

// (v_x, v_y) producing force F at rest for the given feedforward voltages.  Singular when
// the bias is zero (the force is then quadratic, not linear, in the feedback voltage).
ControlStatus force_to_feedback_voltages(const ElectrodeGeometry& el, const DriveVoltages& ff,
                                         const Eigen::Vector2d& F_N, double& v_x, double& v_y);

struct DualStageConfig {
  ElectrodeGeometry el;
  DriveVoltages feedforward;  // V_DC, v_xx, v_yy, v_q (v_x, v_y ignored)
  bool feedback = true;       // quadrature feedback (extra forces apply regardless)
  QuadratureFeedback quadrature;
  double v_feedback_max_V = 2.0;  // |v_x|, |v_y| limit
};

class DualStageController {
 public:
  DualStageController() = default;
  explicit DualStageController(const DualStageConfig& cfg) : cfg_(cfg) {}
  void reset() { saturations_ = 0; }
  // One control step from the state estimate.  Real-time safe.  `extra_force_N` is added
  // to the quadrature force before the voltage map (e.g. an amplitude/energy loop).
  ControlStatus update(const State& estimate, DriveVoltages& out,
                       const Eigen::Vector2d& extra_force_N = Eigen::Vector2d::Zero());
  long saturations() const { return saturations_; }
  const DualStageConfig& config() const { return cfg_; }

 private:
  DualStageConfig cfg_;
  long saturations_ = 0;
};

}  // namespace gyro
