#include "gyro/frontend/period_average.hpp"

#include <cmath>
#include <stdexcept>

#include "gyro/model/device.hpp"

namespace gyro::fe {

PeriodAverage::PeriodAverage(std::size_t max_taps) {
  if (max_taps < 3) throw std::invalid_argument("PeriodAverage: max_taps must be >= 3");
  ring_.assign(max_taps, Vec4::Zero());
}

const PeriodAverage::Vec4& PeriodAverage::at(std::size_t k) const {
  const std::size_t cap = ring_.size();
  return ring_[(head_ + cap - k) % cap];
}

void PeriodAverage::recompute_middle() {
  middle_.setZero();
  for (std::size_t k = 1; k < n_; ++k) middle_ += at(k);
}

bool PeriodAverage::set_window(double f_ref_Hz, double fs_Hz) {
  if (!(f_ref_Hz > 0) || !(fs_Hz > 0) || !std::isfinite(f_ref_Hz) || !std::isfinite(fs_Hz)) return false;
  const double N = fs_Hz / f_ref_Hz;
  const double nf = std::floor(N);
  if (!(nf >= 4) || nf + 1 > static_cast<double>(ring_.size())) return false;
  const auto n = static_cast<std::size_t>(nf);
  const double phi = 4.0 * kPi / N;  // 2 f_ref in radians a sample
  const double den = 2.0 * std::sin(0.5 * phi) * std::cos(0.5 * static_cast<double>(n) * phi);
  double c = -std::sin(0.5 * static_cast<double>(n - 1) * phi) / den;
  // For N >= 4, c lies in [1/2, 1] (checked on a fine grid up to N = 300); the clamp only
  // guards against rounding at the ends.
  if (!std::isfinite(c)) c = 1.0;
  c = std::min(1.0, std::max(0.5, c));
  n_ = n;
  c_ = c;
  inv_w_ = 1.0 / (2.0 * c + static_cast<double>(n - 1));
  recompute_middle();
  return true;
}

PeriodAverage::Vec4 PeriodAverage::push(const Vec4& s) {
  // The newest sample moves into the middle, the middle's oldest becomes the window's end.
  middle_ += at(0) - at(n_ - 1);
  head_ = (head_ + 1) % ring_.size();
  ring_[head_] = s;
  return (c_ * (s + at(n_)) + middle_) * inv_w_;
}

void PeriodAverage::reset() {
  for (auto& v : ring_) v.setZero();
  middle_.setZero();
}

}  // namespace gyro::fe
