// Latency statistics of a periodic loop (wake-up latency, turnaround), for gyro-rt and
// gyro-emulator.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace gyro::process {

// Any non-negative duration in us: min/avg/max exact, percentiles from a 1 us histogram
// up to 10 ms (beyond: the exact max).  Fixed size, no allocation: add() is real-time
// safe (a few comparisons and one increment), so the loop records every period.
class LatencyStats {
 public:
  void add(double us);  // negative and NaN count as 0
  std::uint64_t count() const { return n_; }
  double min_us() const { return n_ ? min_ : 0.0; }
  double max_us() const { return n_ ? max_ : 0.0; }
  double avg_us() const { return n_ ? sum_ / static_cast<double>(n_) : 0.0; }
  // p in [0, 100]: the upper edge of the bin holding the p-th percentile, clamped to
  // [min, max]; 0 with no samples.  Walks the histogram: not for the loop itself.
  double percentile_us(double p) const;
  void reset() { *this = LatencyStats{}; }

 private:
  static constexpr std::size_t kBins = 10000;
  std::array<std::uint32_t, kBins> bins_{};
  std::uint64_t overflow_ = 0, n_ = 0;
  double min_ = 0, max_ = 0, sum_ = 0;
};

}  // namespace gyro::process
