#include "gyro/process/latency_stats.hpp"

#include <algorithm>
#include <cmath>

namespace gyro::process {

void LatencyStats::add(double us) {
  if (!(us >= 0)) us = 0;  // also NaN
  if (n_ == 0 || us < min_) min_ = us;
  if (n_ == 0 || us > max_) max_ = us;
  sum_ += us;
  ++n_;
  const double b = std::floor(us);
  if (b < static_cast<double>(kBins)) ++bins_[static_cast<std::size_t>(b)];
  else ++overflow_;
}

double LatencyStats::percentile_us(double p) const {
  if (n_ == 0) return 0;
  p = std::clamp(p, 0.0, 100.0);
  const auto want = std::max<std::uint64_t>(
      1, static_cast<std::uint64_t>(std::ceil(p / 100.0 * static_cast<double>(n_))));
  std::uint64_t cum = 0;
  for (std::size_t i = 0; i < kBins; ++i) {
    cum += bins_[i];
    if (cum >= want) return std::clamp(static_cast<double>(i + 1), min_, max_);
  }
  return max_;
}

}  // namespace gyro::process
