#include "gyro/control/pattern_angle.hpp"

#include <cmath>
#include <stdexcept>

namespace gyro {

PatternAngleOutput::PatternAngleOutput(const PatternAngleConfig& cfg) : cfg_(cfg) {
  if (!(cfg.rate_tau_s > 0 && std::isfinite(cfg.rate_tau_s)))
    throw std::invalid_argument("PatternAngleOutput: rate_tau_s must be finite and > 0");
  if (!(cfg.inner_rate_Hz >= 0 && std::isfinite(cfg.inner_rate_Hz)))
    throw std::invalid_argument("PatternAngleOutput: inner_rate_Hz must be finite and >= 0");
  if (!(cfg.min_pattern_m2 >= 0 && std::isfinite(cfg.min_pattern_m2)))
    throw std::invalid_argument("PatternAngleOutput: min_pattern_m2 must be finite and >= 0");
}

double PatternAngleOutput::delay_s(double omega) const {
  const double period_s = 2 * kPi / omega;
  if (!(cfg_.inner_rate_Hz > 0)) return period_s;
  return std::floor(period_s * cfg_.inner_rate_Hz) / cfg_.inner_rate_Hz;  // n whole inner samples
}

void PatternAngleOutput::reset() {
  started_ = have_rate_ = false;
  theta_dot_ = 0;
}

AngleStatus PatternAngleOutput::update(double R, double S, double omega, double dt) {
  if (!std::isfinite(R) || !std::isfinite(S) || !(omega > 0 && std::isfinite(omega)) ||
      (started_ && !(dt > 0 && std::isfinite(dt))))
    return AngleStatus::BadInput;
  const bool weak = !(std::hypot(R, S) > cfg_.min_pattern_m2);
  if (!started_ && weak) return AngleStatus::Weak;  // no reference yet
  AngleStatus st = AngleStatus::Ok;
  if (!started_) {
    // The first branch of the unwrapping is the principal one.
    meas_.reset(0.5 * std::atan2(S, R));
    st = AngleStatus::First;
  } else {
    const double before = meas_.value();
    if (weak) {
      meas_.reset(before + theta_dot_ * dt);  // carried on with the last rate
      st = AngleStatus::Weak;
    } else {
      meas_.update(0.5 * std::atan2(S, R));
      const double d = (meas_.value() - before) / dt;
      // First-order low-pass, exact for a held input over dt (stable for any dt).
      if (have_rate_) {
        theta_dot_ += (1.0 - std::exp(-dt / cfg_.rate_tau_s)) * (d - theta_dot_);
      } else {
        // The reference frame had no rate to compensate its delay with: give it this one.
        theta_dot_ = d;
        theta0_rad_ += theta_dot_ * delay0_s_;
        have_rate_ = true;
      }
    }
  }
  // The values refer to the averages' delay before the frame's time.
  theta_rad_ = meas_.value() + theta_dot_ * delay_s(omega);
  if (!started_) {
    theta0_rad_ = theta_rad_;
    delay0_s_ = delay_s(omega);
    started_ = true;
  }
  return st;
}

}  // namespace gyro
