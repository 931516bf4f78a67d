// Orbital readout from the state (eqs. 3-4, 14): semi-axes a, b, pattern angle phi,
// orbital angle gamma, angular momentum P.  omega_eff must be the frequency the device
// actually oscillates at (with the bias: sqrt(k_tuned/m), not the mechanical wn), or phi
// from eq. (4) carries a twice-per-cycle ripple.  Pure, real-time safe.
#pragma once

#include <Eigen/Dense>
#include <cmath>
#include <cstddef>
#include <vector>

#include "gyro/model/plant.hpp"

namespace gyro {

struct Orbit {
  double a_m = 0;      // semi-major axis (>= 0)
  double b_m = 0;      // semi-minor axis, signed: > 0 for counter-clockwise travel
  double phi_rad = 0;  // pattern (line of oscillation) angle, in (-pi/2, pi/2]
  double gamma_rad = 0;  // orbital angle theta of eq. (3)
  double P_m2_per_s = 0;  // angular momentum per unit mass, P = x ydot - y xdot (eq. 14)
  double E = 0;           // omega^2 r^2 + v^2 = omega^2 (a^2 + b^2)
};

Orbit orbit(const State& u, double omega_eff_rad_per_s);

// The pattern of an orbit without ripple: the principal axis of
// M = q q^T + (v / w)(v / w)^T averaged over exactly one carrier period centred on a
// past sample, v the inertial velocity in the device frame (qdot + Omega J q).
// For a free isotropic oscillator at w, M = a^2 u u^T + b^2 n n^T is constant (u along
// the pattern, n across), so its axis is eq. (4)'s angle and its eigenvalues a^2, b^2.
// Where the orbit is not that (a frequency split, the electrodes' and the controller's
// stiffness, w off by a little, forces within the cycle), M carries a twice-per-cycle
// ripple, which the mean over one period nulls; eq. (4) on one state keeps it.  The
// inertial velocity keeps a pattern that turns in the device frame exact (with the
// device-frame velocity, or q q^T alone, the turn itself leaks into the mean).  The
// window is symmetric (whole samples, and the two edge samples weighted so that the span
// is one period), centred a fixed delay_samples() before the newest sample, so the angle
// refers to a known time while w changes.
// Configure time allocates the ring; update() is pure arithmetic, real-time safe.
class AveragedPattern {
 public:
  AveragedPattern() = default;
  // Periods up to 2 delay_samples samples of dt_s; throws std::invalid_argument.
  AveragedPattern(std::size_t delay_samples, double dt_s);
  void reset();
  // One sample: deflection, inertial velocity, and the carrier frequency (the period in
  // samples clamped to [1, 2 delay_samples]).
  void update(const Eigen::Vector2d& q_m, const Eigen::Vector2d& v_m_per_s, double omega_rad_per_s);
  // update() in two halves, for a caller that needs the angle less often than it has
  // samples (the front-end board: 100 samples a tick, one angle): push() stores one
  // sample, evaluate() forms the window about the centre at omega.
  void push(const Eigen::Vector2d& q_m, const Eigen::Vector2d& v_m_per_s, double omega_rad_per_s);
  void evaluate(double omega_rad_per_s);
  bool ready() const { return filled_ >= ring_.size(); }  // a whole window about the centre
  std::size_t delay_samples() const { return ring_.size() / 2; }
  double phi_rad() const { return phi_rad_; }  // in (-pi/2, pi/2], at the centre
  double a_m() const { return a_m_; }
  double b_m() const { return b_m_; }          // > 0 for counter-clockwise travel

 private:
  struct Sample {
    double xx = 0, yy = 0, xy = 0, P = 0;
  };
  double dt_ = 0;
  std::vector<Sample> ring_;  // 2 delay + 1 samples, oldest overwritten
  std::size_t head_ = 0, filled_ = 0;
  double phi_rad_ = 0, a_m_ = 0, b_m_ = 0;
};

// The read-out chain between the deflection and what the electronics report, in
// position-equivalent terms: a constant offset per channel, and the y pick-off's gain
// relative to x's with its axis turned by skew towards x:
//   x_m = x + offset_x,   y_m = gain_y (y cos skew + x sin skew) + offset_y.
// The identity by default.  What a bench's C/V stage and pick-off electrodes add to the
// mechanics (the discrepancy analysis names these as readout_offset and pickoff_mismatch).
// Pure, real-time safe.
struct ReadoutChain {
  double offset_x_m = 0, offset_y_m = 0;
  double gain_y = 1;     // y channel gain over x (> 0)
  double skew_rad = 0;   // the y pick-off's axis turned towards x
  bool identity() const { return offset_x_m == 0 && offset_y_m == 0 && gain_y == 1 && skew_rad == 0; }
  Eigen::Vector2d apply(const Eigen::Vector2d& q_m) const {
    if (identity()) return q_m;  // the default: no trigonometry at 200 kHz
    return {q_m.x() + offset_x_m,
            gain_y * (q_m.y() * std::cos(skew_rad) + q_m.x() * std::sin(skew_rad)) + offset_y_m};
  }
};

// Unwraps phi (defined mod pi) into a continuous angle across calls.
class PatternAngleTracker {
 public:
  double update(double phi_mod_pi);
  void reset(double phi0 = 0) { last_ = phi0; }
  double value() const { return last_; }

 private:
  double last_ = 0;
};

}  // namespace gyro
