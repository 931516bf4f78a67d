// Input rotation-rate profile Omega(t) about the sense axis: a sum of terms (constant,
// steps with a finite rise, ramps, sines).  Pure value type; Omega, dOmega/dt and the
// ideal pattern angle -int Omega dt are all closed-form.
#pragma once

#include <string>
#include <utility>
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
  // 1000 deg/s plus 200 deg/s sin(2 pi 10 Hz t): the realistic profile of the accuracy
  // runs (`gyro-hil accuracy`), slow enough that a frequency split's drag on the pattern
  // does not average out over a run.
  static RotationProfile realistic();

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

// A rotation profile that may be replaced during a run (the emulators' SetRotationProfile):
// the angle int Omega dt stays continuous across the changes.  Value type.
class RotationHistory {
 public:
  explicit RotationHistory(RotationProfile rot = {}) : rot_(std::move(rot)) {}
  const RotationProfile& profile() const { return rot_; }
  // From device time t_s on, the rate follows `rot`.  Returns the step in the rate at t_s
  // (rad/s), for keep_inertial_velocity (motion.hpp).
  double change(RotationProfile rot, double t_s) {
    const double dW = rot.rate(t_s) - rot_.rate(t_s);
    offset_rad_ += rot_.integral(t_s) - rot.integral(t_s);
    rot_ = std::move(rot);
    return dW;
  }
  double integral(double t_s) const { return offset_rad_ + rot_.integral(t_s); }
  double ideal_angle(double t_s) const { return -integral(t_s); }  // eq. (8) over the run

 private:
  RotationProfile rot_;
  double offset_rad_ = 0;  // the integral of earlier profiles, minus the current one's
};

}  // namespace gyro
