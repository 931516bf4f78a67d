// The runner's angle read-out: the pattern angle from the measured deflections by
// demodulation (docs/frontend.md §3's averaged variables) over a window of samples, not
// from one instant of the state estimate.
//
// Why: eq. (4) on one estimated state carries the estimator's noise whole.  At 1 nm of
// read-out noise on a 0.1 um pattern the Kalman filter that the feedback needs (it must
// follow the pattern without a model of the rotation) has a velocity error of a few
// percent, which is a few degrees of angle from sample to sample.  Averaging over the
// window divides the noise by about sqrt(window / 2).
//
// x and y are demodulated against a reference phase psi = omega_ref t:
// Cx = <2 x cos psi>, Sx = <2 x sin psi>, Cy, Sy likewise, <.> a mean over the window.
// The angle 1/2 atan2(2 (Cx Cy + Sx Sy), Cx^2 + Sx^2 - Cy^2 - Sy^2) is exact for a fixed
// line pattern whatever the reference's frequency error and whatever window (the same
// linear filter acts on x and y).  What leaks in are the products' 2 omega terms:
//  - their level, a twice-per-cycle ripple from any window that is not a multiple of half
//    a carrier period (0.3 deg at 300 rad/s over 1 ms of 7.6 periods);
//  - their slope on a turning pattern: for a boxcar of k or k + 1/2 periods the ripple is
//    (dphi/dt) / (2 omega) sin 2 psi, 0.18 deg at 300 rad/s whatever k, of opposite signs
//    for the two.
// So the mean is the average of two centred boxcars, of k and of k + 1/2 carrier periods
// (whole samples, and two edge samples weighted for the fraction left): both levels and
// both slopes cancel.  The window is centred: the estimate refers to delay_periods()
// before the newest sample, and the runner stamps its AngleOutput frames with that device
// time rather than extrapolate (which would double the noise and need a rate estimate).
//
// Configure time allocates the window; reset() and update() are real-time safe: no
// allocation, no exceptions, a status out.
#pragma once

#include <Eigen/Dense>
#include <cstddef>
#include <vector>

#include "gyro/model/readout.hpp"

namespace gyro {

struct AngleReadoutConfig {
  double dt_s = 0;              // sample period
  // Samples the window may span; odd, so that its centre is a sample.  The longer boxcar
  // is the largest k + 1/2 carrier periods that fits (all of it, if not 1.5 periods fit).
  std::size_t window_periods = 401;
};

enum class AngleReadoutStatus { Ok, Rejected };

class AngleReadout {
 public:
  AngleReadout() = default;
  // Throws std::invalid_argument on a bad configuration (configure time).
  explicit AngleReadout(const AngleReadoutConfig& cfg);

  // Empty the window and start the reference at phase 0 with frequency omega_ref (the
  // trimmed device's, sqrt(k_tuned / m)), which also sets the boxcars' lengths; the
  // unwrapped angle starts on the branch nearest phi0.  Real-time safe.
  void reset(double omega_ref_rad_per_s, double phi0_rad = 0);
  // One sample of the deflection (m).  A non-finite sample is rejected and the window
  // does not move.  Real-time safe.
  AngleReadoutStatus update(const Eigen::Vector2d& q_m);

  bool ready() const { return filled_ >= window_; }  // the window is full: phi is valid
  std::size_t delay_periods() const { return window_ / 2; }  // from the newest sample
  double phi_rad() const { return phi_.value(); }  // unwrapped, at the window's centre
  double a_m() const { return a_m_; }   // semi-major axis over the window
  double b_m() const { return b_m_; }   // semi-minor, > 0 counter-clockwise
  // The averaged variables of docs/frontend.md §3 over the window (m).
  const Eigen::Vector4d& demodulated() const { return mean_; }  // Cx, Sx, Cy, Sy

 private:
  // A centred boxcar: whole samples |j| <= m about the centre, the two at m + 1 weighted
  // edge_w; its length 2 m + 1 + 2 edge_w samples.
  struct Boxcar {
    std::size_t m = 0;
    double edge_w = 0, length = 1;
    Eigen::Vector4d sum = Eigen::Vector4d::Zero();  // of the whole samples
  };
  void set_length(Boxcar& b, double length) const;
  void slide(Boxcar& b);
  Eigen::Vector4d mean(const Boxcar& b) const;
  void derive();
  const Eigen::Vector4d& at(std::size_t back) const;  // the product `back` samples before the newest

  double dt_ = 0;
  std::size_t window_ = 0;
  std::vector<Eigen::Vector4d> ring_;  // the window's products, oldest overwritten
  std::size_t head_ = 0, filled_ = 0;
  Boxcar whole_, half_;                // k and k + 1/2 carrier periods
  Eigen::Vector4d mean_ = Eigen::Vector4d::Zero();
  double dpsi_ = 0, psi_ = 0;  // reference phase step and phase, in [0, 2 pi)
  PatternAngleTracker phi_;
  double a_m_ = 0, b_m_ = 0;
};

}  // namespace gyro
