// Orbital readout from the state (eqs. 3-4, 14): semi-axes a, b, pattern angle phi,
// orbital angle gamma, angular momentum P.  omega_eff must be the frequency the device
// actually oscillates at (with the bias: sqrt(k_tuned/m), not the mechanical wn), or phi
// from eq. (4) carries a twice-per-cycle ripple.  Pure, real-time safe.
#pragma once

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
