// The runner's angle and rate output in front-end mode (docs/frontend.md §3, §8): from each
// telemetry frame's averaged variables R and S, the pattern angle theta = 1/2 atan2(S, R),
// unwrapped across ticks (it is defined mod pi), delay-compensated, and a rate estimate.
//
// Tracking.  The measured angle is noisy (1 nm of read-out noise leaves about 0.14 deg a
// tick on a 0.1 um pattern) and the rotation may change quickly (a 10 Hz, 200 deg/s sine
// has a jerk of 8e5 deg/s^3), so the filter must not lag a changing rate.  A third-order
// tracker (angle, rate, acceleration; the alpha-beta-gamma filter) follows a constant
// acceleration with no error in steady state.  Its three poles sit together at
// p = exp(-2 pi bandwidth_Hz dt), which gives the gains in closed form:
//   alpha = 1 - p^3,  beta = (3 q^2 - 1.5 q^3) / dt,  gamma = q^3 / dt^2,  q = 1 - p.
// Its error on a sine of frequency f is about (f / bandwidth)^3 of the sine's angle
// (80 Hz: 0.006 deg for the 10 Hz, 200 deg/s sine), and its noise about 0.65 of the
// measurement's.  The measurement is unwrapped around the prediction (mod pi).
//
// Delay.  The averaged variables are low-passed by two moving averages in cascade, each
// over one reference period, so they refer to the frame's device time minus n inner
// samples, n = floor(f_inner / f_ref), f_ref = omega / 2 pi from the same frame (one
// carrier period within one inner sample, docs/frontend.md §3), and the tick's mean adds
// (K - 1)/2: D in all.  The output is either
//  - stamped (predict false): the tracked angle at the instant its measurements describe,
//    the frame's time minus D (age_s() = D).  Nothing is extrapolated, so a turn within
//    the last D (a sudden stiffness step turns the pattern by up to 0.3 deg within a
//    millisecond) is not guessed at, and the rate's noise is not multiplied by D; or
//  - predicted (predict true): moved forward to the frame's time, theta(t) = theta +
//    theta_dot D + theta_ddot D^2 / 2 (age_s() = 0).
//
// Rate.  rate_rad_s = -theta_dot at the output's instant (-(theta_dot + theta_ddot D)
// when predicted): the estimate of Omega (angular gain 1).  On a sine its error is about
// 3 (f / bandwidth)^2 of the sine's rate (9 deg/s for the 10 Hz, 200 deg/s sine at 80 Hz).
//
// Start.  The first frame with a pattern of start_pattern_m2 (after reset()) starts the
// tracker, and the reference_frames-th after it is phi's reference;
// the second starts the rate from the difference of the two (so the tracker does not have
// to find 1000 deg/s from zero) and gives a first-frame reference its delay compensation.
// The acceleration starts at zero: a second difference of noisy angles (0.14 deg a tick)
// would start it 5e5 deg/s^2 off.  So the first ~3 / (2 pi bandwidth) settle a sine's
// acceleration in (6 ms at 80 Hz), which reference_frames leaves out of phi.
//
// Pure and real-time safe: explicit dt, no allocation, no exceptions, a status out.
#pragma once

#include <cstdint>

#include "gyro/model/readout.hpp"

namespace gyro {

struct PatternAngleConfig {
  double bandwidth_Hz = 80;      // the tracker's three poles (> 0)
  // The front end's inner rate, for the averages' delay n / f_inner (0: the delay is one
  // reference period, 2 pi / omega, exactly).
  double inner_rate_Hz = 0;
  // Inner samples a tick, K (0: the values are the last sample's).  The front end sends
  // the mean over the tick's samples (docs/frontend.md §3): (K - 1)/2 samples more delay.
  int tick_samples = 0;
  // A pattern with sqrt(R^2 + S^2) = a^2 - q^2 below this has no usable angle: the angle
  // is carried on by the tracker's prediction instead (status Weak).
  double min_pattern_m2 = 0;
  // The reference waits for a pattern at least this large (sqrt(R^2 + S^2), m^2): its
  // angle's noise stays in phi for good (1 nm of noise: 0.14 deg at 0.1 um, 1.4 deg at
  // 10 nm).  Below min_pattern_m2 it is min_pattern_m2.
  double start_pattern_m2 = 0;
  // Frames tracked before the one that is phi's reference (0: the first).  The reference's
  // error stays in phi for good: a few frames in, it has the tracker's noise (0.68 of the
  // measurement's) instead of a raw measurement's.
  int reference_frames = 0;
  // H > 0: H frames after the reference, the reference is refined once (phi steps by the
  // correction there): a quadratic fitted to the 2H + 1 raw measurements around it
  // (H before, H after), taken at the reference's time.  A centred fit's noise is about
  // 1.5 / sqrt(2H + 1) of one measurement's (H = 10: 0.33, H = 20: 0.24), against the
  // tracker's 0.68 at one frame; its cubic part cancels in a centred fit, and the quartic
  // part of a 10 Hz, 200 deg/s sine leaves A (omega T)^4 / 24 x 3/35 at the centre (T = H
  // frames): 1e-4 deg over +-5 ms, 2e-3 deg over +-10 ms.  Needs reference_frames >= H; every frame
  // of the window must carry a measurement (not Weak), else the reference stays.
  int reference_fit_frames = 0;
  // The output at the frame's time (true) or at the instant its measurements describe,
  // age_s() before it (false); see "Delay" above.  The reference follows: phi = 0 at the
  // reference frame's output instant.
  bool predict = true;
};

enum class AngleStatus : std::uint8_t {
  Ok,
  First,     // the reference of phi (phi = 0 here)
  Settling,  // tracked, before the reference (reference_frames)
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
  double rate_rad_s() const { return rate_rad_s_; }            // estimate of Omega, at the output's instant
  double age_s() const { return age_s_; }  // the output's instant before the frame's time (0: predicted)
  double measured_theta_rad() const { return z_; }             // unwrapped, not filtered or compensated
  bool started() const { return started_; }  // phi has its reference
  // The averages' delay for a reference at omega (s).
  double delay_s(double omega_rad_s) const;

 private:
  void set_gains(double dt_s);
  void refine_reference(bool measured, double D_s);
  static constexpr int kMaxFit = 64;  // reference_fit_frames' limit
  PatternAngleConfig cfg_;
  bool tracking_ = false, started_ = false, have_rate_ = false;
  int frames_ = 0;  // tracked since reset()
  double th_ = 0, w_ = 0, acc_ = 0;   // the tracker: angle at the measurement's time, rate, acceleration
  double z_ = 0;                      // the last measurement, unwrapped
  double gain_dt_ = -1, k0_ = 0, k1_ = 0, k2_ = 0;
  double theta_rad_ = 0, theta0_rad_ = 0, rate_rad_s_ = 0, age_s_ = 0;
  double delay0_s_ = 0;  // the reference frame's delay, compensated with the first rate
  // The reference's fit: the last 2H + 1 frames' measurement times (s since tracking
  // began, minus the delay) and measurements, in a ring; the reference frame's time.
  double t_s_ = 0, t_ref_s_ = 0;
  double fit_t_[2 * kMaxFit + 1] = {}, fit_z_[2 * kMaxFit + 1] = {};
  int fit_n_ = 0, fit_head_ = 0, after_ref_ = -1;  // after_ref_: frames since the reference (-1: none yet)
  bool refined_ = false;
};

}  // namespace gyro
