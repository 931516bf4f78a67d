// rt/control/src/retrim.cpp: the residual mismatch fitted from the quadrature effort, and
// folded into the trim (solve_trim at the same bias) until the effort returns to zero.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "gyro/control/retrim.hpp"
#include "gyro/trim/trim.hpp"

using namespace gyro;

namespace {
constexpr double kTick = 0.5e-3;

// The steady quadrature effort (V/m) for a device whose traceless stiffness, with the trim
// applied, is K_r: u_Q G_perp = n_perp^T K_r n_par (docs in retrim.hpp).
double steady_effort(const Eigen::Matrix2d& K_total, const Eigen::Matrix2d& G, double theta) {
  const Eigen::Matrix2d K_r = K_total - 0.5 * K_total.trace() * Eigen::Matrix2d::Identity();
  const Eigen::Vector2d n_par(std::cos(theta), std::sin(theta)), n_perp(-std::sin(theta), std::cos(theta));
  return n_perp.dot(K_r * n_par) / n_perp.dot(G * n_perp);
}

// The device as the trim sees it: the identified mechanics plus the fitted corrections.
DeviceParams corrected(DeviceParams mech, double dc, double ds) {
  mech.set_xi(mech.xi1(), mech.xi2() + dc, mech.xi3() + ds, mech.xi4_N_per_m);
  return mech;
}

struct FoldRun {
  double effort_start = 0, effort_end = 0;  // rms |u_Q| over the first and last 0.1 s
  double residual_h_rel = 0;                // what is left of the mismatch at the end
  int folds = 0;
};

// OPERATE for `seconds`: the true device is the identified one plus a persisting 1 %
// mismatch at 30 deg; the loop's effort follows its steady value with a 2 ms lag; the fit
// is folded into the trim at 10 Hz (hold 20 ms after each change).
FoldRun fold_run(double rate_deg_s, double seconds) {
  const DeviceParams ident = paper_device(0.10, 10);
  DeviceParams truth = ident;
  truth.perturb_h_N_per_m = 0.01 * truth.kn_N_per_m;
  truth.perturb_alpha_rad = deg2rad(30);
  const double V_DC = solve_optimal_trim(ident).v.V_DC;
  double dc = 0, ds = 0;
  TrimSolution trim;
  EXPECT_EQ(solve_trim_status(ident, V_DC, 0.05, trim), TrimStatus::Ok);
  RetrimEstimator est({.tau_s = 0.05, .regularization = 0.02});
  est.set_force_map(feedback_force_map(ident.el, trim.v));
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0, 1.0);
  FoldRun r;
  double u = 0, sum_start = 0, sum_end = 0;
  long n_start = 0, n_end = 0;
  const long ticks = std::lround(seconds / kTick), per_fold = std::lround(0.1 / kTick);
  for (long k = 0; k < ticks; ++k) {
    const double t = k * kTick;
    const double theta = 0.4 - deg2rad(rate_deg_s * t + 30 * std::sin(2 * kPi * 10 * t));
    const Eigen::Matrix2d G = feedback_force_map(ident.el, trim.v);
    const double u_ss = steady_effort(truth.K() + electrostatic_stiffness(ident.el, trim.v), G, theta);
    u += (1 - std::exp(-kTick / 2e-3)) * (u_ss - u);
    const double u_meas = u + 2e-3 * std::abs(u_ss) * noise(rng);  // 0.2 % read-out noise
    est.update(u_meas, theta, kTick);
    if (t < 0.1) sum_start += u * u, ++n_start;
    if (t >= seconds - 0.1) sum_end += u * u, ++n_end;
    if ((k + 1) % per_fold == 0) {
      const double ddc = est.c_N_per_m(), dds = est.s_N_per_m();
      TrimSolution next;
      if (solve_trim_status(corrected(ident, dc + ddc, ds + dds), V_DC, 0.05, next) != TrimStatus::Ok) break;
      dc += ddc;
      ds += dds;
      trim = next;
      est.set_force_map(feedback_force_map(ident.el, trim.v));
      est.moved_into_trim(ddc, dds, 0.02);
      ++r.folds;
    }
  }
  r.effort_start = std::sqrt(sum_start / n_start);
  r.effort_end = std::sqrt(sum_end / n_end);
  const Eigen::Matrix2d K = truth.K() + electrostatic_stiffness(ident.el, trim.v);
  r.residual_h_rel = std::hypot(0.5 * (K(0, 0) - K(1, 1)), K(0, 1)) / truth.kn_N_per_m;
  return r;
}
}  // namespace

TEST(Retrim, FitsAKnownMismatchAsThePatternTurns) {
  const DeviceParams dev = paper_device(0.10, 10);
  const TrimSolution trim = solve_optimal_trim(dev);
  const Eigen::Matrix2d G = feedback_force_map(dev.el, trim.v);
  const double h = 0.01 * dev.kn_N_per_m, alpha = deg2rad(30);
  const Eigen::Matrix2d K_r = anisoelastic(h, alpha);
  RetrimEstimator est({.tau_s = 0.05, .regularization = 0.02});
  est.set_force_map(G);
  std::mt19937_64 rng(1);
  std::normal_distribution<double> noise(0, 1.0);
  for (long k = 0; k < 1000; ++k) {  // 0.5 s at 1000 deg/s
    const double theta = -deg2rad(1000 * k * kTick);
    const double u = steady_effort(K_r, G, theta);
    ASSERT_EQ(est.update(u * (1 + 0.05 * noise(rng)), theta, kTick), RetrimStatus::Used);
  }
  std::printf("fitted c %.6f s %.6f N/m, true %.6f %.6f; information %.3f\n", est.c_N_per_m(), est.s_N_per_m(),
              h * std::cos(2 * alpha), h * std::sin(2 * alpha), est.information());
  EXPECT_NEAR(est.c_N_per_m(), h * std::cos(2 * alpha), 0.03 * h);
  EXPECT_NEAR(est.s_N_per_m(), h * std::sin(2 * alpha), 0.03 * h);
  EXPECT_GT(est.information(), 0.3);
  // The predicted effort is the loop's: y = u_Q G_perp.
  EXPECT_NEAR(est.predicted_N_per_m(0.3), steady_effort(K_r, G, 0.3) * est.force_per_volt_across(0.3), 0.03 * h);
}

TEST(Retrim, FoldingIntoTheTrimReturnsTheEffortToZero) {
  const FoldRun r = fold_run(1000, 1.0);
  std::printf("1000 deg/s: rms u_Q %.4g V/m in the first 0.1 s, %.4g V/m in the last (%.2f %%); residual h/kn "
              "%.5f %% after %d folds\n",
              r.effort_start, r.effort_end, 100 * r.effort_end / r.effort_start, 100 * r.residual_h_rel, r.folds);
  EXPECT_EQ(r.folds, 10);
  EXPECT_LT(r.effort_end, 0.02 * r.effort_start);
  EXPECT_LT(r.residual_h_rel, 2e-4);  // of the 1 % mismatch, less than 2 % is left
}

TEST(Retrim, APatternStandingStillCorrectsWhatItSees) {
  // No rotation (the 10 Hz, 30 deg wobble only): one direction is well seen, the other
  // barely; the effort still returns to zero because the loop needs only the first.
  const FoldRun r = fold_run(0, 1.0);
  std::printf("0 deg/s: rms u_Q %.4g -> %.4g V/m; residual h/kn %.4f %%\n", r.effort_start, r.effort_end,
              100 * r.residual_h_rel);
  EXPECT_LT(r.effort_end, 0.05 * r.effort_start);
}

TEST(Retrim, HoldsAfterATrimChangeAndSkipsInvalidSamples) {
  RetrimEstimator est;
  est.set_force_map(Eigen::Matrix2d::Identity() * 1e-4);
  for (int k = 0; k < 400; ++k) est.update(100.0, 0.01 * k, kTick);
  const double c = est.c_N_per_m(), s = est.s_N_per_m();
  est.moved_into_trim(c, s, 0.01);
  EXPECT_NEAR(est.c_N_per_m(), 0.0, 0.05 * std::abs(c) + 1e-12);
  EXPECT_NEAR(est.s_N_per_m(), 0.0, 0.05 * std::abs(s) + 1e-12);
  int held = 0;
  for (int k = 0; k < 40; ++k) held += est.update(100.0, 0.0, kTick) == RetrimStatus::Held;
  EXPECT_EQ(held, 20);  // 10 ms at 2 kHz
  EXPECT_EQ(est.update(100.0, 0.0, kTick, false), RetrimStatus::Skipped);
  EXPECT_EQ(est.update(std::nan(""), 0.0, kTick), RetrimStatus::BadInput);
  EXPECT_EQ(est.update(1.0, 0.0, 0.0), RetrimStatus::BadInput);
  EXPECT_THROW(RetrimEstimator({.tau_s = -1}), std::invalid_argument);
}

namespace {
// A line pattern of a trimmed device with a residual K_r (traceless, N/m) and a mean
// stiffness k_tuned + delta: the effort the loop holds (u_Q G_perp = n_perp^T K_r n) and
// the frequency it rings at (m omega^2 = k_tuned + delta + n^T K_r n).
struct LinePattern {
  Eigen::Matrix2d G = Eigen::Matrix2d::Identity() * 1e-4;
  double m_kg = 4.1e-10, k_tuned = 0.918, delta = 0;
  Eigen::Matrix2d K_r = Eigen::Matrix2d::Zero();
  RetrimSample sample(double theta, double sigma_Q, double sigma_omega, std::mt19937_64& rng) const {
    std::normal_distribution<double> z(0, 1.0);
    const Eigen::Vector2d n(std::cos(theta), std::sin(theta)), p(-n.y(), n.x());
    const double G_perp = p.dot(G * p);
    const double k_along = k_tuned + delta + n.dot(K_r * n) + sigma_omega * z(rng);
    return {.u_Q_V_per_m = (p.dot(K_r * n) + sigma_Q * z(rng)) / G_perp,
            .theta_rad = theta,
            .omega_rad_s = std::sqrt(k_along / m_kg)};
  }
};
}  // namespace

// A pattern that stands still shows the effort only the mismatch across it; its frequency
// shows the part along it.  With both, a fresh mismatch is known within a few frames,
// where the effort alone knows one component and keeps the other at zero.
TEST(Retrim, TheFrequencyShowsWhatTheEffortCannot) {
  LinePattern dev;
  dev.delta = 3e-4;  // the model's mean stiffness is off: delta takes it at the start
  std::mt19937_64 rng(5);
  RetrimEstimator both({.tau_s = 0.02, .regularization = 0.02, .frequency_weight = 1.0});
  RetrimEstimator effort({.tau_s = 0.02, .regularization = 0.02});
  for (auto* e : {&both, &effort}) {
    e->set_force_map(dev.G);
    e->set_reference(dev.k_tuned, dev.m_kg);
  }
  const double theta = 0.35;
  for (int k = 0; k < 40; ++k) {  // 20 ms trimmed: delta learnt
    const RetrimSample s = dev.sample(theta, 1e-5, 1e-5, rng);
    both.update(s, kTick);
    effort.update(s, kTick);
  }
  EXPECT_NEAR(both.mean_offset_N_per_m(), 3e-4, 2e-5);
  const double h = 0.0155, alpha = deg2rad(30);
  dev.K_r = anisoelastic(h, alpha);
  for (int k = 0; k < 200; ++k) {  // 100 ms of the new mismatch, the pattern standing still
    const RetrimSample s = dev.sample(theta, 1e-5, 1e-5, rng);
    both.update(s, kTick);
    effort.update(s, kTick);
  }
  std::printf("standing still: both (c %.5f, s %.5f), effort alone (%.5f, %.5f), true (%.5f, %.5f) N/m\n",
              both.c_N_per_m(), both.s_N_per_m(), effort.c_N_per_m(), effort.s_N_per_m(), h * std::cos(2 * alpha),
              h * std::sin(2 * alpha));
  EXPECT_NEAR(both.c_N_per_m(), h * std::cos(2 * alpha), 0.03 * h);
  EXPECT_NEAR(both.s_N_per_m(), h * std::sin(2 * alpha), 0.03 * h);
  // The effort alone: along its regressor right, across it (the along part) not seen.
  const Eigen::Vector2d along(std::cos(2 * theta), std::sin(2 * theta));
  EXPECT_LT(std::abs(along.dot(Eigen::Vector2d(effort.c_N_per_m(), effort.s_N_per_m()))), 0.1 * h);
  EXPECT_GT(std::abs(along.dot(Eigen::Vector2d(h * std::cos(2 * alpha), h * std::sin(2 * alpha)))), 0.5 * h);
  // A frequency far off the trim's (a PLL off the pattern, a corrupt frame) is not used.
  const double c = both.c_N_per_m(), s = both.s_N_per_m();
  for (double bad : {1e9, 1.0, 3 * std::sqrt(dev.k_tuned / dev.m_kg)}) {
    RetrimSample x = dev.sample(theta, 0, 0, rng);
    x.omega_rad_s = bad;
    EXPECT_EQ(both.update(x, kTick), RetrimStatus::Used);
  }
  EXPECT_NEAR(both.c_N_per_m(), c, 0.03 * h);
  EXPECT_NEAR(both.s_N_per_m(), s, 0.03 * h);
  EXPECT_THROW(RetrimEstimator({.frequency_weight = -1}), std::invalid_argument);
  EXPECT_THROW(RetrimEstimator({.mean_tau_s = 0}), std::invalid_argument);
}

// A step of the mismatch: with the change detector the fit forgets the old value and has
// the new one within a few frames; without, it gets there over tau_s.  On noise alone it
// detects nothing.
TEST(Retrim, ASuddenChangeIsFoundAndTheOldMemoryDropped) {
  LinePattern dev;
  std::mt19937_64 rng(9);
  const RetrimConfig base{.tau_s = 0.05, .regularization = 0.02, .frequency_weight = 1.0};
  RetrimConfig detecting = base;
  detecting.change_sigma = 6;
  RetrimEstimator fast(detecting), slow(base);
  for (auto* e : {&fast, &slow}) {
    e->set_force_map(dev.G);
    e->set_reference(dev.k_tuned, dev.m_kg);
  }
  const double sigma = 2.7e-4;  // one frame's noise on the paper's device at 1 nm, 0.1 um
  auto theta = [](long k) { return -deg2rad(1000 * k * kTick); };
  long k = 0;
  for (; k < 20000; ++k) {  // 10 s of noise: no change
    const RetrimSample s = dev.sample(theta(k), sigma, sigma, rng);
    fast.update(s, kTick);
    slow.update(s, kTick);
  }
  EXPECT_EQ(fast.changes(), 0u);
  const double h = 0.0155, alpha = deg2rad(30);
  dev.K_r = anisoelastic(h, alpha);
  const Eigen::Vector2d truth(h * std::cos(2 * alpha), h * std::sin(2 * alpha));
  int fast_frames = -1, slow_frames = -1;
  for (int j = 0; j < 400; ++j, ++k) {
    const RetrimSample s = dev.sample(theta(k), sigma, sigma, rng);
    fast.update(s, kTick);
    slow.update(s, kTick);
    auto close = [&](const RetrimEstimator& e) {
      return (Eigen::Vector2d(e.c_N_per_m(), e.s_N_per_m()) - truth).norm() < 0.1 * h;
    };
    if (fast_frames < 0 && close(fast)) fast_frames = j + 1;
    if (slow_frames < 0 && close(slow)) slow_frames = j + 1;
  }
  std::printf("a 1 %% step: within 10 %% after %d frames (detector, %llu change) against %d (none)\n", fast_frames,
              static_cast<unsigned long long>(fast.changes()), slow_frames);
  EXPECT_EQ(fast.changes(), 1u);
  ASSERT_GT(fast_frames, 0);
  EXPECT_LE(fast_frames, 12);
  EXPECT_TRUE(slow_frames < 0 || slow_frames > 3 * fast_frames);
  EXPECT_THROW(RetrimEstimator({.change_frames = 0}), std::invalid_argument);
  EXPECT_THROW(RetrimEstimator({.change_frames = 17}), std::invalid_argument);
  EXPECT_THROW(RetrimEstimator({.change_sigma = -1}), std::invalid_argument);
}

// The plates' excess a trim can take out is the effort's: the known parts' projections on
// the effort's regressor vanish, and the excess scales as a^2.
TEST(Retrim, TheAmplitudeExcessLeavesTheTrimmablePart) {
  const DeviceParams dev = paper_device(0.10, 10);
  const TrimSolution trim = solve_optimal_trim(dev);
  const ElectrodeVoltages V = electrode_voltages(trim.v);
  AmplitudeStiffness a;
  a.set(dev.el, V, 1e-7);
  double pc = 0, ps = 0, peak = 0;
  for (int k = 0; k < 64; ++k) {
    const double th = kPi * k / 64;
    const double y = a.known(th, 1e-7).across_N_per_m;
    pc += -std::sin(2 * th) * y;
    ps += std::cos(2 * th) * y;
    peak = std::max(peak, std::abs(y));
    const OrbitStiffness full = orbit_stiffness(dev.el, V, th, 1e-7), lin = orbit_stiffness(dev.el, V, th, 0);
    EXPECT_NEAR(a.known(th, 1e-7).across_N_per_m + (-std::sin(2 * th) * a.c_x_N_per_m() + std::cos(2 * th) * a.s_x_N_per_m()),
                full.across_N_per_m - lin.across_N_per_m, 1e-12);
    EXPECT_NEAR(a.known(th, 2e-7).along_N_per_m, 4 * a.known(th, 1e-7).along_N_per_m, 1e-12);
  }
  std::printf("across excess: 180-deg part (%.3g, %.3g) N/m, the rest up to %.3g N/m\n", a.c_x_N_per_m(),
              a.s_x_N_per_m(), peak);
  EXPECT_LT(std::hypot(pc, ps) * 2 / 64, 1e-3 * peak);
  EXPECT_GT(peak, 1e-4);  // the paper's device at 0.1 um: a few 1e-4 N/m
  a.set(dev.el, V, 0.0);
  EXPECT_EQ(a.known(0.3, 1e-7).along_N_per_m, 0.0);
}
