#include "gyro/model/readout.hpp"

#include <cmath>

namespace gyro {

Orbit orbit(const State& u, double w) {
  const double x = u[0], y = u[1], xd = u[2], yd = u[3];
  Orbit o;
  o.P_m2_per_s = x * yd - y * xd;
  o.E = w * w * (x * x + y * y) + xd * xd + yd * yd;
  // eq. (4)
  o.phi_rad = 0.5 * std::atan2(2.0 * (w * w * x * y + xd * yd),
                               w * w * (x * x - y * y) + (xd * xd - yd * yd));
  // a^2 + b^2 = E / w^2, a b = P / w.
  const double s = o.E / (w * w), p = o.P_m2_per_s / w;
  const double apb = std::sqrt(std::max(0.0, s + 2 * p));
  const double amb = std::sqrt(std::max(0.0, s - 2 * p));
  o.a_m = 0.5 * (apb + amb);
  o.b_m = 0.5 * (apb - amb);
  // In the frame of the pattern: x' = a cos(theta), xdot' = -w a sin(theta).
  const double c = std::cos(o.phi_rad), sn = std::sin(o.phi_rad);
  const double xp = c * x + sn * y, xdp = c * xd + sn * yd;
  o.gamma_rad = std::atan2(-xdp / w, xp);
  return o;
}

double PatternAngleTracker::update(double phi) {
  // eq. (4) gives phi mod pi: take the branch nearest the previous value (or the seed).
  last_ = phi + kPi * std::round((last_ - phi) / kPi);
  return last_;
}

}  // namespace gyro
