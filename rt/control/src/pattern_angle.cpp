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
  if (cfg.reference_frames < 0) throw std::invalid_argument("PatternAngleOutput: reference_frames must be >= 0");
}

double PatternAngleOutput::delay_s(double omega) const {
  const double period_s = 2 * kPi / omega;
  if (!(cfg_.inner_rate_Hz > 0)) return period_s;
  return std::floor(period_s * cfg_.inner_rate_Hz) / cfg_.inner_rate_Hz;  // n whole inner samples
}

void PatternAngleOutput::reset() {
  tracking_ = started_ = have_rate_ = false;
  frames_ = 0;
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
      (tracking_ && !(dt > 0 && std::isfinite(dt))))
    return AngleStatus::BadInput;
  const double pattern = std::hypot(R, S);
  const bool weak = !(pattern > cfg_.min_pattern_m2);
  if (!tracking_ && (weak || !(pattern >= cfg_.start_pattern_m2))) return AngleStatus::Weak;  // nothing to track yet
  const double z = 0.5 * std::atan2(S, R);  // mod pi
  AngleStatus st = AngleStatus::Ok;
  if (!tracking_) {
    th_ = z_ = z;  // the first branch of the unwrapping is the principal one
    tracking_ = true;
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
        if (started_) theta0_rad_ += w_ * delay0_s_;  // a reference on the first frame
        have_rate_ = true;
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
  // The reference: the reference_frames-th frame tracked (the first: 0).
  if (!started_ && frames_++ == cfg_.reference_frames) {
    theta0_rad_ = theta_rad_;
    delay0_s_ = D;
    started_ = true;
    st = AngleStatus::First;
  } else if (!started_ && st == AngleStatus::Ok) {
    st = AngleStatus::Settling;
  }
  return st;
}

}  // namespace gyro
