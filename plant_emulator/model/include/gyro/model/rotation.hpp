// Input rotation-rate profile Omega(t) about the sense axis: a sum of terms (constant,
// steps with a finite rise, ramps, sines).  Pure value type; Omega, dOmega/dt and the
// ideal pattern angle -int Omega dt are all closed-form.
#pragma once

#include <string>
#include <vector>

namespace gyro {

struct RotationTerm {
  enum class Kind { Constant, Step, Ramp, Sine };
  Kind kind = Kind::Constant;
  // Constant: a = rate (rad/s).
  // Step:     a = rate change, t0 = time, rise = rise time (linear, > 0).
  // Ramp:     a = slope (rad/s^2) between t0 and t1, constant afterwards.
  // Sine:     a = amplitude (rad/s), f = frequency (Hz), phase (rad): a sin(2 pi f t + phase).
  double a = 0, t0 = 0, t1 = 0, rise = 50e-6, f = 0, phase = 0;
};

class RotationProfile {
 public:
  RotationProfile() = default;
  static RotationProfile constant(double rate_rad_per_s);

  RotationProfile& add(const RotationTerm& term);  // throws on invalid term
  const std::vector<RotationTerm>& terms() const { return terms_; }
  // Constant terms only (or none): the rate never changes and dOmega/dt = 0.
  bool is_constant() const;

  double rate(double t_s) const;            // Omega (rad/s)
  double rate_dot(double t_s) const;        // dOmega/dt (rad/s^2)
  double integral(double t_s) const;        // int_0^t Omega dt (rad)
  double ideal_angle(double t_s) const { return -integral(t_s); }  // eq. (8)

 private:
  std::vector<RotationTerm> terms_;
};

}  // namespace gyro
