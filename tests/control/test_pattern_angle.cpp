// rt/control/src/pattern_angle.cpp: theta from R and S, unwrapped across ticks, delay-
// compensated, and the rate estimate, on synthetic telemetry at 2 kHz.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "gyro/control/pattern_angle.hpp"

using namespace gyro;

namespace {
constexpr double kOmegaCarrier = 2 * kPi * 9.2e3;  // the PLL's frequency (rad/s)
constexpr double kTick = 0.5e-3;                   // 2 kHz telemetry
constexpr double kInner = 200e3;                   // the front end's inner rate
// The averages' delay: n = floor(f_inner / f_ref) inner samples (docs/frontend.md §3).
const double kDelay = std::floor(kInner * 2 * kPi / kOmegaCarrier) / kInner;

// 1000 deg/s plus a 10 Hz, 200 deg/s sine: Omega(t) and the true pattern angle
// theta(t) = theta0 - int Omega dt (angular gain 1).
double rate(double t) { return deg2rad(1000 + 200 * std::sin(2 * kPi * 10 * t)); }
double theta_true(double t, double theta0) {
  return theta0 - deg2rad(1000 * t - 200 / (2 * kPi * 10) * (std::cos(2 * kPi * 10 * t) - 1));
}
// The frame at device time t: R and S refer to t minus the averages' delay.
void frame(double t, double theta0, double& R, double& S) {
  const double a2 = 1e-14;  // a = 0.1 um, no quadrature
  const double th = theta_true(t - kDelay, theta0);
  R = a2 * std::cos(2 * th);
  S = a2 * std::sin(2 * th);
}

struct Errors {
  double theta_deg = 0, measured_deg = 0, phi_deg = 0, rate_deg_s = 0;
};

Errors run(double seconds, double theta0) {
  PatternAngleOutput out({.bandwidth_Hz = 80, .inner_rate_Hz = kInner});
  Errors e;
  for (long k = 0; k * kTick <= seconds; ++k) {
    const double t = k * kTick;
    double R, S;
    frame(t, theta0, R, S);
    const AngleStatus st = out.update(R, S, kOmegaCarrier, kTick);
    EXPECT_EQ(st, k == 0 ? AngleStatus::First : AngleStatus::Ok);
    if (k < 20) continue;  // the tracker settles the sine's acceleration in (10 ms)
    e.theta_deg = std::max(e.theta_deg, std::abs(rad2deg(out.theta_rad() - theta_true(t, theta0))));
    e.measured_deg = std::max(e.measured_deg, std::abs(rad2deg(out.measured_theta_rad() - theta_true(t, theta0))));
    e.phi_deg = std::max(e.phi_deg, std::abs(rad2deg(out.phi_rad() - (theta_true(t, theta0) - theta0))));
    e.rate_deg_s = std::max(e.rate_deg_s, std::abs(rad2deg(out.rate_rad_s() - rate(t))));
  }
  return e;
}
}  // namespace

TEST(PatternAngle, TracksFastRotationWithoutWrapErrors) {
  // 1 s at up to 1200 deg/s: the angle wraps (mod pi) more than five times.
  const Errors e = run(1.0, 0.3);
  std::printf("max |theta error| %.5f deg (uncompensated %.4f deg), |phi error| %.5f deg, |rate error| %.2f deg/s\n",
              e.theta_deg, e.measured_deg, e.phi_deg, e.rate_deg_s);
  EXPECT_LT(e.theta_deg, 0.01);
  EXPECT_LT(e.phi_deg, 0.01);
  // The compensation is what brings it there: the 105 us delay at 1200 deg/s is 0.13 deg.
  EXPECT_GT(e.measured_deg, 0.1);
  // The tracker's rate follows the sine within about 3 (f/bandwidth)^2 of its 200 deg/s.
  EXPECT_LT(e.rate_deg_s, 10.0);
}

TEST(PatternAngle, StartsNearTheBranchCut) {
  // theta0 just below +pi/2: atan2 flips sign at the first step; phi must not jump by pi.
  const Errors e = run(0.1, kPi / 2 - 1e-4);
  EXPECT_LT(e.phi_deg, 0.01);
}

TEST(PatternAngle, ResetMakesTheNextFrameTheReference) {
  PatternAngleOutput out({.bandwidth_Hz = 80, .inner_rate_Hz = kInner});
  double R, S;
  for (int k = 0; k < 100; ++k) {
    frame(k * kTick, 0.2, R, S);
    out.update(R, S, kOmegaCarrier, kTick);
  }
  EXPECT_GT(std::abs(out.phi_rad()), 0.5);
  out.reset();
  frame(100 * kTick, 0.2, R, S);
  EXPECT_EQ(out.update(R, S, kOmegaCarrier, kTick), AngleStatus::First);
  EXPECT_EQ(out.phi_rad(), 0.0);
  for (int k = 101; k <= 300; ++k) {
    frame(k * kTick, 0.2, R, S);
    out.update(R, S, kOmegaCarrier, kTick);
  }
  const double want = theta_true(300 * kTick, 0.2) - theta_true(100 * kTick, 0.2);
  EXPECT_NEAR(rad2deg(out.phi_rad()), rad2deg(want), 0.01);
}

TEST(PatternAngle, TheReferenceCanWaitForTheTracker) {
  PatternAngleOutput out({.bandwidth_Hz = 80, .inner_rate_Hz = kInner, .reference_frames = 5});
  double R, S;
  for (int k = 0; k <= 200; ++k) {
    frame(k * kTick, 0.2, R, S);
    const AngleStatus st = out.update(R, S, kOmegaCarrier, kTick);
    if (k < 5) {
      EXPECT_EQ(st, AngleStatus::Settling) << k;
      EXPECT_FALSE(out.started());
    }
    if (k == 5) {
      EXPECT_EQ(st, AngleStatus::First);
      EXPECT_EQ(out.phi_rad(), 0.0);
    }
  }
  const double want = theta_true(200 * kTick, 0.2) - theta_true(5 * kTick, 0.2);
  EXPECT_NEAR(rad2deg(out.phi_rad()), rad2deg(want), 0.01);
}

TEST(PatternAngle, WeakPatternIsCarriedOnWithTheRate) {
  PatternAngleOutput out({.bandwidth_Hz = 80, .inner_rate_Hz = 0, .min_pattern_m2 = 1e-16});
  double R, S;
  EXPECT_EQ(out.update(0, 0, kOmegaCarrier, kTick), AngleStatus::Weak);  // no reference yet
  EXPECT_FALSE(out.started());
  for (int k = 0; k < 50; ++k) {
    frame(k * kTick, 0.0, R, S);
    out.update(R, S, kOmegaCarrier, kTick);
  }
  const double rate_before = out.rate_rad_s(), theta_before = out.theta_rad();
  EXPECT_EQ(out.update(1e-18, 0, kOmegaCarrier, kTick), AngleStatus::Weak);
  // The prediction: the angle moves on at the rate (and the acceleration, 220 rad/s^2 at most).
  EXPECT_NEAR(out.rate_rad_s(), rate_before, 0.2);
  EXPECT_NEAR(out.theta_rad(), theta_before - rate_before * kTick, 1e-4);
}

TEST(PatternAngle, BadInputChangesNothing) {
  PatternAngleOutput out;
  double R, S;
  frame(0, 0.1, R, S);
  out.update(R, S, kOmegaCarrier, kTick);
  frame(kTick, 0.1, R, S);
  out.update(R, S, kOmegaCarrier, kTick);
  const double th = out.theta_rad(), r = out.rate_rad_s();
  EXPECT_EQ(out.update(std::nan(""), S, kOmegaCarrier, kTick), AngleStatus::BadInput);
  EXPECT_EQ(out.update(R, S, 0.0, kTick), AngleStatus::BadInput);
  EXPECT_EQ(out.update(R, S, kOmegaCarrier, 0.0), AngleStatus::BadInput);
  EXPECT_EQ(out.theta_rad(), th);
  EXPECT_EQ(out.rate_rad_s(), r);
  EXPECT_THROW(PatternAngleOutput({.bandwidth_Hz = 0}), std::invalid_argument);
  EXPECT_THROW(PatternAngleOutput({.bandwidth_Hz = 80, .inner_rate_Hz = -1}), std::invalid_argument);
}

TEST(PatternAngle, TheTrackerReducesTheMeasurementNoise) {
  // 0.14 deg rms a tick on the measured angle (1 nm of read-out noise on a 0.1 um pattern).
  PatternAngleOutput out({.bandwidth_Hz = 80, .inner_rate_Hz = kInner});
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0, deg2rad(0.14));
  double se_out = 0, se_meas = 0;
  long n = 0;
  for (long k = 0; k < 4000; ++k) {
    const double t = k * kTick, th = theta_true(t - kDelay, 0.3) + noise(rng);
    out.update(std::cos(2 * th), std::sin(2 * th), kOmegaCarrier, kTick);
    if (k < 100) continue;
    const double e_out = out.theta_rad() - theta_true(t, 0.3), e_meas = th - theta_true(t - kDelay, 0.3);
    se_out += e_out * e_out;
    se_meas += e_meas * e_meas;
    ++n;
  }
  const double ratio = std::sqrt(se_out / se_meas);
  std::printf("noise: output rms / measurement rms = %.3f\n", ratio);
  EXPECT_LT(ratio, 0.75);
  EXPECT_GT(ratio, 0.3);  // a filter this fast cannot do much better
}

TEST(PatternAngle, DelayIsWholeInnerSamplesOfOnePeriod) {
  const PatternAngleOutput out({.bandwidth_Hz = 80, .inner_rate_Hz = kInner});
  // 9.2 kHz: 21.7 samples a period, so 21 samples.
  EXPECT_NEAR(out.delay_s(kOmegaCarrier), 21 / kInner, 1e-15);
  EXPECT_NEAR(PatternAngleOutput().delay_s(kOmegaCarrier), 1 / 9.2e3, 1e-15);
}

// With the tick's mean (K samples) the delay grows by (K - 1)/2 samples.
TEST(PatternAngle, DelayAddsHalfTheTicksMean) {
  const PatternAngleOutput out({.bandwidth_Hz = 80, .inner_rate_Hz = kInner, .tick_samples = 100});
  EXPECT_NEAR(out.delay_s(kOmegaCarrier), (21 + 49.5) / kInner, 1e-15);
  EXPECT_THROW(PatternAngleOutput({.tick_samples = -1}), std::invalid_argument);
}

// The reference refined by the centred fit: over 200 noisy starts (0.14 deg a frame, under
// 1000 deg/s + the 10 Hz, 200 deg/s sine), phi's offset against the truth is about 0.33 of
// a measurement's noise with +-10 frames, 0.26 with +-20, against about 0.7 with the
// reference from one frame.  Without noise the fit adds almost no error.
TEST(PatternAngle, TheReferenceFitCutsThePhiOffset) {
  auto offsets_rms = [](int fit, double noise_deg) {
    std::mt19937_64 rng(11);
    std::normal_distribution<double> noise(0, deg2rad(noise_deg));
    double se = 0;
    const int runs = 200;
    for (int r = 0; r < runs; ++r) {
      PatternAngleOutput out({.bandwidth_Hz = 80, .inner_rate_Hz = kInner, .reference_frames = 20,
                              .reference_fit_frames = fit});
      const double t_start = 1e-3 * r;  // the sine's phase varies from run to run
      double t_ref = -1, err_sum = 0;
      int n = 0;
      for (long k = 0; k < 200; ++k) {
        const double t = t_start + k * kTick, th = theta_true(t - kDelay, 0.3) + noise(rng);
        if (out.update(std::cos(2 * th), std::sin(2 * th), kOmegaCarrier, kTick) == AngleStatus::First) t_ref = t;
        if (k >= 60) {  // the offset: phi - truth since the reference, averaged over 70 ms
          err_sum += out.phi_rad() - (theta_true(t, 0.3) - theta_true(t_ref, 0.3));
          ++n;
        }
      }
      const double off = err_sum / n;
      se += off * off;
    }
    return rad2deg(std::sqrt(se / runs));
  };
  const double one = offsets_rms(0, 0.14), fitted = offsets_rms(10, 0.14), wider = offsets_rms(20, 0.14);
  std::printf("phi offset rms: reference from one frame %.4f deg, fitted +-10 frames %.4f deg, +-20 frames %.4f deg\n",
              one, fitted, wider);
  EXPECT_LT(fitted, 0.65 * one);
  // +-20 frames (the runner's default, runner.angle_reference_fit_frames): the fit's noise
  // goes as 1 / sqrt(2 H + 1), sqrt(21 / 41) = 0.72 of +-10 frames'; the tracker's own noise
  // in the 70 ms mean adds the same to both (0.80 here).
  EXPECT_LT(wider, 0.85 * fitted);
  EXPECT_GT(wider, 0.6 * fitted);
  const double bias10 = offsets_rms(10, 0.0), bias20 = offsets_rms(20, 0.0);
  std::printf("phi offset without noise: +-10 frames %.2e deg, +-20 frames %.2e deg\n", bias10, bias20);
  EXPECT_LT(bias10, 2e-3);
  EXPECT_LT(bias20, 4e-3);  // the sine's quartic term over +-10 ms
  EXPECT_THROW(PatternAngleOutput({.reference_frames = 5, .reference_fit_frames = 10}), std::invalid_argument);
}

// Stamped (predict false): theta and the rate refer to the instant the frame's averages
// describe, age_s() = the delay before the frame's time, and phi counts from the
// reference frame's own instant; nothing is extrapolated.  Against the prediction on the
// same frames: both follow, at their own instants.  With reference_fit_frames the
// refinement is taken at the reference's instant too.
TEST(PatternAngle, StampedRefersToTheMeasurementsInstant) {
  for (int fit : {0, 10}) {
    PatternAngleOutput stamped({.bandwidth_Hz = 80, .inner_rate_Hz = kInner, .reference_frames = fit,
                                .reference_fit_frames = fit, .predict = false});
    PatternAngleOutput predicted({.bandwidth_Hz = 80, .inner_rate_Hz = kInner, .reference_frames = fit,
                                  .reference_fit_frames = fit, .predict = true});
    const double theta0 = 0.3;
    double worst_s = 0, worst_p = 0, worst_rate = 0, ref_s = 0, ref_p = 0;
    for (long k = 0; k * kTick <= 0.3; ++k) {
      const double t = k * kTick;
      double R, S;
      frame(t, theta0, R, S);
      const AngleStatus st = stamped.update(R, S, kOmegaCarrier, kTick);
      predicted.update(R, S, kOmegaCarrier, kTick);
      if (st == AngleStatus::First) {
        ref_s = theta_true(t - kDelay, theta0);
        ref_p = theta_true(t, theta0);
      }
      EXPECT_DOUBLE_EQ(stamped.age_s(), kDelay);
      EXPECT_EQ(predicted.age_s(), 0.0);
      if (k < 2 * fit + 20) continue;
      worst_s = std::max(worst_s, std::abs(rad2deg(stamped.phi_rad() - (theta_true(t - kDelay, theta0) - ref_s))));
      worst_p = std::max(worst_p, std::abs(rad2deg(predicted.phi_rad() - (theta_true(t, theta0) - ref_p))));
      worst_rate = std::max(worst_rate, std::abs(rad2deg(stamped.rate_rad_s() - rate(t - kDelay))));
    }
    std::printf("fit %d: |phi error| stamped %.5f deg, predicted %.5f deg; stamped rate %.2f deg/s\n", fit, worst_s,
                worst_p, worst_rate);
    EXPECT_LT(worst_s, 0.01);
    EXPECT_LT(worst_p, 0.01);
    EXPECT_LT(worst_rate, 15.0);
  }
}
