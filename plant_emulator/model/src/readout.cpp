#include "gyro/model/readout.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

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

AveragedPattern::AveragedPattern(std::size_t delay, double dt) : dt_(dt) {
  if (delay == 0 || delay > 1000000) throw std::invalid_argument("AveragedPattern: delay_samples must be in [1, 1e6]");
  if (!(dt > 0) || !std::isfinite(dt)) throw std::invalid_argument("AveragedPattern: dt_s must be > 0");
  ring_.assign(2 * delay + 1, Sample{});
}

void AveragedPattern::reset() {
  std::fill(ring_.begin(), ring_.end(), Sample{});
  head_ = filled_ = 0;
  phi_rad_ = a_m_ = b_m_ = 0;
}

void AveragedPattern::update(const Eigen::Vector2d& q, const Eigen::Vector2d& v, double w) {
  push(q, v, w);
  evaluate(w);
}

void AveragedPattern::push(const Eigen::Vector2d& q, const Eigen::Vector2d& v, double w) {
  if (ring_.empty()) return;
  const bool ok = w > 0 && std::isfinite(w);
  const Eigen::Vector2d r = ok ? Eigen::Vector2d(v / w) : Eigen::Vector2d::Zero();
  ring_[head_] = {q.x() * q.x() + r.x() * r.x(), q.y() * q.y() + r.y() * r.y(), q.x() * q.y() + r.x() * r.y(),
                  q.x() * v.y() - q.y() * v.x()};
  head_ = head_ + 1 == ring_.size() ? 0 : head_ + 1;
  if (filled_ < ring_.size()) ++filled_;
}

void AveragedPattern::evaluate(double w) {
  if (ring_.empty() || filled_ == 0) return;
  const bool ok = w > 0 && std::isfinite(w);
  const std::size_t n = ring_.size(), c = n / 2;
  const std::size_t newest = head_ == 0 ? n - 1 : head_ - 1;
  // Whole samples |j| <= m about the centre, the two at m + 1 weighted e: 2m + 1 + 2e = L.
  const double L = std::clamp(ok ? 2 * kPi / (w * dt_) : 1.0, 1.0, static_cast<double>(2 * c));
  const auto m = static_cast<std::size_t>(std::floor(0.5 * (L - 1)));
  const double e = 0.5 * (L - static_cast<double>(2 * m + 1));
  const std::size_t centre = (newest + n - c) % n;
  Sample s;
  auto add = [&](std::size_t j, double wt) {
    const Sample& x = ring_[(centre + j) % n];
    s.xx += wt * x.xx, s.yy += wt * x.yy, s.xy += wt * x.xy, s.P += wt * x.P;
  };
  add(0, 1.0);
  for (std::size_t j = 1; j <= m + 1 && j <= c; ++j) {
    const double wt = j <= m ? 1.0 : e;
    add(j, wt);
    add(n - j, wt);
  }
  phi_rad_ = 0.5 * std::atan2(2 * s.xy, s.xx - s.yy);
  const double mean = 0.5 * (s.xx + s.yy), dev = std::hypot(0.5 * (s.xx - s.yy), s.xy);
  a_m_ = std::sqrt(std::max(0.0, (mean + dev) / L));  // eigenvalues of the mean: a^2, b^2
  b_m_ = std::sqrt(std::max(0.0, (mean - dev) / L));
  if (s.P < 0) b_m_ = -b_m_;
}

double PatternAngleTracker::update(double phi) {
  // eq. (4) gives phi mod pi: take the branch nearest the previous value (or the seed).
  last_ = phi + kPi * std::round((last_ - phi) / kPi);
  return last_;
}

}  // namespace gyro
