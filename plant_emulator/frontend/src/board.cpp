#include "gyro/frontend/board.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "gyro/model/electrostatics.hpp"

namespace gyro::fe {

namespace {

void require(bool ok, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("front-end board: ") + what);
}

bool finite_pos(double v) { return std::isfinite(v) && v > 0; }

// inner_rate / loop_rate, which must be a whole number.
int whole_ratio(const FrontEndBoardConfig& c) {
  require(finite_pos(c.inner_rate_Hz) && finite_pos(c.loop_rate_Hz), "inner_rate_Hz and loop_rate_Hz must be > 0");
  const double r = c.inner_rate_Hz / c.loop_rate_Hz;
  const double n = std::round(r);
  require(n >= 1 && n <= 1e6 && std::abs(r - n) <= 1e-9 * r,
          "inner_rate_Hz / loop_rate_Hz must be a whole number of inner samples (1 .. 1e6)");
  return static_cast<int>(n);
}

const FrontEndBoardConfig& checked(const FrontEndBoardConfig& c) {
  require(std::isfinite(c.noise_m) && c.noise_m >= 0, "noise_m must be >= 0");
  require(std::isfinite(c.capacitance_quantum_fF) && c.capacitance_quantum_fF >= 0,
          "capacitance_quantum_fF must be >= 0");
  require(finite_pos(c.voltage_limit_V), "voltage_limit_V must be > 0");
  require(finite_pos(c.u_E_limit_V) && finite_pos(c.u_Q_limit_V_per_m), "the loops' effort limits must be > 0");
  require(c.u0.allFinite() && std::abs(c.u0[0]) < c.device.el.d_m && std::abs(c.u0[1]) < c.device.el.d_m,
          "the initial state must be finite and inside the gap");
  require(std::isfinite(c.pll_centre_Hz) && c.pll_centre_Hz >= 0, "pll_centre_Hz must be >= 0");
  require(std::isfinite(c.readout.offset_x_m) && std::isfinite(c.readout.offset_y_m) &&
              finite_pos(c.readout.gain_y) && std::abs(c.readout.skew_rad) <= kPi / 4,
          "the read-out chain needs finite offsets, a gain > 0 and |skew| <= 45 deg");
  return c;
}

}  // namespace

const char* to_string(Mode m) {
  switch (m) {
    case Mode::Safe: return "safe";
    case Mode::Hold: return "hold";
    case Mode::Run: return "run";
    case Mode::Capture: return "capture";
  }
  return "?";
}

double FrontEndBoard::PiLoop::update(double error, double dt_s, double limit) {
  const double u = kp * error + integral;
  saturated = std::abs(u) > limit;
  // Conditional integration: while clamped, only an error that brings u back counts.
  if (!saturated || ki * error * u < 0) integral += ki * error * dt_s;
  return std::clamp(u, -limit, limit);
}

FrontEndBoard::FrontEndBoard(const FrontEndBoardConfig& cfg)
    : cfg_(checked(cfg)),
      inner_per_tick_(whole_ratio(cfg)),
      dt_s_(1.0 / cfg.inner_rate_Hz),
      dev_(cfg.device),
      rot_(cfg.rotation),
      plant_(dev_, rot_.profile()),
      integ_(cfg.integrator),
      u_(cfg.u0),
      demod_(cfg.inner_rate_Hz, cfg.pll_min_centre_Hz, cfg.demod),
      capture_(cfg.inner_rate_Hz, cfg.max_record_s),
      rng_(cfg.seed) {
  require(capture_.set_timing(cfg.capture), "capture timing: each in [0, 10] s, settle >= one inner sample");
  const double centre = cfg.pll_centre_Hz > 0 ? cfg.pll_centre_Hz : dev_.natural_frequency_Hz();
  require(demod_.set_pll(centre, cfg.pll_bandwidth_Hz),
          "PLL: centre within [pll_min_centre_Hz, inner_rate/8], bandwidth in (0, centre/20]");
  // Periods up to 1.5 of the device's nominal one (a trim lowers the frequency by < 10 %).
  const double per_period = cfg.inner_rate_Hz / dev_.natural_frequency_Hz();
  truth_window_ = AveragedPattern(static_cast<std::size_t>(std::ceil(0.75 * per_period)), dt_s_);
  truth_omega_rad_s_ = omega_eff_rad_s();
  const Orbit o = true_orbit();
  truth_value_rad_ = truth_angle_.update(o.phi_rad);
  truth_a_m_ = o.a_m;
  truth_ideal_rad_ = rot_.ideal_angle(0.0);
  truth_Omega_rad_s_ = rot_.profile().rate(0.0);
}

std::uint64_t FrontEndBoard::sample_ns(std::uint64_t k) const {
  return static_cast<std::uint64_t>(std::llround(static_cast<double>(k) * 1e9 / cfg_.inner_rate_Hz));
}

Telemetry FrontEndBoard::tick() {
  demod_.start_tick();
  tick_clipped_ = tick_pull_in_ = tick_E_sat_ = tick_Q_sat_ = false;
  truth_omega_rad_s_ = omega_eff_rad_s();  // the DC voltages change between ticks only
  for (int i = 0; i < inner_per_tick_; ++i) inner_sample();
  demod_.finish_tick();
  ++stats_.ticks;
  update_lead();
  const Telemetry t = current_telemetry();
  refused_pending_ = false;  // shown for one tick
  return t;
}

Telemetry FrontEndBoard::current_telemetry() const {
  const Averaged& a = demod_.tick_averaged();
  Telemetry t;
  t.tick = stats_.ticks;
  t.status = status_bits();
  t.device_time_ns = device_time_ns();
  t.Cx_m = a.Cx_m;
  t.Sx_m = a.Sx_m;
  t.Cy_m = a.Cy_m;
  t.Sy_m = a.Sy_m;
  t.omega_rad_s = demod_.omega_rad_s();
  t.u_E_V = u_E_;
  t.u_Q_V_per_m = u_Q_;
  t.mode = mode();
  t.capture_phase = capture_.phase();
  t.record_id = capture_.record_id();
  return t;
}

std::uint16_t FrontEndBoard::status_bits() const {
  std::uint16_t s = 0;
  if (tick_clipped_) s |= kStatusClipped;
  if (tripped_) s |= kStatusDeadline;
  if (tick_pull_in_) s |= kStatusPullIn;
  if (demod_.locked()) s |= kStatusPllLocked;
  if (tick_E_sat_) s |= kStatusEnergySaturated;
  if (tick_Q_sat_) s |= kStatusQuadSaturated;
  if (refused_pending_) s |= kStatusRefused;
  if (capture_.ready()) s |= kStatusRecordReady;
  return s;
}

void FrontEndBoard::inner_sample() {
  advance_plant();
  ++k_;
  ++stats_.inner_samples;
  const double W = Omega_rad_s();  // the window holds the inertial velocity (true_orbit)
  truth_window_.push(u_.head<2>(), Eigen::Vector2d(u_[2] - W * u_[1], u_[3] + W * u_[0]), truth_omega_rad_s_);
  update_truth();
  const Eigen::Vector2d q = read_out();
  const Averaged& a = demod_.update(q.x(), q.y());
  next_voltages(q, a);
}

void FrontEndBoard::advance_plant() {
  PlantInput in;
  in.V = applied_;
  const StepStatus st = integ_.advance(plant_, u_, device_time_s(), dt_s_, in);
  if (st == StepStatus::PullIn) {
    // The mass hits the electrode stop: held just inside the gap, at rest (as the
    // sample-mode emulator does).
    if (!at_stop_) ++stats_.pull_ins;
    at_stop_ = true;
    const double lim = 0.99 * dev_.el.d_m;
    for (int i = 0; i < 2; ++i) u_[i] = std::isfinite(u_[i]) ? std::clamp(u_[i], -lim, lim) : 0.0;
    u_[2] = u_[3] = 0;
    integ_.reset();
  } else if (st == StepStatus::NonFinite) {
    ++stats_.integrator_errors;
    u_.setZero();
    at_stop_ = false;
    integ_.reset();
  } else {
    at_stop_ = false;
  }
  tick_pull_in_ = tick_pull_in_ || at_stop_;
}

Eigen::Vector2d FrontEndBoard::read_out() {
  Eigen::Vector2d q = cfg_.readout.apply(u_.head<2>());
  if (cfg_.noise_m > 0) q += cfg_.noise_m * Eigen::Vector2d(normal_(rng_), normal_(rng_));
  bool clipped = false;
  std::array<double, 8> C = measured_capacitances_fF(dev_.el, q, cfg_.capacitance_quantum_fF, clipped);
  if (clipped) {
    tick_clipped_ = true;
    ++stats_.clipped_samples;
  }
  for (double& c : C) c *= 1e-15;
  return deflection_from_capacitances(dev_.el, C);
}

void FrontEndBoard::next_voltages(const Eigen::Vector2d& q, const Averaged& a) {
  double fraction = 0;
  if (capture_.active()) fraction = capture_.step(q.x(), q.y(), device_time_ns());
  Eigen::Vector2d v_fb = Eigen::Vector2d::Zero();
  if (mode_ == Mode::Run && !capture_.active() && !tripped_) {
    v_fb = loop_feedback(a);
  } else {
    u_E_ = u_Q_ = 0;
  }
  apply(v_fb, fraction);
}

// The loops' efforts and their force synthesis (see the header).  Real-time safe.
Eigen::Vector2d FrontEndBoard::loop_feedback(const Averaged& a) {
  const double E = a.E_m2;
  u_E_ = u_Q_ = 0;
  if (!(E > 0)) return Eigen::Vector2d::Zero();
  // n along theta = 1/2 atan2(S, R) by the half-angle formulas (no atan2 per sample).
  const double r = std::sqrt(a.R_m2 * a.R_m2 + a.S_m2 * a.S_m2);
  double cn = 1, sn = 0;
  if (r > 1e-12 * E) {
    const double c2 = a.R_m2 / r;
    cn = std::sqrt(std::max(0.0, 0.5 * (1 + c2)));
    sn = std::copysign(std::sqrt(std::max(0.0, 0.5 * (1 - c2))), a.S_m2);
  }
  if (cn * a.Cx_m + sn * a.Cy_m < 0) {  // the PLL locked at pi: n along (Cx, Cy)
    cn = -cn;
    sn = -sn;
  }
  {  // the direction's lead over the averages' delay (see the header)
    const double c = cn * lead_cos_ - sn * lead_sin_, s = sn * lead_cos_ + cn * lead_sin_;
    cn = c;
    sn = s;
  }
  if (a_ref_m_ > 0) {
    u_E_ = energy_.update(a_ref_m_ - std::sqrt(E), dt_s_, cfg_.u_E_limit_V);
    tick_E_sat_ = tick_E_sat_ || energy_.saturated;
  }
  if (quad_on_ && demod_.has_signal()) {
    // eps from the demodulator's quadrature path (one average and a 2 omega_hat FIR: half
    // the two averages' delay, demodulator.hpp), not from a.
    const Averaged& aq = demod_.quad_averaged();
    const double eps = aq.E_m2 > 0 ? aq.Q_m2 / aq.E_m2 : 0.0;
    u_Q_ = quad_.update(-eps, dt_s_, cfg_.u_Q_limit_V_per_m);
    tick_Q_sat_ = tick_Q_sat_ || quad_.saturated;
  }
  const double cm = demod_.cos_mid(), sm = demod_.sin_mid();
  const double p = (cn * a.Cx_m + sn * a.Cy_m) * cm + (cn * a.Sx_m + sn * a.Sy_m) * sm;
  const double along = -u_E_ * sm, across = u_Q_ * p;
  // The voltages whose force is the wanted one: G v along n and across it, at the mean
  // force per volt (see the header: G is anisotropic once the trim makes A and B differ).
  return fb_shape_ * Eigen::Vector2d(along * cn - across * sn, along * sn + across * cn);
}

// The electrode voltages for the next interval.  Real-time safe.
void FrontEndBoard::apply(Eigen::Vector2d v, double fraction) {
  if (tripped_ || mode() == Mode::Safe) {
    applied_ = ElectrodeVoltages{};
    return;
  }
  static constexpr std::array<double, 4> kSign{1, 1, -1, -1};
  std::array<double, 8> V;
  for (std::size_t k = 0; k < 8; ++k) V[k] = dc_[k] + kSign[k % 4] * (k < 4 ? v.x() : v.y());
  if (fraction > 0 && defl_V_ > 0) {
    // docs/frontend.md §5: the pair that pulls towards the axis, v sqrt(r |cos|) and
    // v sqrt(r |sin|), so that at 0 V DC the force ~ V^2 rises linearly with r.
    const double c = std::cos(defl_axis_rad_), s = std::sin(defl_axis_rad_);
    const double vx = defl_V_ * std::sqrt(fraction * std::abs(c));
    const double vy = defl_V_ * std::sqrt(fraction * std::abs(s));
    const std::size_t ix = c >= 0 ? 0 : 2, iy = s >= 0 ? 4 : 6;
    V[ix] += vx;
    V[ix + 1] += vx;
    V[iy] += vy;
    V[iy + 1] += vy;
  }
  const double lim = cfg_.voltage_limit_V;
  for (std::size_t k = 0; k < 8; ++k) {
    if (std::abs(V[k]) > lim) {
      V[k] = std::clamp(V[k], -lim, lim);
      ++stats_.voltages_clamped;
    }
    (k < 4 ? applied_.Vx[k] : applied_.Vy[k - 4]) = V[k];
  }
}

// --- settings ----------------------------------------------------------------------------

bool FrontEndBoard::refuse() {
  refused_pending_ = true;
  ++stats_.refused;
  return false;
}

void FrontEndBoard::enter_run() {
  energy_.integral = 0;
  quad_.integral = 0;
}

bool FrontEndBoard::set_mode(Mode m) {
  if (m != Mode::Safe && m != Mode::Hold && m != Mode::Run) return refuse();
  const bool was_run = mode() == Mode::Run;
  capture_.abort();
  if (m == Mode::Run && !was_run) enter_run();
  mode_ = m;
  return true;
}

bool FrontEndBoard::set_energy_loop(double a_ref, double kp, double ki) {
  if (!std::isfinite(a_ref) || !std::isfinite(kp) || !std::isfinite(ki)) return refuse();
  if (!(a_ref >= 0 && a_ref <= 0.5 * dev_.el.d_m) || !(kp >= 0) || !(ki >= 0)) return refuse();
  a_ref_m_ = a_ref;
  energy_ = PiLoop{kp, ki, 0, false};
  return true;
}

bool FrontEndBoard::set_quad_loop(bool on, double kp, double ki) {
  if (!std::isfinite(kp) || !std::isfinite(ki) || !(kp >= 0) || !(ki >= 0)) return refuse();
  quad_on_ = on;
  quad_ = PiLoop{kp, ki, 0, false};
  return true;
}

bool FrontEndBoard::set_pll(double centre_Hz, double bandwidth_Hz) {
  return demod_.set_pll(centre_Hz, bandwidth_Hz) ? true : refuse();
}

bool FrontEndBoard::set_capture_timing(double settle_s, double ramp_s, double hold_s) {
  return capture_.set_timing({settle_s, ramp_s, hold_s}) ? true : refuse();
}

bool FrontEndBoard::start_capture(std::uint8_t id, double v, double axis, double record_s) {
  if (id < 1 || !std::isfinite(v) || !std::isfinite(axis)) return refuse();
  if (!(v >= 0 && v <= cfg_.voltage_limit_V)) return refuse();
  if (!capture_.start(id, record_s)) return refuse();
  defl_V_ = v;
  defl_axis_rad_ = axis;
  a_ref_m_ = 0;  // §5: the loops are off during and after a capture
  quad_on_ = false;
  ++stats_.captures;
  return true;
}

// trace(G)/2 G^-1 for the DC voltages' force per volt G (docs/frontend.md §2: A, B and v_q
// read back from x1, x2 and y1; the table makes the others follow).  The identity where G
// is not invertible with a positive diagonal (no bias: the loops have no linear force).
Eigen::Matrix2d FrontEndBoard::feedback_shape(const ElectrodeGeometry& el, const std::array<double, 8>& V) {
  DriveVoltages v;
  v.v_xx = 0.5 * (V[0] + V[1]);
  v.v_yy = 0.5 * (V[4] + V[5]);
  v.v_q = 0.5 * (V[0] - V[1]);
  const Eigen::Matrix2d G = feedback_force_map(el, v);
  if (!(G(0, 0) > 0 && G(1, 1) > 0 && G.determinant() > 0)) return Eigen::Matrix2d::Identity();
  return 0.5 * G.trace() * G.inverse();
}

bool FrontEndBoard::set_dc_voltages(const std::array<double, 8>& V) {
  for (double v : V)
    if (!std::isfinite(v) || std::abs(v) > cfg_.voltage_limit_V) return refuse();
  dc_ = V;
  fb_shape_ = feedback_shape(dev_.el, V);
  return true;
}

void FrontEndBoard::record_consumed() {
  if (!capture_.ready()) return;
  capture_.consumed();
  mode_ = Mode::Hold;
  a_ref_m_ = 0;
  quad_on_ = false;
  ++stats_.records;
}

// --- truth -------------------------------------------------------------------------------

double FrontEndBoard::omega_eff_rad_s() const {
  const bool driven = !tripped_ && mode() != Mode::Safe;
  ElectrodeVoltages V;
  if (driven) {
    for (std::size_t k = 0; k < 4; ++k) {
      V.Vx[k] = dc_[k];
      V.Vy[k] = dc_[4 + k];
    }
  }
  const Eigen::Matrix2d K = dev_.K(device_time_s()) + electrostatic_stiffness_at_rest(dev_.el, V);
  return std::sqrt(std::max(0.0, 0.5 * K.trace() / dev_.m_kg));
}

// The orbit from the position and the inertial velocity (in device axes, v + Omega J q):
// for an isotropic linear device that ellipse is fixed in inertial space, so eq. (4) on it
// has no twice-per-cycle ripple (on the rotating-frame velocity it has one of about
// Omega/omega rad).
// Once a tick, in Run: theta of the tick's averages into an alpha-beta tracker (poles
// near 20 Hz at 2 kHz ticks), and n's turn for the next tick, theta_dot times the
// averages' delay.  Outside Run, or without a pattern, no lead.  Real-time safe.
void FrontEndBoard::update_lead() {
  const Averaged& a = demod_.tick_averaged();
  const double r = std::hypot(a.R_m2, a.S_m2);
  if (!cfg_.drive_lead || mode_ != Mode::Run || !demod_.has_signal() || !(r > 0)) {
    lead_started_ = false;
    lead_rate_rad_s_ = 0;
    lead_cos_ = 1;
    lead_sin_ = 0;
    return;
  }
  const double theta = 0.5 * std::atan2(a.S_m2, a.R_m2), tick_s = inner_per_tick_ * dt_s_;
  if (!lead_started_) {
    lead_theta_ = theta;
    lead_rate_rad_s_ = 0;
    lead_started_ = true;
  } else {
    constexpr double kAlpha = 0.12, kBeta = 0.0075;
    const double predicted = lead_theta_ + lead_rate_rad_s_ * tick_s;
    const double e = std::remainder(theta - predicted, kPi);  // theta is defined mod pi
    lead_theta_ = predicted + kAlpha * e;
    lead_rate_rad_s_ += kBeta * e / tick_s;
  }
  const double turn = lead_rate_rad_s_ * demod_.delay_s();
  lead_cos_ = std::cos(turn);
  lead_sin_ = std::sin(turn);
}

// Each inner sample: once the window's centre is a tick's end (delay samples after it),
// the period mean about that instant is the truth for that tick's end.  Exact: it is the
// orbit on both sides of the instant, and it needs no extrapolation (which, carrying the
// angle forward at the pattern's rate over the last tick, erred by up to 0.08 deg on the
// tick after a 1 % stiffness step, when the pattern turns fastest).  Real-time safe.
void FrontEndBoard::update_truth() {
  const std::uint64_t d = truth_window_.delay_samples(), K = static_cast<std::uint64_t>(inner_per_tick_);
  if (!truth_window_.ready() || k_ < d) return;
  const bool tick_end = (k_ - d) % K == 0;
  if (!tick_end && truth_hist_.empty()) return;
  truth_window_.evaluate(truth_omega_rad_s_);
  if (!truth_hist_.empty()) {
    if (!hist_started_) {
      hist_angle_.reset(truth_value_rad_);  // the tick-end truth's branch
      hist_started_ = true;
    }
    truth_hist_[hist_head_] = hist_angle_.update(truth_window_.phi_rad());
    hist_head_ = (hist_head_ + 1) % truth_hist_.size();
    hist_n_ = std::min(hist_n_ + 1, truth_hist_.size());
    hist_k_ = k_ - d;
  }
  if (!tick_end) return;
  truth_value_rad_ = truth_angle_.update(truth_window_.phi_rad());
  truth_a_m_ = truth_window_.a_m();
  truth_k_ = k_ - d;
  // A rotation change (between ticks: at a tick's end) keeps ideal_angle continuous, so
  // the instant's value is right on either side of it.
  truth_ideal_rad_ = rot_.ideal_angle(true_pattern_time_s());
  truth_Omega_rad_s_ = rot_.profile().rate(true_pattern_time_s());
}

void FrontEndBoard::enable_truth_history(std::size_t n) {
  truth_hist_.assign(n, 0.0);
  hist_head_ = hist_n_ = 0;
  hist_started_ = false;
}

double FrontEndBoard::true_pattern_angle_at_rad(double t_s) const {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  if (hist_n_ < 2 || !std::isfinite(t_s)) return kNaN;
  const double back = static_cast<double>(hist_k_) - t_s * cfg_.inner_rate_Hz;  // samples before the newest
  const double last = static_cast<double>(hist_n_ - 1);
  if (!(back >= -1e-6 && back <= last + 1e-6)) return kNaN;  // (the tolerance: t_s from a sample's time in s)
  const double x = std::clamp(back, 0.0, last);
  const auto j = static_cast<std::size_t>(std::min(std::floor(x), last - 1));
  const double f = x - static_cast<double>(j);
  const std::size_t n = truth_hist_.size(), newest = (hist_head_ + n - 1) % n;
  const double a = truth_hist_[(newest + n - j) % n], b = truth_hist_[(newest + 2 * n - j - 1) % n];
  return a + f * (b - a);
}

Orbit FrontEndBoard::true_orbit() const {
  const double W = Omega_rad_s();
  State w = u_;
  w[2] -= W * u_[1];
  w[3] += W * u_[0];
  return orbit(w, omega_eff_rad_s());
}

double FrontEndBoard::amplitude_m() const { return true_orbit().a_m; }

void FrontEndBoard::rebuild_plant() {
  plant_ = Plant(dev_, rot_.profile(), plant_.options());
  integ_.reset();
}

bool FrontEndBoard::add_perturbation(double dh_rel, double dalpha) {
  if (!add_anisoelastic_perturbation(dev_, dh_rel, dalpha)) return false;
  rebuild_plant();
  return true;
}

bool FrontEndBoard::set_rotation(const RotationProfile& rot) {
  const double dW = rot_.change(rot, device_time_s());
  rebuild_plant();
  keep_inertial_velocity(u_, dW, plant_.options().full_kinematics);
  return true;
}

}  // namespace gyro::fe
