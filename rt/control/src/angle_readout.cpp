#include "gyro/control/angle_readout.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace gyro {

AngleReadout::AngleReadout(const AngleReadoutConfig& c) : dt_(c.dt_s), window_(c.window_periods) {
  auto bad = [](const char* f) { throw std::invalid_argument(std::string("angle read-out: ") + f); };
  if (!(c.dt_s > 0) || !std::isfinite(c.dt_s)) bad("dt_s must be > 0");
  if (c.window_periods < 1 || c.window_periods % 2 == 0 || c.window_periods > 10000000)
    bad("window_periods must be odd, in [1, 1e7]");
  ring_.assign(window_, Eigen::Vector4d::Zero());
  reset(0.0);
}

void AngleReadout::set_length(Boxcar& b, double L) const {
  const std::size_t c = window_ / 2;
  b.m = std::min(c, static_cast<std::size_t>(std::floor(0.5 * (std::max(L, 1.0) - 1))));
  b.edge_w = b.m < c ? std::clamp(0.5 * (L - static_cast<double>(2 * b.m + 1)), 0.0, 1.0) : 0.0;
  b.length = static_cast<double>(2 * b.m + 1) + 2 * b.edge_w;
  b.sum.setZero();
}

void AngleReadout::reset(double omega_ref, double phi0) {
  head_ = filled_ = 0;
  std::fill(ring_.begin(), ring_.end(), Eigen::Vector4d::Zero());
  mean_.setZero();
  dpsi_ = std::isfinite(omega_ref) && omega_ref > 0 ? std::fmod(omega_ref * dt_, 2 * kPi) : 0.0;
  psi_ = 0;
  phi_.reset(phi0);
  a_m_ = b_m_ = 0;
  // k and k + 1/2 periods, the longer one within the 2 c + 1 samples (edges at most c away).
  const double c = static_cast<double>(window_ / 2);
  const double period = dpsi_ > 0 ? 2 * kPi / dpsi_ : 0.0;
  const double k = period > 0 ? std::floor(2 * c / period - 0.5) : 0.0;
  if (k >= 1) {
    set_length(whole_, k * period);
    set_length(half_, (k + 0.5) * period);
  } else {  // not 1.5 periods in the window: one boxcar over all of it
    set_length(whole_, static_cast<double>(window_));
    set_length(half_, static_cast<double>(window_));
  }
}

const Eigen::Vector4d& AngleReadout::at(std::size_t back) const {
  const std::size_t newest = head_ == 0 ? window_ - 1 : head_ - 1;
  return ring_[(newest + window_ - back) % window_];
}

// The whole samples are centre - m .. centre + m, the centre c back: one enters at c - m
// back, one leaves at c + m + 1 back (zeros while the ring fills).
void AngleReadout::slide(Boxcar& b) {
  const std::size_t c = window_ / 2;
  b.sum += at(c - b.m);
  if (c + b.m + 1 < window_) b.sum -= at(c + b.m + 1);
  if (head_ == 0) {  // once a ring: the exact sum, so that rounding cannot build up
    b.sum.setZero();
    for (std::size_t j = c - b.m; j <= c + b.m; ++j) b.sum += at(j);
  }
}

Eigen::Vector4d AngleReadout::mean(const Boxcar& b) const {
  const std::size_t c = window_ / 2;
  Eigen::Vector4d s = b.sum;
  if (b.edge_w > 0) s += b.edge_w * (at(c - b.m - 1) + at(c + b.m + 1));
  return s / b.length;
}

AngleReadoutStatus AngleReadout::update(const Eigen::Vector2d& q) {
  if (!q.allFinite() || window_ == 0) return AngleReadoutStatus::Rejected;
  const double c2 = 2 * std::cos(psi_), s2 = 2 * std::sin(psi_);
  psi_ += dpsi_;
  if (psi_ >= 2 * kPi) psi_ -= 2 * kPi;
  ring_[head_] = Eigen::Vector4d(q.x() * c2, q.x() * s2, q.y() * c2, q.y() * s2);
  head_ = head_ + 1 == window_ ? 0 : head_ + 1;
  if (filled_ < window_) ++filled_;
  slide(whole_);
  slide(half_);
  mean_ = 0.5 * (mean(whole_) + mean(half_));
  derive();
  return AngleReadoutStatus::Ok;
}

// The angle, unwrapped every sample (it moves far less than pi/2 a sample), and the orbit:
// E = Cx^2+Sx^2+Cy^2+Sy^2 = a^2 + b^2 and Q = 2 (Cx Sy - Cy Sx) = 2 a b.
void AngleReadout::derive() {
  const double Cx = mean_[0], Sx = mean_[1], Cy = mean_[2], Sy = mean_[3];
  const double R = Cx * Cx + Sx * Sx - Cy * Cy - Sy * Sy, S = 2 * (Cx * Cy + Sx * Sy);
  if (R != 0 || S != 0) phi_.update(0.5 * std::atan2(S, R));
  const double E = Cx * Cx + Sx * Sx + Cy * Cy + Sy * Sy, Q = 2 * (Cx * Sy - Cy * Sx);
  const double apb = std::sqrt(std::max(0.0, E + Q)), amb = std::sqrt(std::max(0.0, E - Q));
  a_m_ = 0.5 * (apb + amb);
  b_m_ = 0.5 * (apb - amb);
}

}  // namespace gyro
