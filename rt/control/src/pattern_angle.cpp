#include "gyro/control/pattern_angle.hpp"

#include <cmath>
#include <stdexcept>

namespace gyro {

PatternAngleOutput::PatternAngleOutput(const PatternAngleConfig& cfg) : cfg_(cfg) {
  if (!(cfg.bandwidth_Hz > 0 && std::isfinite(cfg.bandwidth_Hz)))
    throw std::invalid_argument("PatternAngleOutput: bandwidth_Hz must be finite and > 0");
  if (!(cfg.inner_rate_Hz >= 0 && std::isfinite(cfg.inner_rate_Hz)))
    throw std::invalid_argument("PatternAngleOutput: inner_rate_Hz must be finite and >= 0");
  if (!(cfg.min_pattern_m2 >= 0 && std::isfinite(cfg.min_pattern_m2)))
    throw std::invalid_argument("PatternAngleOutput: min_pattern_m2 must be finite and >= 0");
  if (!(cfg.start_pattern_m2 >= 0 && std::isfinite(cfg.start_pattern_m2)))
    throw std::invalid_argument("PatternAngleOutput: start_pattern_m2 must be finite and >= 0");
}

double PatternAngleOutput::delay_s(double omega) const {
  const double period_s = 2 * kPi / omega;
  if (!(cfg_.inner_rate_Hz > 0)) return period_s;
  return std::floor(period_s * cfg_.inner_rate_Hz) / cfg_.inner_rate_Hz;  // n whole inner samples
}

void PatternAngleOutput::reset() {
  started_ = have_rate_ = have_acc_ = false;
  w_ = acc_ = rate_rad_s_ = 0;
}

// The closed-form gains of the header for this dt (recomputed only when dt changes).
void PatternAngleOutput::set_gains(double dt) {
  if (dt == gain_dt_) return;
  const double p = std::exp(-2 * kPi * cfg_.bandwidth_Hz * dt), q = 1 - p;
  k0_ = 1 - p * p * p;
  k1_ = (3 * q * q - 1.5 * q * q * q) / dt;
  k2_ = q * q * q / (dt * dt);
  gain_dt_ = dt;
}

AngleStatus PatternAngleOutput::update(double R, double S, double omega, double dt) {
  if (!std::isfinite(R) || !std::isfinite(S) || !(omega > 0 && std::isfinite(omega)) ||
      (started_ && !(dt > 0 && std::isfinite(dt))))
    return AngleStatus::BadInput;
  const double pattern = std::hypot(R, S);
  const bool weak = !(pattern > cfg_.min_pattern_m2);
  if (!started_ && (weak || !(pattern >= cfg_.start_pattern_m2))) return AngleStatus::Weak;  // no reference yet
  const double z = 0.5 * std::atan2(S, R);  // mod pi
  AngleStatus st = AngleStatus::Ok;
  if (!started_) {
    th_ = z_ = z;  // the first branch of the unwrapping is the principal one
    st = AngleStatus::First;
  } else {
    // Predict over dt, then correct with the measurement unwrapped around the prediction.
    const double th_p = th_ + w_ * dt + 0.5 * acc_ * dt * dt, w_p = w_ + acc_ * dt;
    if (weak) {
      th_ = th_p;
      w_ = w_p;
      st = AngleStatus::Weak;
    } else {
      z_ = z + kPi * std::round((th_p - z) / kPi);
      if (!have_rate_) {
        // The second frame starts the rate; the reference had none to compensate its delay.
        w_ = (z_ - th_) / dt;
        th_ = z_;
        theta0_rad_ += w_ * delay0_s_;
        have_rate_ = true;
        have_acc_ = false;
      } else if (!have_acc_) {
        // The third starts the acceleration from the second difference.
        const double w = (z_ - th_) / dt;
        acc_ = (w - w_) / dt;
        w_ = w;
        th_ = z_;
        have_acc_ = true;
      } else {
        set_gains(dt);
        const double r = z_ - th_p;
        th_ = th_p + k0_ * r;
        w_ = w_p + k1_ * r;
        acc_ += k2_ * r;
      }
    }
  }
  // The values refer to the averages' delay before the frame's time.
  const double D = delay_s(omega);
  theta_rad_ = th_ + w_ * D + 0.5 * acc_ * D * D;
  rate_rad_s_ = -(w_ + acc_ * D);
  if (!started_) {
    theta0_rad_ = theta_rad_;
    delay0_s_ = D;
    started_ = true;
  }
  return st;
}

}  // namespace gyro
