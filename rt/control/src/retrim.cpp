#include "gyro/control/retrim.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace gyro {

namespace {
// The regressor of (c, s): y = phi . (c, s).
Eigen::Vector2d regressor(double theta) { return {-std::sin(2 * theta), std::cos(2 * theta)}; }
// ... and of the frequency's: y_omega - delta = phi_omega . (c, s).
Eigen::Vector2d along_regressor(double theta) { return {std::cos(2 * theta), std::sin(2 * theta)}; }
}  // namespace

OrbitStiffness AmplitudeStiffness::excess(double theta) const {
  if (!(a_m_ > 0)) return {};
  // Less the linear part, orbit_stiffness at a = 0 (n K0 n, n_perp K0 n), K0 kept by set():
  // this runs every telemetry frame.
  const OrbitStiffness at_a = orbit_stiffness(el_, V_, theta, a_m_);
  const Eigen::Vector2d n(std::cos(theta), std::sin(theta)), n_perp(-n.y(), n.x());
  return {at_a.along_N_per_m - n.dot(K0_ * n), at_a.across_N_per_m - n_perp.dot(K0_ * n)};
}

void AmplitudeStiffness::set(const ElectrodeGeometry& el, const ElectrodeVoltages& V, double a_m) {
  el_ = el;
  V_ = V;
  a_m_ = std::isfinite(a_m) && a_m > 0 && a_m < el.d_m ? a_m : 0;
  K0_ = electrostatic_stiffness_at_rest(el, V);
  c_x_ = s_x_ = 0;
  if (!(a_m_ > 0)) return;
  // The across excess is periodic in theta with 180 deg: 16 points over it integrate its
  // 180-deg harmonic exactly up to the 16th.
  constexpr int kPoints = 16;
  for (int k = 0; k < kPoints; ++k) {
    const double th = kPi * k / kPoints;
    const Eigen::Vector2d phi = regressor(th);
    const double y = excess(th).across_N_per_m;
    c_x_ += phi.x() * y;
    s_x_ += phi.y() * y;
  }
  c_x_ *= 2.0 / kPoints;
  s_x_ *= 2.0 / kPoints;
}

OrbitStiffness AmplitudeStiffness::known(double theta, double a_m) const {
  if (!(a_m_ > 0) || !std::isfinite(a_m) || !(a_m > 0)) return {};
  const OrbitStiffness e = excess(theta);
  const Eigen::Vector2d x(c_x_, s_x_);
  const double r = a_m / a_m_, scale = r * r;
  return {scale * (e.along_N_per_m - along_regressor(theta).dot(x)),
          scale * (e.across_N_per_m - regressor(theta).dot(x))};
}

RetrimEstimator::RetrimEstimator(const RetrimConfig& cfg) : cfg_(cfg) {
  if (!(cfg.tau_s > 0 && std::isfinite(cfg.tau_s)))
    throw std::invalid_argument("RetrimEstimator: tau_s must be finite and > 0");
  if (!(cfg.regularization > 0 && std::isfinite(cfg.regularization)))
    throw std::invalid_argument("RetrimEstimator: regularization must be finite and > 0");
  if (!(cfg.frequency_weight >= 0 && std::isfinite(cfg.frequency_weight)))
    throw std::invalid_argument("RetrimEstimator: frequency_weight must be finite and >= 0");
  if (!(cfg.mean_tau_s > 0 && std::isfinite(cfg.mean_tau_s)))
    throw std::invalid_argument("RetrimEstimator: mean_tau_s must be finite and > 0");
  if (!(cfg.change_sigma >= 0 && std::isfinite(cfg.change_sigma)))
    throw std::invalid_argument("RetrimEstimator: change_sigma must be finite and >= 0");
  if (!(cfg.change_floor_N_per_m >= 0 && std::isfinite(cfg.change_floor_N_per_m)))
    throw std::invalid_argument("RetrimEstimator: change_floor_N_per_m must be finite and >= 0");
  if (cfg.change_frames < 1 || cfg.change_frames > 16)
    throw std::invalid_argument("RetrimEstimator: change_frames must be in 1..16");
}

// The variance is learnt from samples within 5 sigma only (a change does not inflate it);
// the first 40 samples learn it unconditionally and detect nothing.
bool RetrimEstimator::Channel::push(double r, double beta, double sigma, int frames, double floor) {
  constexpr long kWarmup = 40;
  if (n < kWarmup) {
    var += (r * r - var) / static_cast<double>(++n);
  } else if (r * r < 25 * var) {
    var += beta * (r * r - var);
  }
  ring[head] = r;
  head = (head + 1) % frames;
  filled = filled < frames ? filled + 1 : frames;
  if (n < kWarmup || filled < frames) return false;
  double mean = 0;
  for (int k = 0; k < frames; ++k) mean += ring[k];
  mean /= frames;
  return mean * mean * frames > sigma * sigma * std::max(var, floor * floor);
}

bool RetrimEstimator::detect(double r_Q, double r_omega, bool have_omega, double beta_var, double dt) {
  if (!(cfg_.change_sigma > 0)) return false;
  if (disarmed_s_ > 0) {  // the fit rebuilds after a change: its innovations shrink over tau_s
    disarmed_s_ -= dt;
    return false;
  }
  const int f = cfg_.change_frames;
  const double fl = cfg_.change_floor_N_per_m;
  bool change = ch_Q_.push(r_Q, beta_var, cfg_.change_sigma, f, fl);
  if (have_omega) change = ch_omega_.push(r_omega, beta_var, cfg_.change_sigma, f, fl) || change;
  if (!change) return false;
  ch_Q_.clear();
  ch_omega_.clear();
  M_.setZero();
  b_.setZero();
  disarmed_s_ = cfg_.tau_s;
  ++changes_;
  return true;
}

void RetrimEstimator::set_reference(double k_tuned_N_per_m, double m_kg) {
  const bool ok = std::isfinite(k_tuned_N_per_m) && k_tuned_N_per_m > 0 && std::isfinite(m_kg) && m_kg > 0;
  k_ref_N_per_m_ = ok ? k_tuned_N_per_m : 0;
  m_kg_ = ok ? m_kg : 0;
}

void RetrimEstimator::reset() {
  M_.setZero();
  b_.setZero();
  x_.setZero();
  hold_s_ = 0;
  delta_ = 0;
  delta_set_ = false;
  ch_Q_ = Channel{};
  ch_omega_ = Channel{};
  changes_ = 0;
  disarmed_s_ = 0;
}

double RetrimEstimator::force_per_volt_across(double theta) const {
  const Eigen::Vector2d n_perp(-std::sin(theta), std::cos(theta));
  return n_perp.dot(G_ * n_perp);
}

RetrimStatus RetrimEstimator::update(const RetrimSample& sample, double dt, bool valid) {
  const double u_Q = sample.u_Q_V_per_m, theta = sample.theta_rad, omega = sample.omega_rad_s;
  if (!std::isfinite(sample.known_along_N_per_m) || !std::isfinite(sample.known_across_N_per_m))
    return RetrimStatus::BadInput;
  if (!std::isfinite(u_Q) || !std::isfinite(theta) || !(dt > 0 && std::isfinite(dt))) return RetrimStatus::BadInput;
  if (hold_s_ > 0) {
    hold_s_ -= dt;
    return RetrimStatus::Held;
  }
  if (!valid) return RetrimStatus::Skipped;
  const double y = u_Q * force_per_volt_across(theta) - sample.known_across_N_per_m;
  if (!std::isfinite(y)) return RetrimStatus::BadInput;
  const Eigen::Vector2d phi = regressor(theta);
  const double beta = 1.0 - std::exp(-dt / cfg_.tau_s);
  Eigen::Matrix2d dM = phi * phi.transpose();
  Eigen::Vector2d db = phi * y;
  const double w = cfg_.frequency_weight, beta_mean = 1.0 - std::exp(-dt / cfg_.mean_tau_s);
  bool have_omega = w > 0 && m_kg_ > 0 && std::isfinite(omega) && omega > 0;
  double y_omega = 0;
  Eigen::Vector2d psi = Eigen::Vector2d::Zero();
  if (have_omega) {
    y_omega = m_kg_ * omega * omega - k_ref_N_per_m_ - sample.known_along_N_per_m;
    // A frequency a quarter off the trim's is no mismatch a re-trim could mean (a PLL off
    // the pattern, a corrupt frame): not used (detect() ignores its residual then).
    have_omega = std::abs(y_omega) < 0.5 * k_ref_N_per_m_;
  }
  if (have_omega) {
    psi = along_regressor(theta);
    if (!delta_set_) {
      delta_ = y_omega - psi.dot(x_);
      delta_set_ = true;
    }
  }
  const bool changed = detect(y - phi.dot(x_), y_omega - psi.dot(x_) - delta_, have_omega, beta_mean, dt);
  if (have_omega) {
    dM += w * psi * psi.transpose();
    db += w * psi * (y_omega - delta_);
    // delta follows the frequency's residual, but not across a change (the new
    // mismatch's first samples are not the model's mean error).
    if (!changed) delta_ += beta_mean * (y_omega - psi.dot(x_) - delta_);
  }
  M_ += beta * (dM - M_);
  b_ += beta * (db - b_);
  solve();
  return RetrimStatus::Used;
}

void RetrimEstimator::moved_into_trim(double dc, double ds, double hold_s) {
  if (!std::isfinite(dc) || !std::isfinite(ds)) return;
  // Each stored sample read y_i = phi_i . x against the old trim; against the new one it
  // reads y_i - phi_i . d, so b moves by -M d.
  b_ -= M_ * Eigen::Vector2d(dc, ds);
  solve();
  hold_s_ = std::isfinite(hold_s) && hold_s > 0 ? hold_s : 0;
}

void RetrimEstimator::solve() {
  const Eigen::Matrix2d A = M_ + 0.5 * cfg_.regularization * Eigen::Matrix2d::Identity();
  x_ = A.inverse() * b_;  // 2x2, positive definite: closed form, no allocation
}

double RetrimEstimator::information() const {
  // Smallest eigenvalue of a symmetric 2x2 matrix.
  const double m = 0.5 * (M_(0, 0) + M_(1, 1));
  const double r = std::hypot(0.5 * (M_(0, 0) - M_(1, 1)), M_(0, 1));
  return m - r;
}

double RetrimEstimator::predicted_N_per_m(double theta) const { return regressor(theta).dot(x_); }

}  // namespace gyro
