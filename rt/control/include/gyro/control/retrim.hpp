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
// The pattern's frequency, a second measurement.  The effort sees only the component of
// K_r across the pattern; a pattern turning at 1000 deg/s needs a quarter turn of 2 theta
// (about 45 ms) before both components are known, and meanwhile the fresh mismatch turns
// the pattern.  The component along the pattern sets its frequency: with the quadrature
// held at zero, m omega^2 = n_par^T (K_tuned + K_r) n_par, so
//     y_omega = m omega^2 - k_tuned = c cos 2 theta + s sin 2 theta + delta     (N/m),
// the orthogonal combination, known at once.  delta is the model's error in the mean
// stiffness (identified k_n, the bias's softening, the amplitude's): it is taken as zero
// mismatch along the pattern at the first frequency sample after reset() and then follows
// the frequency residual slowly (mean_tau_s).  On a pattern that stands still the two
// cannot be told apart; delta then takes the along component over mean_tau_s, and the
// correction returns to what the effort alone would give.  frequency_weight is one
// frequency sample's weight against one effort sample's (their noise variances' ratio);
// 0 leaves the effort alone.
//
// What the model knows beyond the trim's linear stiffness.  At a finite amplitude the
// electrodes' plates stiffen with the pattern's angle (orbit_stiffness in
// gyro/model/electrostatics.hpp): on the paper's device at 0.1 um, +-6e-4 N/m with a
// period of 90 deg.  Left in, the fit reads it as a mismatch that turns with the pattern
// and the re-trims chase it (+-1e-3 N/m, one way and back every 180 ms under 1000 deg/s).
// Its part with a period of 180 deg is a mismatch a trim can take out, and the effort
// should return to zero on it; but along and across the pattern that part is not one
// matrix (x^4 gives cos 2theta / 2 along, -sin 2theta / 4 across), so the effort's
// defines it: (c_x, s_x) is the across excess' projection on the effort's regressor, and
// AmplitudeStiffness::known() gives each channel its excess less what (c_x, s_x) explains
// there.  The caller passes that with each sample and the fit takes it off both
// measurements; it then converges on the trim that zeroes the effort's 180-deg part.
//
// A sudden change.  A step of the mismatch (the 1 % of Fig. 11 added in the run) leaves
// the fit's memory on the old value for ~tau_s, and meanwhile the loop carries the whole
// step: its effort multiplies the read-out noise in its force, and that jerks the pattern
// about (0.1-0.4 deg a tick after a 1 % step at 1 nm of noise, against 0.007 deg rms
// without the step).  So each sample's innovations (measurement minus the estimate's
// prediction) are watched: when the mean of the last change_frames of either channel's
// leaves change_sigma of its own standard error (the noise from a slow running variance,
// mean_tau_s), the fit forgets what it knew (M and b to zero, as after reset(), delta
// kept), and a few samples later, both channels being there at once, it has the new
// value.  For tau_s after a change the detector rests: the fit's estimate is still on its
// way there, and its innovations with it.  change_sigma = 0: never.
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

#include "gyro/model/electrostatics.hpp"

namespace gyro {

struct RetrimConfig {
  double tau_s = 0.05;            // forgetting time constant of the fit (> 0)
  double regularization = 0.02;   // rho = regularization / 2, relative to a full turn (> 0)
  double frequency_weight = 0;    // a frequency sample against an effort sample (>= 0; 0: off)
  double mean_tau_s = 1.0;        // delta's time constant (> 0)
  double change_sigma = 0;        // the change detector's threshold (>= 0; 0: off)
  int change_frames = 4;          // ... on the mean of this many innovations (1..16)
  // The innovations' standard deviation is taken as at least this (N/m): without read-out
  // noise the model's own small errors (the plates' excess, the loop's settling after a
  // re-trim) would count as changes.
  double change_floor_N_per_m = 3e-5;
};

enum class RetrimStatus : std::uint8_t {
  Used,      // the sample went into the fit
  Held,      // within hold_s after a trim change: not used
  Skipped,   // the caller marked it invalid (loop saturated, PLL unlocked, ...)
  BadInput,  // non-finite input or dt <= 0: nothing changed
};

// The plates' stiffening at the pattern's amplitude that a trim cannot take out (see the
// header).  set() once a trim (16 angles x 33 force evaluations); known() once a sample
// (33).  Both real-time safe: fixed-size arithmetic, no allocation.
class AmplitudeStiffness {
 public:
  // The trim's eight DC voltages and the pattern's amplitude (m; <= 0: no excess).
  void set(const ElectrodeGeometry& el, const ElectrodeVoltages& V, double a_m);
  // The excess along and across the pattern at theta, less (c_x, s_x)'s part: the
  // RetrimSample's known_along / known_across (N/m), for the measured amplitude a_m (the
  // excess goes as a^2: scaled from set()'s).
  OrbitStiffness known(double theta_rad, double a_m) const;
  double c_x_N_per_m() const { return c_x_; }
  double s_x_N_per_m() const { return s_x_; }

 private:
  OrbitStiffness excess(double theta_rad) const;
  ElectrodeGeometry el_{};
  ElectrodeVoltages V_{};
  Eigen::Matrix2d K0_ = Eigen::Matrix2d::Zero();  // the linear stiffness at rest, of set()'s voltages
  double a_m_ = 0, c_x_ = 0, s_x_ = 0;
};

// One telemetry frame's measurements (see the header).
struct RetrimSample {
  double u_Q_V_per_m = 0;          // the quadrature loop's effort
  double theta_rad = 0;            // the pattern angle, the same frame's
  double omega_rad_s = 0;          // its frequency (not finite or <= 0: none this frame)
  double known_along_N_per_m = 0;  // the stiffness beyond the trim's the model predicts ...
  double known_across_N_per_m = 0; // ... along and across the pattern
};

class RetrimEstimator {
 public:
  // Throws std::invalid_argument on a bad configuration (configure time).
  explicit RetrimEstimator(const RetrimConfig& cfg = {});

  void reset();  // no information, no estimate, no hold
  // The force per volt of the trim in use (N/V); set it again after every trim change.
  void set_force_map(const Eigen::Matrix2d& G_N_per_V) { G_ = G_N_per_V; }
  // The stiffness the trim in use leaves along every axis, k_tuned (N/m), and the mass
  // (kg): the frequency measurement's reference.  Set it again after every trim change.
  void set_reference(double k_tuned_N_per_m, double m_kg);
  // One telemetry frame (RetrimSample: the effort, the pattern angle, its frequency and the
  // model's known excess), dt_s since the previous frame.
  RetrimStatus update(const RetrimSample& sample, double dt_s, bool valid = true);
  // The effort alone: the loop's effort u_Q (V/m) at the pattern angle theta (rad).
  RetrimStatus update(double u_Q_V_per_m, double theta_rad, double dt_s, bool valid = true) {
    return update(RetrimSample{.u_Q_V_per_m = u_Q_V_per_m, .theta_rad = theta_rad}, dt_s, valid);
  }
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
  // delta of the header (N/m).
  double mean_offset_N_per_m() const { return delta_; }
  // Sudden changes detected so far (see the header).
  std::uint64_t changes() const { return changes_; }
  // G_perp at theta: the loop's force per volt across the pattern.
  double force_per_volt_across(double theta_rad) const;

 private:
  void solve();
  RetrimConfig cfg_;
  Eigen::Matrix2d G_ = Eigen::Matrix2d::Zero();
  Eigen::Matrix2d M_ = Eigen::Matrix2d::Zero();
  Eigen::Vector2d b_ = Eigen::Vector2d::Zero(), x_ = Eigen::Vector2d::Zero();
  double hold_s_ = 0;
  double k_ref_N_per_m_ = 0, m_kg_ = 0;
  double delta_ = 0;
  bool delta_set_ = false;
  // The change detector: the innovations' running variances and last change_frames values.
  struct Channel {
    double var = 0;
    long n = 0;  // samples in var
    double ring[16] = {};
    int head = 0, filled = 0;
    // Adds r; true when the ring's mean leaves sigma standard errors.  Real-time safe.
    bool push(double r, double beta, double sigma, int frames, double floor);
    void clear() { head = filled = 0; }
  };
  bool detect(double r_Q, double r_omega, bool have_omega, double beta_var, double dt);
  Channel ch_Q_, ch_omega_;
  std::uint64_t changes_ = 0;
  double disarmed_s_ = 0;  // after a change: no detection for tau_s
};

}  // namespace gyro
