// The runner's angle and rate output in front-end mode (docs/frontend.md §3, §8): from each
// telemetry frame's averaged variables R and S, the pattern angle theta = 1/2 atan2(S, R),
// unwrapped across ticks (it is defined mod pi), delay-compensated, and a rate estimate.
//
// Delay.  The averaged variables are low-passed by two moving averages in cascade, each
// over one reference period, so they refer to the frame's device time minus n inner
// samples, n = floor(f_inner / f_ref), f_ref = omega / 2 pi from the same frame (one
// carrier period within one inner sample, docs/frontend.md §3).  The output angle is the
// measured one moved forward by that delay with the rate estimate: theta(t) =
// theta_meas + theta_dot delay.  The angle itself is not filtered, so it does not lag;
// only the small compensation uses the filtered rate (its lag of ~rate_tau_s costs
// |theta_ddot| rate_tau_s delay, 4e-4 deg for a 10 Hz, 200 deg/s sine).
//
// Rate.  rate_rad_s estimates the rotation rate Omega = -theta_dot (angular gain 1): the
// tick-to-tick difference of the measured angle through a first-order low-pass of time
// constant rate_tau_s.  Its first value is the first difference itself (no start-up
// transient).  It refers to about rate_tau_s + dt/2 + the delay before the frame's time.
//
// Pure and real-time safe: explicit dt, no allocation, no exceptions, a status out.
#pragma once

#include <cstdint>

#include "gyro/model/readout.hpp"

namespace gyro {

struct PatternAngleConfig {
  double rate_tau_s = 1e-3;      // low-pass of the rate estimate (> 0)
  // The front end's inner rate, for the averages' delay n / f_inner (0: the delay is one
  // reference period, 2 pi / omega, exactly).
  double inner_rate_Hz = 0;
  // A pattern with sqrt(R^2 + S^2) = a^2 - q^2 below this has no usable angle: the angle
  // is carried on with the rate estimate instead (status Weak).
  double min_pattern_m2 = 0;
};

enum class AngleStatus : std::uint8_t {
  Ok,
  First,     // the first frame after reset(): the reference of phi, no rate yet
  Weak,      // the pattern is too small: angle propagated with the last rate
  BadInput,  // non-finite R, S or omega, or dt <= 0: nothing changed
};

class PatternAngleOutput {
 public:
  // Throws std::invalid_argument on a bad configuration (configure time).
  explicit PatternAngleOutput(const PatternAngleConfig& cfg = {});

  // The next frame becomes the reference (phi = 0 there) and the rate starts afresh.
  void reset();
  // One telemetry frame: R, S (m^2), the reference frequency omega (rad/s, the PLL's),
  // and dt_s, the device time since the previous frame (ignored for the first).
  AngleStatus update(double R_m2, double S_m2, double omega_rad_s, double dt_s);

  double theta_rad() const { return theta_rad_; }  // unwrapped, at the frame's device time
  double phi_rad() const { return theta_rad_ - theta0_rad_; }  // since reset()
  double rate_rad_s() const { return -theta_dot_; }            // estimate of Omega
  double measured_theta_rad() const { return meas_.value(); }  // unwrapped, not compensated
  bool started() const { return started_; }
  // The averages' delay for a reference at omega (s).
  double delay_s(double omega_rad_s) const;

 private:
  PatternAngleConfig cfg_;
  PatternAngleTracker meas_;  // the measured angle, unwrapped (mod pi)
  bool started_ = false, have_rate_ = false;
  double theta_dot_ = 0;
  double theta_rad_ = 0, theta0_rad_ = 0;
  double delay0_s_ = 0;  // the reference frame's delay, compensated with the first rate
};

}  // namespace gyro
