// State estimate (x, y, xdot, ydot) from sampled deflections: a steady-state Kalman filter
// on the nominal isotropic oscillator at the operating frequency, with the applied force
// as a known input.  The gain is solved once at configure time (discrete Riccati
// iteration); update() is real-time safe: fixed-size arithmetic, no allocation, no
// exceptions, a status out.  PX4-style: explicit dt at configure, reset().
#pragma once

#include <Eigen/Dense>

#include "gyro/model/plant.hpp"

namespace gyro {

struct EstimatorConfig {
  double omega_rad_per_s = 0;   // operating frequency (with the bias: sqrt(k_tuned/m))
  double dt_s = 0;              // sample period
  double m_kg = 4.10e-10;       // for the force input
  double noise_m = 1e-9;        // sensor noise (rms per axis)
  double accel_noise_m_per_s2 = 1e-3;  // process noise: unmodelled force / m (rms per step)
};

enum class EstimatorStatus { Ok, Rejected };

class StateEstimator {
 public:
  StateEstimator() = default;
  // Throws std::invalid_argument on a bad configuration (configure time, not real time).
  explicit StateEstimator(const EstimatorConfig& cfg);

  void reset(const State& u0 = State::Zero()) { u_ = u0; }
  // One sample: predict over dt with the force held since the last sample, then correct
  // with the measured deflection.  Non-finite samples are rejected (prediction only).
  EstimatorStatus update(const Eigen::Vector2d& q_meas_m, const Eigen::Vector2d& F_applied_N);
  const State& state() const { return u_; }
  // The free prediction half a period ahead: the state at the centre of the coming
  // zero-order hold, which is where a force computed now acts on average.  A force law
  // evaluated on state() instead acts dt/2 late, omega dt/2 of phase (6.8 deg at 7.5 kHz
  // and 200 kHz): a skew stiffness applied that late has a part in phase with the
  // velocity, across the pattern, which turns it (docs/design.md §3).  Real-time safe.
  State mid_hold() const;
  // Steady-state gain per axis: (position, velocity) correction per metre of innovation.
  const Eigen::Vector2d& gain() const { return L_; }

 private:
  EstimatorConfig cfg_;
  Eigen::Matrix2d Phi_ = Eigen::Matrix2d::Identity();  // per-axis transition
  Eigen::Matrix2d Phi_half_ = Eigen::Matrix2d::Identity();  // ... over dt / 2
  Eigen::Vector2d Gam_ = Eigen::Vector2d::Zero();       // per-axis force input (per unit F/m)
  Eigen::Vector2d L_ = Eigen::Vector2d::Zero();
  State u_ = State::Zero();
};

}  // namespace gyro
