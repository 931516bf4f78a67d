// The slow re-trim of front-end mode (docs/frontend.md §8 OPERATE 4): fit the residual
// stiffness mismatch of the trimmed device from the quadrature loop's effort, so that the
// runner can move it into the trim and the loop's effort returns towards zero.
//
// Why the effort measures the mismatch.  The quadrature loop applies
// v = u_Q (x cos theta + y sin theta) (-sin theta, cos theta): a force across the pattern,
// in phase with its displacement, of G_perp u_Q per metre along the pattern, where
// G_perp = n_perp^T G n_perp and G is the force per volt (feedback_force_map).  A residual
// traceless stiffness K_r = [[c, s], [s, -c]] (c = h cos 2 alpha, s = h sin 2 alpha) pushes
// across the pattern by -n_perp^T K_r n_par per metre.  The loop's integrator holds the
// quadrature at zero only when the two cancel:
//     y = u_Q G_perp = n_perp^T K_r n_par = -c sin 2 theta + s cos 2 theta      (N/m).
// This is the stiffness Delta k the loop supplies along the axis at theta + 45 deg.  As
// theta turns, the samples (y, theta) determine c and s by least squares.
//
// The fit.  Exponentially weighted least squares with the time constant tau_s: the
// information M and the moment b decay by exp(-dt/tau_s) a sample, and the estimate is
// (M + rho I)^-1 b.  A turn of theta gives M = I/2 on average; rho is
// `regularization` / 2, a prior towards "no correction".  It keeps the direction that a
// pattern standing still does not show at no correction (instead of noise over 0) and
// makes the estimate start from zero while the information builds.
//
// After the runner moves (dc, ds) into the trim, moved_into_trim() moves the estimate and
// the stored samples with it (each old sample is what it would read against the new
// trim) and ignores the next hold_s of samples, while the loop settles onto the new trim.
//
// Pure and real-time safe: explicit dt, fixed-size arithmetic, no allocation, no
// exceptions, a status out.
#pragma once

#include <cstdint>

#include <Eigen/Dense>

namespace gyro {

struct RetrimConfig {
  double tau_s = 0.05;            // forgetting time constant of the fit (> 0)
  double regularization = 0.02;   // rho = regularization / 2, relative to a full turn (> 0)
};

enum class RetrimStatus : std::uint8_t {
  Used,      // the sample went into the fit
  Held,      // within hold_s after a trim change: not used
  Skipped,   // the caller marked it invalid (loop saturated, PLL unlocked, ...)
  BadInput,  // non-finite input or dt <= 0: nothing changed
};

class RetrimEstimator {
 public:
  // Throws std::invalid_argument on a bad configuration (configure time).
  explicit RetrimEstimator(const RetrimConfig& cfg = {});

  void reset();  // no information, no estimate, no hold
  // The force per volt of the trim in use (N/V); set it again after every trim change.
  void set_force_map(const Eigen::Matrix2d& G_N_per_V) { G_ = G_N_per_V; }
  // One telemetry frame: the loop's effort u_Q (V/m) at the pattern angle theta (rad, the
  // same frame's), dt_s since the previous frame.
  RetrimStatus update(double u_Q_V_per_m, double theta_rad, double dt_s, bool valid = true);
  // The runner has moved (dc, ds) (N/m) into the trim.
  void moved_into_trim(double dc_N_per_m, double ds_N_per_m, double hold_s);

  // The residual mismatch estimate (N/m): K_r = [[c, s], [s, -c]].
  double c_N_per_m() const { return x_.x(); }
  double s_N_per_m() const { return x_.y(); }
  // The smallest eigenvalue of the information M (a full turn: 1/2): how well both
  // components are known.
  double information() const;
  // The stiffness the loop supplies at theta for the current estimate, y of the header.
  double predicted_N_per_m(double theta_rad) const;
  // G_perp at theta: the loop's force per volt across the pattern.
  double force_per_volt_across(double theta_rad) const;

 private:
  void solve();
  RetrimConfig cfg_;
  Eigen::Matrix2d G_ = Eigen::Matrix2d::Zero();
  Eigen::Matrix2d M_ = Eigen::Matrix2d::Zero();
  Eigen::Vector2d b_ = Eigen::Vector2d::Zero(), x_ = Eigen::Vector2d::Zero();
  double hold_s_ = 0;
};

}  // namespace gyro
