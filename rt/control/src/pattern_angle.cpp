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
  if (cfg.tick_samples < 0) throw std::invalid_argument("PatternAngleOutput: tick_samples must be >= 0");
  if (cfg.reference_fit_frames < 0 || cfg.reference_fit_frames > kMaxFit ||
      (cfg.reference_fit_frames > 0 && cfg.reference_frames < cfg.reference_fit_frames))
    throw std::invalid_argument("PatternAngleOutput: reference_fit_frames must be in 0..64 and <= reference_frames");
}

double PatternAngleOutput::delay_s(double omega) const {
  const double period_s = 2 * kPi / omega;
  if (!(cfg_.inner_rate_Hz > 0)) return period_s;
  // n whole inner samples, and half the tick's mean (K - 1 samples) on top.
  const double tick = cfg_.tick_samples > 0 ? 0.5 * (cfg_.tick_samples - 1) : 0.0;
  return (std::floor(period_s * cfg_.inner_rate_Hz) + tick) / cfg_.inner_rate_Hz;
}

void PatternAngleOutput::reset() {
  tracking_ = started_ = have_rate_ = false;
  frames_ = 0;
  w_ = acc_ = rate_rad_s_ = age_s_ = 0;
  t_s_ = t_ref_s_ = 0;
  fit_n_ = fit_head_ = 0;
  after_ref_ = -1;
  refined_ = false;
}

// The reference's refinement (PatternAngleConfig::reference_fit_frames).  Real-time safe:
// fixed arrays, O(H) once.  measured: this frame carried a measurement z_.
void PatternAngleOutput::refine_reference(bool measured, double D_s) {
  const int H = cfg_.reference_fit_frames, N = 2 * H + 1;
  if (H == 0 || refined_) return;
  if (!measured) {  // a gap: no fit around this reference
    refined_ = started_;
    fit_n_ = 0;
    return;
  }
  fit_t_[fit_head_] = t_s_ - D_s;
  fit_z_[fit_head_] = z_;
  fit_head_ = (fit_head_ + 1) % N;
  fit_n_ = std::min(fit_n_ + 1, N);
  if (!started_ || ++after_ref_ < H) return;
  refined_ = true;
  if (fit_n_ < N) return;
  // Least squares z = c0 + c1 u + c2 u^2, u = t - t_ref (s); the normal equations by Cramer.
  double s[5] = {0, 0, 0, 0, 0}, b[3] = {0, 0, 0};
  const double z0 = fit_z_[(fit_head_ + H) % N];  // the reference frame's: conditioning
  for (int k = 0; k < N; ++k) {
    const double u = fit_t_[k] - t_ref_s_, z = fit_z_[k] - z0;
    double p = 1;
    for (int j = 0; j < 5; ++j, p *= u) {
      s[j] += p;
      if (j < 3) b[j] += p * z;
    }
  }
  auto det3 = [](double a, double b_, double c, double d, double e, double f, double g, double h, double i) {
    return a * (e * i - f * h) - b_ * (d * i - f * g) + c * (d * h - e * g);
  };
  const double det = det3(s[0], s[1], s[2], s[1], s[2], s[3], s[2], s[3], s[4]);
  if (!(std::abs(det) > 0)) return;
  const double c0 = det3(b[0], s[1], s[2], b[1], s[2], s[3], b[2], s[3], s[4]) / det;
  if (cfg_.predict) {
    if (std::isfinite(c0)) theta0_rad_ = z0 + c0;
    return;
  }
  // Stamped: the fit at the reference's own instant, its delay before the frame's time.
  const double c1 = det3(s[0], b[0], s[2], s[1], b[1], s[3], s[2], b[2], s[4]) / det;
  const double c2 = det3(s[0], s[1], b[0], s[1], s[2], b[1], s[2], s[3], b[2]) / det;
  const double u = -delay0_s_, v = c0 + c1 * u + c2 * u * u;
  if (std::isfinite(v)) theta0_rad_ = z0 + v;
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
        if (started_ && cfg_.predict) theta0_rad_ += w_ * delay0_s_;  // a reference on the first frame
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
  if (tracking_ && dt > 0 && frames_ > 0) t_s_ += dt;
  const double D = delay_s(omega);
  if (cfg_.predict) {
    theta_rad_ = th_ + w_ * D + 0.5 * acc_ * D * D;
    rate_rad_s_ = -(w_ + acc_ * D);
    age_s_ = 0;
  } else {
    theta_rad_ = th_;
    rate_rad_s_ = -w_;
    age_s_ = D;
  }
  // The reference: the reference_frames-th frame tracked (the first: 0).
  if (!started_ && frames_++ == cfg_.reference_frames) {
    theta0_rad_ = theta_rad_;
    delay0_s_ = D;
    t_ref_s_ = t_s_;
    started_ = true;
    st = AngleStatus::First;
  } else if (!started_ && st == AngleStatus::Ok) {
    st = AngleStatus::Settling;
  }
  refine_reference(!weak, D);
  return st;
}

}  // namespace gyro
