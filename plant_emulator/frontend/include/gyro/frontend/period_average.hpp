// The low-pass of the front end's demodulator: a moving average over one period of the
// reference, with the twice-reference ripple nulled exactly even when the period is not a
// whole number of inner samples.
//
// For a period of N = fs / f_ref samples (not an integer in general), the window has
// n + 1 taps, n = floor(N): weight c on the newest and the oldest sample and 1 on the
// n - 1 between.  c is the one value that puts a zero of the window's response exactly at
// 2 f_ref:  c = -sin((n-1) phi/2) / (2 sin(phi/2) cos(n phi/2)),  phi = 4 pi f_ref / fs.
// It runs from 1/2 (N = n: the trapezoid over one period) to 1 (N -> n + 1: the plain
// boxcar of n + 1 samples), continuously.  The output is normalised by the sum of the
// weights, so the DC gain is exactly 1.  The window is symmetric: its delay is exactly
// n/2 samples (within half a sample of half the period) at every frequency.
// A plain boxcar with a fractional last weight instead leaves up to 0.4 % of the ripple
// at 20.4 samples a period.
#pragma once

#include <Eigen/Dense>
#include <cstddef>
#include <vector>

namespace gyro::fe {

class PeriodAverage {
 public:
  using Vec4 = Eigen::Vector4d;
  // max_taps: the longest window set_window() may ask for (n + 1).  Allocates once.
  explicit PeriodAverage(std::size_t max_taps);

  // The window for a reference at f_ref_Hz, sampled at fs_Hz.  False (window unchanged)
  // when the period is below 4 samples or needs more than max_taps taps.  Real-time safe: O(n),
  // the running sum is recomputed from the stored samples (so that rounding does not
  // accumulate); call it once a tick, not per sample.
  bool set_window(double f_ref_Hz, double fs_Hz);
  // One new sample in, the window's output out.  Real-time safe, O(1).
  Vec4 push(const Vec4& s);
  void reset();  // all stored samples to 0

  std::size_t n() const { return n_; }       // taps - 1
  double end_weight() const { return c_; }   // c
  double delay_samples() const { return 0.5 * static_cast<double>(n_); }

 private:
  const Vec4& at(std::size_t k) const;  // k samples before the newest
  void recompute_middle();

  std::vector<Vec4> ring_;
  std::size_t head_ = 0;  // index of the newest sample
  std::size_t n_ = 2;
  double c_ = 0.5, inv_w_ = 1.0;
  Vec4 middle_ = Vec4::Zero();  // sum of the samples 1 .. n-1 before the newest
};

}  // namespace gyro::fe
