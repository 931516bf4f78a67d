#include "gyro/discrepancy/discrepancy.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <future>
#include <iomanip>
#include <map>
#include <mutex>
#include <sstream>
#include <unsupported/Eigen/NonLinearOptimization>

#include "gyro/identification/identification.hpp"
#include "gyro/identification/spectrum.hpp"
#include "gyro/model/lawson.hpp"
#include "gyro/model/motion.hpp"

namespace gyro {

const char* to_string(Extension e) {
  switch (e) {
    case Extension::Anisodamping: return "anisodamping";
    case Extension::CubicStiffness: return "cubic_stiffness";
    case Extension::StiffnessDrift: return "stiffness_drift";
    case Extension::NonlinearDamping: return "nonlinear_damping";
    case Extension::ReadoutOffset: return "readout_offset";
    case Extension::PickoffMismatch: return "pickoff_mismatch";
  }
  return "?";
}

std::optional<Extension> extension_from_string(std::string_view s) {
  for (Extension e : kAllExtensions)
    if (s == to_string(e)) return e;
  return std::nullopt;
}

std::vector<std::string> ExtensionSet::names() const {
  std::vector<std::string> v;
  for (Extension e : kAllExtensions)
    if (has(e)) v.emplace_back(to_string(e));
  return v;
}

std::string ExtensionSet::str() const {
  if (empty()) return "none";
  std::string s;
  for (const auto& n : names()) s += (s.empty() ? "" : "+") + n;
  return s;
}

double ModelParams::Q(double m_kg) const {
  const double rate = 1.0 / tau1_s + 1.0 / tau2_s;  // = wn / Q
  if (!(rate != 0)) return kInf;
  return std::sqrt(kn_N_per_m / m_kg) / rate;
}

namespace {

using Vec4 = Eigen::Vector4d;

// Exact propagators over a sub-step hs at rate W, recomputed only when (hs, W) change.
struct CachedPropagator {
  double h = -1, W = 0;
  LinearPropagator P;
  void update(const MotionCoefficients& c, double h_new, double W_new) {
    // Sample times read from a file or a bus carry rounding (ns ticks, decimal digits):
    // steps equal to 1e-9 are one step, so the exponential is computed once per record.
    if (std::abs(h_new - h) <= 1e-9 * h && W_new == W) return;
    h = h_new;
    W = W_new;
    P.set(linear_system(c, W, true), linear_frequency_scale(c, W), h);
  }
};

bool all_zero(const ElectrodeVoltages& V) {
  for (int i = 0; i < 4; ++i)
    if (V.Vx[i] != 0 || V.Vy[i] != 0) return false;
  return true;
}

// Clamps a drive to the limit the front end / emulator applies.
ElectrodeVoltages clamped(const ElectrodeVoltages& V, double lim) {
  ElectrodeVoltages o = V;
  for (int i = 0; i < 4; ++i) {
    o.Vx[i] = std::clamp(o.Vx[i], -lim, lim);
    o.Vy[i] = std::clamp(o.Vy[i], -lim, lim);
  }
  return o;
}

}  // namespace

DeviceParams ModelParams::device(const NominalDevice& dev) const {
  DeviceParams d;
  d.m_kg = dev.m_kg;
  d.el = dev.el;
  d.kn_N_per_m = kn_N_per_m;
  d.h_N_per_m = h_N_per_m;
  d.alpha_rad = alpha_rad;
  d.tau1_s = tau1_s;
  d.tau2_s = tau2_s;
  d.theta_tau_rad = theta_tau_rad;
  d.k3_N_per_m3 = k3_N_per_m3;
  d.dkn_per_s = dkn_per_s;
  d.mu_per_m2 = mu_per_m2;
  return d;
}

namespace {

// The motion alone (x, y of the mass), before the read-out chain.
bool simulate_motion(const MeasuredRecord& r, const NominalDevice& dev, const ModelParams& p, std::size_t n,
                     std::vector<double>& xo, std::vector<double>& yo) {
  n = std::min(n, r.size());
  xo.assign(n, std::numeric_limits<double>::quiet_NaN());
  yo.assign(n, std::numeric_limits<double>::quiet_NaN());
  if (n == 0) return true;
  // The equations are gyro_model's (motion.hpp); the rate is held over each sample
  // interval (the record's omega, zero-order hold), so the linear part including the
  // frame terms is time-invariant per interval and propagated exactly.
  const MotionCoefficients c = motion_coefficients(p.device(dev));
  const bool extended = c.has_extensions();
  const double wn = std::sqrt(std::abs(p.kn_N_per_m) / dev.m_kg);
  const double d = dev.el.d_m;
  CachedPropagator P;
  Vec4 u = p.u0;
  ElectrodeVoltages Vk{};
  const bool lim = std::isfinite(dev.voltage_limit_V);
  for (std::size_t k = 0;; ++k) {
    if (!u.allFinite() || std::abs(u[0]) >= d || std::abs(u[1]) >= d) return false;
    xo[k] = u[0];
    yo[k] = u[1];
    if (k + 1 >= n) break;
    const double t0 = r.t_s[k], h = r.t_s[k + 1] - t0;
    const bool driven = r.driven() && !all_zero(r.V[k]);
    if (driven) Vk = lim ? clamped(r.V[k], dev.voltage_limit_V) : r.V[k];
    // Sub-steps of at most 0.25 rad of the natural frequency for the remainder.
    const int nsub = (extended || driven) ? std::max(1, static_cast<int>(std::ceil(wn * h / 0.25))) : 1;
    const double hs = h / nsub;
    P.update(c, hs, r.omega(k));
    if (!extended && !driven) {
      u = P.P.full() * u;  // the paper's model on a free interval: exact
      continue;
    }
    // The remainder: the extension terms and the electrode force (0 V: none).
    const auto remainder = [&](double t, const Vec4& w) -> Eigen::Vector2d {
      const Eigen::Vector2d q = w.head<2>();
      Eigen::Vector2d a = extended ? extension_acceleration(c, t, q, w.tail<2>()) : Eigen::Vector2d::Zero();
      if (driven) a += electrostatic_force(dev.el, q, Vk) / c.m_kg;
      return a;
    };
    double t = t0;
    for (int s = 0; s < nsub; ++s, t += hs) lawson_rk4_step(P.P, u, t, remainder);
  }
  return true;
}

// The read-out chain on motion outputs (x, y) -> what the electronics record; the
// identity costs nothing.  NaN stays NaN.
void apply_readout(const ModelParams& p, const std::vector<double>& x, const std::vector<double>& y,
                   std::vector<double>& xo, std::vector<double>& yo) {
  const std::size_t n = x.size();
  xo.resize(n);
  yo.resize(n);
  if (p.offset_x_m == 0 && p.offset_y_m == 0 && p.gain_y == 1 && p.skew_rad == 0) {
    std::copy(x.begin(), x.end(), xo.begin());
    std::copy(y.begin(), y.end(), yo.begin());
    return;
  }
  const double gc = p.gain_y * std::cos(p.skew_rad), gs = p.gain_y * std::sin(p.skew_rad);
  for (std::size_t k = 0; k < n; ++k) {
    const double xk = x[k], yk = y[k];
    xo[k] = xk + p.offset_x_m;
    yo[k] = gc * yk + gs * xk + p.offset_y_m;
  }
}

}  // namespace

bool simulate_model(const MeasuredRecord& r, const NominalDevice& dev, const ModelParams& p, std::size_t n,
                    std::vector<double>& xo, std::vector<double>& yo) {
  std::vector<double> x, y;
  const bool ok = simulate_motion(r, dev, p, n, x, y);
  apply_readout(p, x, y, xo, yo);
  return ok;
}

namespace {

// ---- the fit's parameter vector ---------------------------------------------------
// theta (dimensionless, O(1) effect on the output over the fitted span T):
//   0 kn (relative), 1-2 h cos2a, h sin2a (relative to kn), 3 mean decay rate,
//   4-5 decay-rate mismatch (cos, sin 2 theta_tau), 6 k3, 7 dkn_per_s, 8 mu, 9-12 u0,
//   13-14 read-out offsets (relative to the amplitude), 15 gain_y - 1, 16 skew (rad).
// 0..12 move the motion; 13..16 only the output map (no new simulation for them).
constexpr int kTheta = 17;
constexpr int kMotionTheta = 13;

// The stiffness and damping parameters are the *effective* ones over the fitted span (at
// its mean r^2 and mean time), so that k3, dkn and mu change the shape of the response, not
// its mean frequency or decay: without this, kn and k3 (or Q and mu) form a narrow valley
// the optimiser crawls along.
struct Scales {
  double kn_ref, m, wn, T, A;
  double s_k, s_d, s_k3, s_dkn, s_mu;
  double r2_mean = 0, t_mid = 0;
  double kn_factor(double dkn) const { return 1.0 + dkn * t_mid; }
  double cubic_shift(double k3) const { return 1.5 * k3 * r2_mean; }  // (3/4) k3 A^2, A^2 = 2 <r^2>
  double damp_factor(double mu) const { return 1.0 + mu * r2_mean; }
};

Scales scales_for(const MeasuredRecord& r, const NominalDevice& dev, const ModelParams& p, std::size_t n) {
  Scales s;
  s.kn_ref = p.kn_N_per_m > 0 ? p.kn_N_per_m : dev.kn_N_per_m;
  s.m = dev.m_kg;
  s.wn = std::sqrt(s.kn_ref / s.m);
  s.T = std::max(r.t_s[n - 1] - r.t_s[0], 1e-9);
  double A = 0;
  for (std::size_t k = 0; k < n; ++k) A = std::max(A, std::hypot(r.x_m[k], r.y_m[k]));
  s.A = A > 0 ? A : 1e-9;
  double r2 = 0, tm = 0;
  for (std::size_t k = 0; k < n; ++k) {
    r2 += r.x_m[k] * r.x_m[k] + r.y_m[k] * r.y_m[k];
    tm += r.t_s[k];
  }
  s.r2_mean = r2 / static_cast<double>(n);
  s.t_mid = tm / static_cast<double>(n);
  s.s_k = 2.0 / (s.wn * s.T);                 // one radian of phase over T
  s.s_d = 2.0 / s.T;                          // one e-fold of amplitude over T
  s.s_k3 = s.kn_ref * (8.0 / 3.0) * s.s_k / (s.A * s.A);  // (3/8) k3 A^2/kn frequency shift
  s.s_dkn = 4.0 / (s.wn * s.T * s.T);         // phase w dkn T^2 / 4
  // mu r^2 scales the damping: one e-fold from mu A^2 dbar T / 2 (dbar at least 1/T).
  const double dbar = std::max(std::abs(1.0 / p.tau1_s + 1.0 / p.tau2_s), 1.0 / s.T);
  s.s_mu = s.s_d / (dbar * s.A * s.A);
  return s;
}

Eigen::Matrix<double, kTheta, 1> to_theta(const ModelParams& p, const Scales& s) {
  Eigen::Matrix<double, kTheta, 1> th;
  const double kn_eff = p.kn_N_per_m * s.kn_factor(p.dkn_per_s) + s.cubic_shift(p.k3_N_per_m3);
  th[0] = (kn_eff / s.kn_ref - 1.0) / s.s_k;
  th[1] = p.h_N_per_m * std::cos(2 * p.alpha_rad) / s.kn_ref / s.s_k;
  th[2] = p.h_N_per_m * std::sin(2 * p.alpha_rad) / s.kn_ref / s.s_k;
  const double df = s.damp_factor(p.mu_per_m2);
  const double l1 = 2.0 / p.tau1_s * df, l2 = 2.0 / p.tau2_s * df;
  const double dbar = 0.5 * (l1 + l2), rho = 0.5 * (l1 - l2);
  th[3] = dbar / s.s_d;
  th[4] = rho * std::cos(2 * p.theta_tau_rad) / s.s_d;
  th[5] = rho * std::sin(2 * p.theta_tau_rad) / s.s_d;
  th[6] = p.k3_N_per_m3 / s.s_k3;
  th[7] = p.dkn_per_s / s.s_dkn;
  th[8] = p.mu_per_m2 / s.s_mu;
  th[9] = p.u0[0] / s.A;
  th[10] = p.u0[1] / s.A;
  th[11] = p.u0[2] / (s.A * s.wn);
  th[12] = p.u0[3] / (s.A * s.wn);
  th[13] = p.offset_x_m / s.A;
  th[14] = p.offset_y_m / s.A;
  th[15] = p.gain_y - 1.0;
  th[16] = p.skew_rad;
  return th;
}

ModelParams from_theta(const Eigen::Matrix<double, kTheta, 1>& th, const Scales& s) {
  ModelParams p;
  p.k3_N_per_m3 = s.s_k3 * th[6];
  p.dkn_per_s = s.s_dkn * th[7];
  p.mu_per_m2 = s.s_mu * th[8];
  p.kn_N_per_m = (s.kn_ref * (1.0 + s.s_k * th[0]) - s.cubic_shift(p.k3_N_per_m3)) / s.kn_factor(p.dkn_per_s);
  const double xi2 = s.kn_ref * s.s_k * th[1], xi3 = s.kn_ref * s.s_k * th[2];
  p.h_N_per_m = std::hypot(xi2, xi3);
  p.alpha_rad = 0.5 * std::atan2(xi3, xi2);
  // Keep the paper's (-pi/4, pi/4] convention ((alpha + pi/2, -h) is the same stiffness).
  while (p.alpha_rad > kPi / 4) { p.alpha_rad -= kPi / 2; p.h_N_per_m = -p.h_N_per_m; }
  while (p.alpha_rad <= -kPi / 4) { p.alpha_rad += kPi / 2; p.h_N_per_m = -p.h_N_per_m; }
  const double df = s.damp_factor(p.mu_per_m2);
  const double dbar = s.s_d * th[3] / df;
  const double dc = s.s_d * th[4] / df, ds = s.s_d * th[5] / df;
  const double rho = std::hypot(dc, ds);
  // Canonical: tau1 <= tau2 (lambda1 = dbar + rho along theta_tau).
  p.theta_tau_rad = rho > 0 ? 0.5 * std::atan2(ds, dc) : 0.0;
  const double l1 = dbar + rho, l2 = dbar - rho;
  p.tau1_s = l1 != 0 ? 2.0 / l1 : kInf;
  p.tau2_s = l2 != 0 ? 2.0 / l2 : kInf;
  p.u0 << s.A * th[9], s.A * th[10], s.A * s.wn * th[11], s.A * s.wn * th[12];
  p.offset_x_m = s.A * th[13];
  p.offset_y_m = s.A * th[14];
  p.gain_y = 1.0 + th[15];
  p.skew_rad = th[16];
  return p;
}

std::vector<int> free_indices(ExtensionSet ext) {
  std::vector<int> f = {0, 1, 2, 3};
  if (ext.has(Extension::Anisodamping)) { f.push_back(4); f.push_back(5); }
  if (ext.has(Extension::CubicStiffness)) f.push_back(6);
  if (ext.has(Extension::StiffnessDrift)) f.push_back(7);
  if (ext.has(Extension::NonlinearDamping)) f.push_back(8);
  for (int i = 9; i < 13; ++i) f.push_back(i);
  if (ext.has(Extension::ReadoutOffset)) { f.push_back(13); f.push_back(14); }
  if (ext.has(Extension::PickoffMismatch)) { f.push_back(15); f.push_back(16); }
  return f;
}

// Parameters of extensions not in `ext` at their paper's-model values.
ModelParams restrict_to(ModelParams p, ExtensionSet ext) {
  if (!ext.has(Extension::Anisodamping)) {
    const double mean = 0.5 * (1.0 / p.tau1_s + 1.0 / p.tau2_s);  // keeps dbar
    p.tau1_s = p.tau2_s = mean != 0 ? 1.0 / mean : kInf;
    p.theta_tau_rad = 0;
  }
  if (!ext.has(Extension::CubicStiffness)) p.k3_N_per_m3 = 0;
  if (!ext.has(Extension::StiffnessDrift)) p.dkn_per_s = 0;
  if (!ext.has(Extension::NonlinearDamping)) p.mu_per_m2 = 0;
  if (!ext.has(Extension::ReadoutOffset)) p.offset_x_m = p.offset_y_m = 0;
  if (!ext.has(Extension::PickoffMismatch)) { p.gain_y = 1; p.skew_rad = 0; }
  return p;
}

struct Residuals {
  using Scalar = double;
  enum { InputsAtCompileTime = Eigen::Dynamic, ValuesAtCompileTime = Eigen::Dynamic };
  using InputType = Eigen::VectorXd;
  using ValueType = Eigen::VectorXd;
  using JacobianType = Eigen::MatrixXd;

  Residuals(const MeasuredRecord& r_, const NominalDevice& dev_, const Scales& s_, std::vector<int> free_,
            std::size_t n_, const ModelParams& at)
      : r(r_), dev(dev_), s(s_), fixed(to_theta(at, s_)), free(std::move(free_)), n(n_) {}

  const MeasuredRecord& r;
  const NominalDevice& dev;
  Scales s;
  Eigen::Matrix<double, kTheta, 1> fixed;  // theta at `at`; the free entries are z's
  std::vector<int> free;
  std::size_t n;
  mutable std::vector<double> xs, ys;
  mutable long evaluations = 0;
  // The motion of the last evaluation: a step in a read-out parameter alone re-maps it
  // instead of simulating again.
  mutable std::vector<double> xm, ym;
  mutable Eigen::Matrix<double, kMotionTheta, 1> motion_of{};
  mutable bool have_motion = false;

  int inputs() const { return static_cast<int>(free.size()); }
  int values() const { return static_cast<int>(2 * n); }
  Eigen::Matrix<double, kTheta, 1> full(const Eigen::VectorXd& z) const {
    auto th = fixed;
    for (std::size_t i = 0; i < free.size(); ++i) th[free[i]] = z[static_cast<Eigen::Index>(i)];
    return th;
  }
  int operator()(const Eigen::VectorXd& z, Eigen::VectorXd& f) const {
    ++evaluations;
    const auto th = full(z);
    const ModelParams p = from_theta(th, s);
    if (!have_motion || th.head<kMotionTheta>() != motion_of) {
      simulate_motion(r, dev, p, n, xm, ym);
      motion_of = th.head<kMotionTheta>();
      have_motion = true;
    }
    apply_readout(p, xm, ym, xs, ys);
    f.resize(static_cast<Eigen::Index>(2 * n));
    const double iA = 1.0 / s.A;
    for (std::size_t k = 0; k < n; ++k) {
      // A model that left the gap or blew up: a large, finite misfit the optimiser backs off from.
      const bool bad = !std::isfinite(xs[k]) || !std::isfinite(ys[k]);
      f[static_cast<Eigen::Index>(2 * k)] = bad ? 10.0 : (xs[k] - r.x_m[k]) * iA;
      f[static_cast<Eigen::Index>(2 * k + 1)] = bad ? 10.0 : (ys[k] - r.y_m[k]) * iA;
    }
    return 0;
  }
  // Forward differences with steps fixed in the scaled parameters (each is O(1) over the
  // span): a step relative to |theta| would vanish for a parameter near zero and leave
  // only rounding in the difference.
  int df(const Eigen::VectorXd& z, Eigen::MatrixXd& J) const {
    Eigen::VectorXd f0, f1;
    (*this)(z, f0);
    J.resize(f0.size(), z.size());
    // The read-out columns first, while the cached motion is still z's.
    std::vector<Eigen::Index> order;
    for (int pass = 0; pass < 2; ++pass)
      for (Eigen::Index j = 0; j < z.size(); ++j)
        if ((free[static_cast<std::size_t>(j)] >= kMotionTheta) == (pass == 0)) order.push_back(j);
    for (Eigen::Index j : order) {
      Eigen::VectorXd zj = z;
      const double h = 1e-6 * std::max(1.0, std::abs(z[j]));
      zj[j] += h;
      (*this)(zj, f1);
      J.col(j) = (f1 - f0) / h;
    }
    return 0;
  }
};

double sse_of(const MeasuredRecord& r, const std::vector<double>& x, const std::vector<double>& y,
              std::size_t a, std::size_t b) {
  double s = 0;
  for (std::size_t k = a; k < b; ++k) {
    const double ex = x[k] - r.x_m[k], ey = y[k] - r.y_m[k];
    if (!std::isfinite(ex) || !std::isfinite(ey)) return kInf;
    s += ex * ex + ey * ey;
  }
  return s;
}

}  // namespace

namespace {

// Continuation: from a span of ~40 cycles, growing 1.6-fold, so that each stage starts
// well inside the basin of its optimum (the phase predicted from the previous span is off
// by far less than a radian at the end of the next).  The first span reaches 40 cycles
// past the start of the motion (a log may begin at rest, before the calibration deflects
// the mass): a span at rest fixes nothing.
std::vector<double> continuation_stages(const MeasuredRecord& r, const NominalDevice& dev, const ModelParams& p,
                                        std::size_t n) {
  std::vector<double> stages;
  const double wn = std::sqrt(std::max(p.kn_N_per_m, 1e-30) / dev.m_kg);
  double peak = 0;
  for (std::size_t k = 0; k < n; ++k) peak = std::max(peak, std::hypot(r.x_m[k], r.y_m[k]));
  std::size_t k0 = 0;
  while (k0 < n && std::hypot(r.x_m[k0], r.y_m[k0]) < 0.1 * peak) ++k0;
  const double T = r.t_s[n - 1] - r.t_s[0];
  const double t_first = std::min(T, r.t_s[std::min(k0, n - 1)] - r.t_s[0] + 40 * 2 * kPi / wn);
  for (double f = std::max(t_first / std::max(T, 1e-12), 1e-3); f < 1.0; f *= 1.6) stages.push_back(f);
  stages.push_back(1.0);
  return stages;
}

// 1-sigma uncertainty at the optimum z: Gauss-Newton covariance, in physical units via the
// parameter map's local derivative (differences of from_theta, the delta method).
ModelParams parameter_sigma(const Residuals& res, const Eigen::VectorXd& z, const ModelParams& p,
                            const NominalDevice& dev) {
  Eigen::VectorXd f0;
  res(z, f0);
  const double dof = std::max<double>(1.0, static_cast<double>(f0.size()) - static_cast<double>(z.size()));
  const double s2 = f0.squaredNorm() / dof;
  Eigen::MatrixXd J;
  res.df(z, J);
  const Eigen::MatrixXd C = (J.transpose() * J).ldlt().solve(Eigen::MatrixXd::Identity(z.size(), z.size())) * s2;
  const auto field = [&](const ModelParams& q) {
    return std::array<double, 16>{q.kn_N_per_m, q.h_N_per_m, q.alpha_rad, q.tau1_s, q.tau2_s,
                                  q.theta_tau_rad, q.k3_N_per_m3, q.dkn_per_s, q.mu_per_m2,
                                  q.u0[0], q.u0[1], q.Q(dev.m_kg), q.offset_x_m, q.offset_y_m,
                                  q.gain_y, q.skew_rad};
  };
  const auto base = field(p);
  Eigen::MatrixXd G(16, z.size());
  for (Eigen::Index j = 0; j < z.size(); ++j) {
    const double step = 1e-6 * std::max(1.0, std::abs(z[j]));
    Eigen::VectorXd zj = z;
    zj[j] += step;
    const auto fj = field(from_theta(res.full(zj), res.s));
    for (int i = 0; i < 16; ++i) G(i, j) = (fj[static_cast<std::size_t>(i)] - base[static_cast<std::size_t>(i)]) / step;
  }
  const Eigen::MatrixXd CP = G * C * G.transpose();
  std::array<double, 16> sd{};
  for (int i = 0; i < 16; ++i) sd[static_cast<std::size_t>(i)] = std::sqrt(std::max(0.0, CP(i, i)));
  ModelParams sigma;
  sigma.kn_N_per_m = sd[0];
  sigma.h_N_per_m = sd[1];
  sigma.alpha_rad = sd[2];
  sigma.tau1_s = sd[3];
  sigma.tau2_s = sd[4];
  sigma.theta_tau_rad = sd[5];
  sigma.k3_N_per_m3 = sd[6];
  sigma.dkn_per_s = sd[7];
  sigma.mu_per_m2 = sd[8];
  sigma.offset_x_m = sd[12];
  sigma.offset_y_m = sd[13];
  sigma.gain_y = sd[14];
  sigma.skew_rad = sd[15];
  return sigma;
}

// Physical bounds of a fitted model over a record whose largest deflection^2 is r2_max;
// returns "" or what is outside.
std::string bound_violation(const ModelParams& p, double r2_max) {
  std::ostringstream os;
  os.precision(4);
  if (!(p.kn_N_per_m > 0)) os << "kn = " << p.kn_N_per_m << " N/m is not a spring";
  else if (p.tau1_s < 0 || p.tau2_s < 0)
    os << "tau" << (p.tau1_s < 0 ? 1 : 2) << " = " << (p.tau1_s < 0 ? p.tau1_s : p.tau2_s)
       << " s: a negative time constant is no physical damping (the axis would gain energy)";
  else if (p.mu_per_m2 != 0 && 1 + p.mu_per_m2 * r2_max < 0)
    os << "mu = " << p.mu_per_m2 << " 1/m^2 makes the damping negative at the record's amplitude";
  else if (!(p.gain_y > 0)) os << "gain_y/x = " << p.gain_y << ": a pick-off gain must be > 0";
  else if (!(std::abs(p.skew_rad) < kPi / 4))
    os << "skew = " << rad2deg(p.skew_rad) << " deg: beyond 45 deg the y pick-off reads x";
  return os.str();
}

}  // namespace

FitResult fit_model(const MeasuredRecord& r, const NominalDevice& dev, ExtensionSet ext,
                    const ModelParams& p0, std::size_t n, const FitOptions& opt) {
  n = std::min(n, r.size());
  if (n < 16) throw RecordError(r.source + ": too few samples to fit (" + std::to_string(n) + ")");
  FitResult out;
  out.ext = ext;
  out.n_fit = n;
  ModelParams p = restrict_to(p0, ext);
  const std::vector<int> free = free_indices(ext);
  const std::vector<double> stages = opt.stages.empty() ? continuation_stages(r, dev, p, n) : opt.stages;
  for (double frac : stages) {
    const std::size_t ns = std::clamp<std::size_t>(static_cast<std::size_t>(frac * static_cast<double>(n)), 16, n);
    Residuals res(r, dev, scales_for(r, dev, p, ns), free, ns, p);
    Eigen::VectorXd z(static_cast<Eigen::Index>(free.size()));
    for (std::size_t i = 0; i < free.size(); ++i) z[static_cast<Eigen::Index>(i)] = res.fixed[free[i]];
    Eigen::LevenbergMarquardt<Residuals> lm(res);
    lm.parameters.maxfev = opt.max_iterations * static_cast<int>(z.size() + 1);
    lm.parameters.xtol = 1e-10;
    lm.parameters.ftol = 1e-12;
    lm.minimize(z);
    out.iterations += static_cast<int>(lm.iter);
    p = from_theta(res.full(z), res.s);
    if (ns == n) out.sigma = parameter_sigma(res, z, p, dev);
  }
  out.p = p;
  std::vector<double> xs, ys;
  out.ok = simulate_model(r, dev, p, n, xs, ys);
  out.sse_m2 = sse_of(r, xs, ys, 0, n);
  double r2_max = 0;
  for (std::size_t k = 0; k < n; ++k) r2_max = std::max(r2_max, r.x_m[k] * r.x_m[k] + r.y_m[k] * r.y_m[k]);
  out.bound = bound_violation(p, r2_max);
  out.physical = out.bound.empty();
  out.n_params = static_cast<int>(free.size());
  const double N = 2.0 * static_cast<double>(n);
  out.rms_m = std::sqrt(out.sse_m2 / N);
  out.bic = std::isfinite(out.sse_m2) && out.sse_m2 > 0
                ? N * std::log(out.sse_m2 / N) + out.n_params * std::log(N)
                : kInf;
  return out;
}

namespace {

// Initial state at sample 0 for fixed dynamics by linear least squares over the first n
// samples (the output is linear in u0 up to the electrodes' small nonlinearity).
void fit_u0_linear(const MeasuredRecord& r, const NominalDevice& dev, ModelParams& p, std::size_t n) {
  std::vector<double> x0, y0, xj, yj;
  ModelParams base = p;
  base.u0.setZero();
  if (!simulate_model(r, dev, base, n, x0, y0)) return;
  double A = 0;
  for (std::size_t k = 0; k < n; ++k) A = std::max(A, std::hypot(r.x_m[k], r.y_m[k]));
  if (!(A > 0)) return;
  const double wn = std::sqrt(p.kn_N_per_m / dev.m_kg);
  const std::array<double, 4> unit = {A, A, A * wn, A * wn};
  Eigen::MatrixXd G(2 * n, 4);
  Eigen::VectorXd rhs(2 * n);
  for (std::size_t k = 0; k < n; ++k) {
    rhs[static_cast<Eigen::Index>(2 * k)] = r.x_m[k] - x0[k];
    rhs[static_cast<Eigen::Index>(2 * k + 1)] = r.y_m[k] - y0[k];
  }
  for (int j = 0; j < 4; ++j) {
    ModelParams pj = base;
    pj.u0[j] = 1e-3 * unit[static_cast<std::size_t>(j)];
    if (!simulate_model(r, dev, pj, n, xj, yj)) return;
    for (std::size_t k = 0; k < n; ++k) {
      G(static_cast<Eigen::Index>(2 * k), j) = (xj[k] - x0[k]) / 1e-3;
      G(static_cast<Eigen::Index>(2 * k + 1), j) = (yj[k] - y0[k]) / 1e-3;
    }
  }
  const Eigen::Vector4d c = G.colPivHouseholderQr().solve(rhs);
  for (int j = 0; j < 4; ++j) p.u0[j] = c[j] * unit[static_cast<std::size_t>(j)];
}

}  // namespace

ModelParams initial_guess(const MeasuredRecord& r, const NominalDevice& dev) {
  ModelParams p;
  p.kn_N_per_m = dev.kn_N_per_m;
  const double wn = std::sqrt(dev.kn_N_per_m / dev.m_kg);
  // The longest stretch of free vibration (electrodes at 0 V) with uniform sampling.
  std::size_t best_a = 0, best_len = 0;
  {
    std::size_t a = 0;
    const auto free_at = [&](std::size_t k) { return !r.driven() || all_zero(r.V[k]); };
    while (a < r.size()) {
      if (!free_at(a)) { ++a; continue; }
      std::size_t b = a + 1;
      const double h0 = b < r.size() ? r.t_s[b] - r.t_s[a] : 0;
      while (b < r.size() && free_at(b) && std::abs((r.t_s[b] - r.t_s[b - 1]) - h0) <= 1e-6 * h0) ++b;
      if (b - a > best_len) { best_len = b - a; best_a = a; }
      a = b;
    }
  }
  // Skip the part at rest (a settle phase before a release): start at the first sample
  // with motion above a tenth of the stretch's peak.
  double peak = 0;
  for (std::size_t k = best_a; k < best_a + best_len; ++k) peak = std::max(peak, std::hypot(r.x_m[k], r.y_m[k]));
  while (best_len > 0 && std::hypot(r.x_m[best_a], r.y_m[best_a]) < 0.1 * peak) { ++best_a; --best_len; }
  // At most ~400 cycles: enough for a start, cheap.
  const double fs = best_len > 1 ? 1.0 / (r.t_s[best_a + 1] - r.t_s[best_a]) : 0;
  const std::size_t cap = fs > 0 ? static_cast<std::size_t>(400 * 2 * kPi / wn * fs) : 0;
  const std::size_t len = std::min(best_len, std::max<std::size_t>(cap, 64));
  if (len >= 64 && fs > 0) {
    Record rec;
    rec.fs_Hz = fs;
    rec.x_m.assign(r.x_m.begin() + static_cast<long>(best_a), r.x_m.begin() + static_cast<long>(best_a + len));
    rec.y_m.assign(r.y_m.begin() + static_cast<long>(best_a), r.y_m.begin() + static_cast<long>(best_a + len));
    rec.omega_rad_per_s = r.omega(best_a);
    try {
      const Identified id = identify_precise(rec, dev.m_kg, dev.kn_N_per_m);
      p.kn_N_per_m = id.kn_N_per_m;
      p.h_N_per_m = id.h_N_per_m;
      p.alpha_rad = id.alpha_rad;
      if (std::isfinite(id.Q) && id.Q > 0) p.tau1_s = p.tau2_s = 2 * id.Q / std::sqrt(id.kn_N_per_m / dev.m_kg);
    } catch (const std::exception&) {
      // keep the nominal start
    }
  }
  // Initial state over the first ~40 cycles after the start of the record.
  const double T40 = 40 * 2 * kPi / std::sqrt(p.kn_N_per_m / dev.m_kg);
  std::size_t n0 = 1;
  while (n0 < r.size() && r.t_s[n0] - r.t_s[0] < std::max(T40, r.t_s[std::min(r.size() - 1, best_a + 64)] - r.t_s[0])) ++n0;
  fit_u0_linear(r, dev, p, std::max<std::size_t>(n0, 16));
  return p;
}

namespace {

// Least-squares line y = a + b x; returns b and (optionally) the rms deviation.
double slope(const std::vector<double>& x, const std::vector<double>& y, double* rms = nullptr) {
  const std::size_t n = std::min(x.size(), y.size());
  if (n < 3) { if (rms) *rms = 0; return 0; }
  double mx = 0, my = 0;
  for (std::size_t i = 0; i < n; ++i) { mx += x[i]; my += y[i]; }
  mx /= n; my /= n;
  double sxx = 0, sxy = 0;
  for (std::size_t i = 0; i < n; ++i) { sxx += (x[i] - mx) * (x[i] - mx); sxy += (x[i] - mx) * (y[i] - my); }
  const double b = sxx > 0 ? sxy / sxx : 0;
  if (rms) {
    double s = 0;
    for (std::size_t i = 0; i < n; ++i) { const double e = y[i] - my - b * (x[i] - mx); s += e * e; }
    *rms = std::sqrt(s / n);
  }
  return b;
}

}  // namespace

Signatures signatures(const std::vector<double>& t, const std::vector<double>& x,
                      const std::vector<double>& y, double f_ref, double cycles) {
  Signatures s;
  const std::size_t n = std::min({t.size(), x.size(), y.size()});
  if (n < 8 || !(f_ref > 0)) return s;
  const double fs = static_cast<double>(n - 1) / (t[n - 1] - t[0]);
  const std::size_t M = std::max<std::size_t>(8, static_cast<std::size_t>(std::lround(cycles * fs / f_ref)));
  const double w = 2 * kPi * f_ref;
  double phi_prev = 0, psi_prev = 0, tc_prev = 0;
  bool first = true;
  for (std::size_t a = 0; a + M <= n; a += M) {
    // 2x2 least squares of x and y on cos, sin at the reference frequency.
    double cc = 0, ss = 0, cs = 0, xc = 0, xs = 0, yc = 0, ys = 0;
    bool finite = true;
    for (std::size_t k = a; k < a + M; ++k) {
      const double c = std::cos(w * t[k]), sn = std::sin(w * t[k]);
      if (!std::isfinite(x[k]) || !std::isfinite(y[k])) { finite = false; break; }
      cc += c * c; ss += sn * sn; cs += c * sn;
      xc += x[k] * c; xs += x[k] * sn; yc += y[k] * c; ys += y[k] * sn;
    }
    if (!finite) break;
    const double det = cc * ss - cs * cs;
    if (!(std::abs(det) > 0)) break;
    // x = ax cos + bx sin = Re(X e^{iwt}) with X = ax - i bx.
    const double ax = (xc * ss - xs * cs) / det, bx = (xs * cc - xc * cs) / det;
    const double ay = (yc * ss - ys * cs) / det, by = (ys * cc - yc * cs) / det;
    const std::complex<double> X(ax, -bx), Y(ay, -by);
    const double S = std::norm(X) + std::norm(Y);
    const std::complex<double> XY = std::conj(X) * Y;
    const double ab = -XY.imag();
    double phi = 0.5 * std::atan2(2 * XY.real(), std::norm(X) - std::norm(Y));
    if (!first) {  // unwrap mod pi
      while (phi - phi_prev > kPi / 2) phi -= kPi;
      while (phi - phi_prev < -kPi / 2) phi += kPi;
    }
    const double a2 = 0.5 * (S + std::sqrt(std::max(0.0, S * S - 4 * ab * ab)));
    const double amaj = std::sqrt(std::max(a2, 0.0));
    const std::complex<double> Zm = X * std::cos(phi) + Y * std::sin(phi);
    double psi = std::arg(Zm);
    const double tc = 0.5 * (t[a] + t[a + M - 1]);
    double f = f_ref;
    if (!first) {
      while (psi - psi_prev > kPi) psi -= 2 * kPi;
      while (psi - psi_prev < -kPi) psi += 2 * kPi;
      f = f_ref + (psi - psi_prev) / (2 * kPi * (tc - tc_prev));
    }
    s.t_s.push_back(tc);
    s.amplitude_m.push_back(std::sqrt(S));
    s.phi_rad.push_back(phi);
    s.quadrature_m.push_back(amaj > 0 ? ab / amaj : 0.0);
    s.freq_Hz.push_back(f);
    phi_prev = phi;
    psi_prev = psi;
    tc_prev = tc;
    first = false;
  }
  // The first window has no frequency of its own: take its neighbour's.
  if (s.freq_Hz.size() > 1) s.freq_Hz[0] = s.freq_Hz[1];
  return s;
}

namespace {

void summarize(const Signatures& s, double& curv, double& dfdA2, double& dfdt, double& phir, double& quadr) {
  std::vector<double> lnA, A2;
  for (double a : s.amplitude_m) { lnA.push_back(std::log(std::max(a, 1e-30))); A2.push_back(a * a * 1e12); }
  slope(s.t_s, lnA, &curv);
  dfdA2 = slope(A2, s.freq_Hz);
  dfdt = slope(s.t_s, s.freq_Hz);
  phir = rad2deg(slope(s.t_s, s.phi_rad));
  std::vector<double> qn;
  for (double q : s.quadrature_m) qn.push_back(q * 1e9);
  quadr = slope(s.t_s, qn);
}

}  // namespace

namespace {

// What a record must have to be fitted at all (RecordError otherwise); fills the record's
// size, rate and the training split.  Returns the record's length in nominal cycles.
double check_fittable(const MeasuredRecord& r, const NominalDevice& dev, const AnalysisOptions& opt, Analysis& an) {
  r.validate();
  if (!(dev.m_kg > 0) || !(dev.kn_N_per_m > 0)) throw RecordError("nominal device: mass and stiffness must be > 0");
  an.dev = dev;
  an.n = r.size();
  an.fs_Hz = r.mean_rate_Hz();
  const double wn_nom = std::sqrt(dev.kn_N_per_m / dev.m_kg);
  const double cycles = an.n > 1 ? (r.t_s.back() - r.t_s.front()) * wn_nom / (2 * kPi) : 0;
  if (an.n < 200 || cycles < 50)
    throw RecordError(r.source + ": record too short to fit: " + std::to_string(an.n) + " samples, " +
                      std::to_string(static_cast<long>(cycles)) + " cycles of the nominal " +
                      std::to_string(static_cast<long>(wn_nom / (2 * kPi))) +
                      " Hz (need at least 200 samples and 50 cycles)");
  if (an.fs_Hz < 2.5 * wn_nom / (2 * kPi))
    throw RecordError(r.source + ": sampled at " + std::to_string(static_cast<long>(an.fs_Hz)) +
                      " Hz, below 2.5 x the nominal natural frequency");
  double peak = 0;
  for (std::size_t k = 0; k < an.n; ++k) peak = std::max(peak, std::hypot(r.x_m[k], r.y_m[k]));
  if (!(peak > 0)) throw RecordError(r.source + ": no motion in the record (x and y are all zero)");
  if (peak >= dev.el.d_m) throw RecordError(r.source + ": deflection beyond the electrode gap d = " + std::to_string(dev.el.d_m) + " m");
  an.n_train = std::max<std::size_t>(100, static_cast<std::size_t>(opt.train_fraction * static_cast<double>(an.n)));
  if (an.n_train >= an.n) an.n_train = an.n - 1;
  return cycles;
}

std::string describe(const CandidateFit& c) {
  std::ostringstream os;
  os.precision(4);
  os << c.ext.str() << ": BIC " << std::fixed << c.train.bic << ", training rms " << c.train.rms_m * 1e9
     << " nm, held-out rms " << c.rms_holdout_m * 1e9 << " nm";
  return os.str();
}

// The model selection: every candidate fitted (on the training part) once, by its
// extension set; forward steps, backward steps and the held-out test read from it.
class Selection {
 public:
  struct Job {
    ExtensionSet ext;
    ModelParams start;
    std::optional<Extension> added;  // the extension new to this candidate (none: the paper's)
  };

  Selection(const MeasuredRecord& r, const NominalDevice& dev, const AnalysisOptions& opt, Analysis& an,
            const Progress& progress)
      : r_(r), dev_(dev), opt_(opt), an_(an), progress_(progress) {}

  const CandidateFit& at(ExtensionSet e) { return cache_[e.bits]; }
  bool has(ExtensionSet e) const { return cache_.count(e.bits) != 0; }

  // Progress: each fit counts one unit; the total is an estimate (selection may stop early).
  void report(const std::string& what) {
    std::lock_guard<std::mutex> lk(mu_);
    done_ += 1;
    if (progress_) progress_(std::min(0.99, done_ / total_), what);
  }
  void expect_more(double fits) { total_ = done_ + fits; }

  // Fits a batch of candidates, two at a time when allowed.
  void fit_batch(const std::vector<Job>& jobs) {
    std::vector<CandidateFit> out(jobs.size());
    if (opt_.threads && jobs.size() > 1) {
      for (std::size_t i = 0; i < jobs.size(); i += 2) {
        auto f1 = std::async(std::launch::async, [&, i] { return fit_candidate(jobs[i]); });
        if (i + 1 < jobs.size()) out[i + 1] = fit_candidate(jobs[i + 1]);
        out[i] = f1.get();
      }
    } else {
      for (std::size_t i = 0; i < jobs.size(); ++i) out[i] = fit_candidate(jobs[i]);
    }
    for (const auto& c : out) {
      cache_[c.ext.bits] = c;
      an_.candidates.push_back(c);
      if (c.train.ok && !c.train.physical) {
        an_.rejected.push_back({c.ext, c.train.bound});
        an_.log.push_back("reject " + c.ext.str() + ": " + c.train.bound);
      }
    }
  }
  // A candidate that may stand: it fitted, stayed finite and is physical.
  bool usable(ExtensionSet e) const {
    const auto it = cache_.find(e.bits);
    return it != cache_.end() && it->second.train.ok && it->second.train.physical;
  }

  ExtensionSet forward(ExtensionSet cur);
  ExtensionSet backward(ExtensionSet cur);
  ExtensionSet require_holdout_gain(ExtensionSet cur);

 private:
  double holdout_rms(const FitResult& f) const {
    std::vector<double> xs, ys;
    simulate_model(r_, dev_, f.p, an_.n, xs, ys);
    return std::sqrt(sse_of(r_, xs, ys, an_.n_train, an_.n) / (2.0 * static_cast<double>(an_.n - an_.n_train)));
  }

  // A candidate that adds an extension is fitted twice from the model it extends: with
  // continuation from a short span (the added effect is then picked up while the phase is
  // still in the basin) and warm (one stage over the whole training span); the better fit
  // counts.  The paper's model is fitted with continuation only.  A read-out effect leaves
  // the motion as it was, so its candidate starts in the basin: warm only.
  CandidateFit fit_candidate(const Job& job) {
    CandidateFit c;
    c.ext = job.ext;
    const bool warm_only = job.added && is_readout(*job.added);
    if (!warm_only) c.train = fit_model(r_, dev_, job.ext, job.start, an_.n_train, opt_.fit);
    if (job.added) {
      FitOptions warm = opt_.fit;
      warm.stages = {1.0};
      const FitResult w = fit_model(r_, dev_, job.ext, job.start, an_.n_train, warm);
      // A physical fit is preferred to an unphysical one, then the lower misfit.
      const auto rank = [](const FitResult& f) { return f.ok ? (f.physical ? 2 : 1) : 0; };
      if (warm_only || rank(w) > rank(c.train) || (rank(w) == rank(c.train) && w.sse_m2 <= c.train.sse_m2))
        c.train = w;
    }
    c.rms_holdout_m = c.train.ok ? holdout_rms(c.train) : kInf;
    report("fitted " + job.ext.str() + ": training rms " + std::to_string(c.train.rms_m * 1e9) +
           " nm, held-out rms " + std::to_string(c.rms_holdout_m * 1e9) + " nm");
    return c;
  }

  const MeasuredRecord& r_;
  const NominalDevice& dev_;
  const AnalysisOptions& opt_;
  Analysis& an_;
  const Progress& progress_;
  std::map<std::uint8_t, CandidateFit> cache_;
  std::mutex mu_;
  double done_ = 0, total_ = 1 + kExtensionCount + 5 + 2;
};

// Forward selection: add the extension that lowers the BIC most, while it earns its place
// (BIC lower by min_delta_bic).  Steps go by the criterion alone: with two effects, either
// one alone may predict the held-out part no better (cubic spring and drift each bend the
// frequency the wrong way); the prediction test applies to the final set.
ExtensionSet Selection::forward(ExtensionSet cur) {
  for (;;) {
    std::vector<Job> jobs;
    for (Extension e : kAllExtensions)
      if (!cur.has(e) && !has(cur.with(e))) jobs.push_back({cur.with(e), at(cur).train.p, e});
    fit_batch(jobs);
    const CandidateFit* best = nullptr;
    for (Extension e : kAllExtensions) {
      if (cur.has(e)) continue;
      const CandidateFit& c = at(cur.with(e));
      if (usable(c.ext) && (!best || c.train.bic < best->train.bic)) best = &c;
    }
    if (!best) return cur;
    const CandidateFit& now = at(cur);
    const double dbic = now.train.bic - best->train.bic;
    const double hg = now.rms_holdout_m / best->rms_holdout_m;
    std::ostringstream os;
    os.precision(3);
    os << "try " << best->ext.str() << ": BIC lower by " << std::fixed << dbic << ", held-out rms / " << hg;
    if (!(dbic > opt_.min_delta_bic)) {
      an_.log.push_back(os.str() + " -> rejected (needs BIC lower by " +
                        std::to_string(static_cast<int>(opt_.min_delta_bic)) + ")");
      return cur;
    }
    an_.log.push_back(os.str() + " -> accepted");
    cur = best->ext;
    if (cur.count() == kExtensionCount) return cur;
  }
}

// Backward steps: drop any extension that no longer earns its place in the set.
ExtensionSet Selection::backward(ExtensionSet cur) {
  for (bool changed = cur.count() > 1; changed && cur.count() > 1;) {
    changed = false;
    for (Extension e : kAllExtensions) {
      if (!cur.has(e)) continue;
      const ExtensionSet less = cur.without(e);
      if (!has(less)) fit_batch({Job{less, at(cur).train.p, std::nullopt}});
      if (!usable(less)) continue;
      const double dbic = at(less).train.bic - at(cur).train.bic;
      if (dbic <= opt_.min_delta_bic) {
        an_.log.push_back("drop " + std::string(to_string(e)) + ": the BIC rises by only " + std::to_string(dbic));
        cur = less;
        changed = true;
        break;
      }
    }
  }
  return cur;
}

// The chosen set must also predict the held-out part better than the paper's model.
ExtensionSet Selection::require_holdout_gain(ExtensionSet cur) {
  if (cur.empty()) return cur;
  const double hg = at(ExtensionSet{}).rms_holdout_m / at(cur).rms_holdout_m;
  if (hg >= opt_.min_holdout_gain) return cur;
  std::ostringstream os;
  os.precision(3);
  os << cur.str() << " lowers the BIC but predicts the held-out part only " << std::fixed << hg << "x better (needs "
     << opt_.min_holdout_gain << "x): none";
  an_.log.push_back(os.str());
  return ExtensionSet{};
}

// Whole-record fits (the reported parameters and the residual plots), the model curves
// and the signatures of data and models.
void fit_whole_record(const MeasuredRecord& r, const NominalDevice& dev, const AnalysisOptions& opt, Analysis& an,
                      Selection& sel) {
  FitOptions whole = opt.fit;
  whole.stages = {1.0};
  sel.expect_more(an.causes.empty() ? 1 : 2);
  an.nominal_full = fit_model(r, dev, ExtensionSet{}, an.nominal.train.p, an.n, whole);
  sel.report("paper's model on the whole record");
  an.extended_full = an.causes.empty() ? an.nominal_full : fit_model(r, dev, an.causes, an.chosen.train.p, an.n, whole);
  if (!an.causes.empty()) sel.report("extended model on the whole record");
  if (!an.causes.empty() && an.extended_full.ok && !an.extended_full.physical) {
    // Physical on the training part, not on the whole record: not a cause either.
    an.rejected.push_back({an.causes, "on the whole record: " + an.extended_full.bound});
    an.log.push_back("reject " + an.causes.str() + " on the whole record: " + an.extended_full.bound + ": none");
    an.causes = ExtensionSet{};
    an.chosen = an.nominal;
    an.gain = 1;
    an.extended_full = an.nominal_full;
  }
  an.noise_estimate_m = an.extended_full.rms_m;
  simulate_model(r, dev, an.nominal_full.p, an.n, an.x_nominal_m, an.y_nominal_m);
  simulate_model(r, dev, an.extended_full.p, an.n, an.x_extended_m, an.y_extended_m);
}

void compute_signatures(const MeasuredRecord& r, Analysis& an) {
  const double f_ref = std::sqrt(an.nominal_full.p.kn_N_per_m / an.dev.m_kg) / (2 * kPi);
  an.sig_data = signatures(r.t_s, r.x_m, r.y_m, f_ref);
  an.sig_nominal = signatures(r.t_s, an.x_nominal_m, an.y_nominal_m, f_ref);
  an.sig_extended = signatures(r.t_s, an.x_extended_m, an.y_extended_m, f_ref);
  auto& S = an.summary;
  summarize(an.sig_data, S.envelope_curvature_data, S.dfreq_dA2_data, S.dfreq_dt_data, S.phi_rate_data_deg_per_s,
            S.quad_rate_data_nm_per_s);
  summarize(an.sig_nominal, S.envelope_curvature_nominal, S.dfreq_dA2_nominal, S.dfreq_dt_nominal,
            S.phi_rate_nominal_deg_per_s, S.quad_rate_nominal_nm_per_s);
}


// ---- what the record can tell: the read-out effects' observability ----------------
// At the chosen model's whole-record fit, the Jacobian of the output in the chosen
// model's parameters and in the read-out ones.  A read-out parameter's 1-sigma is the
// residual variance over the part of its column that the other columns (the chosen
// model's and its effect's other parameter) cannot reproduce.
constexpr double kObservableGain = 0.01;           // 5 sigma of gain_y at most 1 %
constexpr double kObservableSkewRad = 0.5 * kPi / 180;  // ... of skew at most 0.5 deg

// Without rotation, a record tells the stiffness split only if it shows both modes.
// Released along a stiffness axis it shows one: its frequency fixes the stiffness along
// that axis, and kn and h trade along a line (the fit lands anywhere on it).  The model's
// motion projected on each stiffness axis over the record (vibration, or a static
// deflection by the electrodes, which shows that axis's stiffness too): the weaker axis
// is seen when its rms, over the record's samples, stands 20 times above the noise.
void one_mode_caveat(const MeasuredRecord& r, const NominalDevice& dev, Analysis& an) {
  for (std::size_t k = 0; k < r.size(); ++k)
    if (r.omega(k) != 0) return;  // rotation couples the modes: the pattern moves
  const ModelParams& p = an.extended_full.p;
  const MotionCoefficients c = motion_coefficients(p.device(dev));
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(c.K0_N_per_m);
  if (es.info() != Eigen::Success || !(es.eigenvalues().minCoeff() > 0)) return;
  std::vector<double> x, y;
  if (!simulate_motion(r, dev, p, an.n, x, y)) return;
  double a[2] = {0, 0};
  for (std::size_t k = 0; k < x.size(); ++k)
    for (int i = 0; i < 2; ++i) {
      const double eta = es.eigenvectors()(0, i) * x[k] + es.eigenvectors()(1, i) * y[k];
      a[i] += eta * eta;
    }
  for (double& v : a) v = std::sqrt(v / static_cast<double>(std::max<std::size_t>(x.size(), 1)));
  const double weak = std::min(a[0], a[1]), noise = an.unexplained.noise_m;
  if (!(noise > 0) || weak * std::sqrt(static_cast<double>(an.n)) > 20 * noise) return;
  const int strong = a[0] >= a[1] ? 0 : 1;
  const double f = std::sqrt(es.eigenvalues()[strong] / c.m_kg) / (2 * kPi);
  std::ostringstream os;
  os.precision(4);
  double axis = rad2deg(std::atan2(es.eigenvectors()(1, strong), es.eigenvectors()(0, strong)));
  while (axis > 90) axis -= 180;  // an axis, not a direction
  while (axis <= -90) axis += 180;
  os << "one mode only: the record shows a single mode (" << f << " Hz, along " << axis
     << " deg); the motion along the other stiffness axis, " << 1e9 * weak << " nm rms, is not above the noise. kn and h are not determined separately: the reported values reproduce that "
        "mode's frequency, and the other mode's frequency (the split) is not in the record";
  an.caveats.push_back(os.str());
}

// The reasons, in words, for a read-out effect's verdict (o's sigmas and verdict set).
std::string offset_why(const Observability& o) {
  std::ostringstream os;
  os.precision(3);
  os << (o.observable ? "observable: " : "not observable: ") << "offsets known to +-" << 1e9 * o.sigma_a
     << " nm (x), +-" << 1e9 * o.sigma_b << " nm (y) at 1 sigma: free vibration has zero mean, a constant is its own";
  return os.str();
}

std::string pickoff_why(const Observability& o, bool rotating, double sweep_deg) {
  const auto pm = [](double v, double scale, const char* unit) {
    std::ostringstream q;
    q.precision(3);
    if (std::isfinite(v)) q << "+-" << v * scale << unit;
    else q << "unbounded";
    return q.str();
  };
  const std::string sig = "gain_y/x " + pm(o.sigma_a, 1, "") + ", skew " + pm(o.sigma_b, 180 / kPi, " deg") + " at 1 sigma";
  std::ostringstream os;
  os.precision(3);
  if (o.observable) {
    os << "observable: " << sig << " (the pattern axis moves through " << sweep_deg << " deg"
       << (rotating ? " under the record's rotation)" : ")");
  } else if (!rotating) {
    os << "not observable in this record (" << sig << "): without rotation the record shows the motion along "
       << "at most the two modes' directions, and the stiffness axis, the y gain and the skew are three "
          "unknowns for those two angles: a y gain or skew only turns the apparent axes, which the fitted alpha "
          "absorbs (alpha is the axis as the pick-offs see it). A record whose pattern moves through angles "
          "(rotation, a driven record) can tell";
  } else {
    os << "not observable in this record (" << sig << "): the pattern axis moves through only " << sweep_deg
       << " deg; a y gain or skew is told from the stiffness axis only as the pattern turns through angles";
  }
  return os.str();
}

void assess_observability(const MeasuredRecord& r, const NominalDevice& dev, Analysis& an) {
  const FitResult& f = an.extended_full;
  if (!f.ok) return;
  std::vector<int> cols = free_indices(an.causes);
  for (int i = kMotionTheta; i < kTheta; ++i)
    if (std::find(cols.begin(), cols.end(), i) == cols.end()) cols.push_back(i);
  Residuals res(r, dev, scales_for(r, dev, f.p, an.n), cols, an.n, f.p);
  Eigen::VectorXd z(static_cast<Eigen::Index>(cols.size()));
  for (std::size_t i = 0; i < cols.size(); ++i) z[static_cast<Eigen::Index>(i)] = res.fixed[cols[i]];
  Eigen::MatrixXd J;
  res.df(z, J);
  Eigen::VectorXd f0;
  res(z, f0);
  const double s2 = f0.squaredNorm() / std::max(1.0, static_cast<double>(f0.size() - z.size()));
  const auto col_of = [&](int theta) {
    return static_cast<Eigen::Index>(std::find(cols.begin(), cols.end(), theta) - cols.begin());
  };
  // 1 sigma (scaled units) of theta `j` with the chosen model's own parameters and the
  // pair's other one (`mate`) as nuisance (the other read-out effect's only if chosen).
  const auto sigma_of = [&](int j, int mate) {
    std::vector<int> others = {mate};
    for (int i : free_indices(an.causes))
      if (i != j && i != mate) others.push_back(i);
    Eigen::MatrixXd M(J.rows(), static_cast<Eigen::Index>(others.size()));
    for (std::size_t i = 0; i < others.size(); ++i) M.col(static_cast<Eigen::Index>(i)) = J.col(col_of(others[i]));
    const Eigen::VectorXd c = J.col(col_of(j));
    const double info = (c - M * M.colPivHouseholderQr().solve(c)).squaredNorm();
    // Below rounding of the column itself: nothing of it is the effect's own.
    return info > 1e-20 * c.squaredNorm() && info > 0 ? std::sqrt(s2 / info) : kInf;
  };
  double sweep = 0;
  if (!an.sig_data.phi_rad.empty())
    sweep = rad2deg(*std::max_element(an.sig_data.phi_rad.begin(), an.sig_data.phi_rad.end()) -
                    *std::min_element(an.sig_data.phi_rad.begin(), an.sig_data.phi_rad.end()));
  bool rotating = false;
  for (std::size_t k = 0; k < r.size() && !rotating; ++k) rotating = r.omega(k) != 0;
  one_mode_caveat(r, dev, an);
  for (Extension e : {Extension::ReadoutOffset, Extension::PickoffMismatch}) {
    const int a = e == Extension::ReadoutOffset ? 13 : 15;
    Observability o;
    o.effect = e;
    const double sa = sigma_of(a, a + 1), sb = sigma_of(a + 1, a);
    if (e == Extension::ReadoutOffset) {
      o.sigma_a = res.s.A * sa;
      o.sigma_b = res.s.A * sb;
      o.observable = std::isfinite(sa) && std::isfinite(sb) &&
                     5 * std::max(o.sigma_a, o.sigma_b) <= std::max(an.unexplained.noise_m, 1e-15);
      o.why = offset_why(o);
    } else {
      o.sigma_a = sa;
      o.sigma_b = sb;
      o.observable = 5 * sa <= kObservableGain && 5 * sb <= kObservableSkewRad;
      o.why = pickoff_why(o, rotating, sweep);
    }
    an.observability.push_back(o);
  }
}

// ---- the unexplained excess ---------------------------------------------------------
// Periodogram (Hann) of the chosen model's residual; its floor is a running median over
// ~1 % of the band (lines and a narrow misfit are outliers to it), scaled from the median
// of x+y power (chi^2 with 4 degrees of freedom: median = 0.839 mean) to a mean.  The
// noise is the floor's power; the excess what the residual carries beyond it.
struct ResidualSpectrum {
  std::vector<double> P, floor;  // x+y power per bin (0 .. n/2) and its floor
  std::size_t lo = 1, hi = 1;    // the bins used: 1 .. K-2 (no DC, no Nyquist)
  double w2 = 0;                 // sum of the Hann window's square
};

ResidualSpectrum residual_spectrum(const std::vector<double>& rx, const std::vector<double>& ry, double fs) {
  ResidualSpectrum sp;
  const std::size_t n = rx.size();
  const Spectrum SX = amplitude_spectrum(rx, fs, true, 1), SY = amplitude_spectrum(ry, fs, true, 1);
  const std::size_t K = SX.magnitude.size();
  for (std::size_t k = 0; k < n; ++k) {
    const double w = 0.5 * (1 - std::cos(2 * kPi * static_cast<double>(k) / static_cast<double>(n - 1)));
    sp.w2 += w * w;
  }
  sp.P.resize(K);
  for (std::size_t k = 0; k < K; ++k)
    sp.P[k] = SX.magnitude[k] * SX.magnitude[k] + SY.magnitude[k] * SY.magnitude[k];
  // Running median in blocks of W/4 bins over windows of W bins.
  sp.hi = K > 2 ? K - 1 : K;
  const std::size_t W = std::max<std::size_t>(64, (sp.hi - sp.lo) / 100), step = std::max<std::size_t>(1, W / 4);
  sp.floor.assign(K, 0.0);
  std::vector<double> buf;
  for (std::size_t b = sp.lo; b < sp.hi; b += step) {
    const std::size_t c = std::min(b + step / 2, sp.hi - 1);
    const std::size_t a0 = c > sp.lo + W / 2 ? c - W / 2 : sp.lo, a1 = std::min(sp.hi, a0 + W);
    buf.assign(sp.P.begin() + static_cast<long>(a0), sp.P.begin() + static_cast<long>(a1));
    std::nth_element(buf.begin(), buf.begin() + static_cast<long>(buf.size() / 2), buf.end());
    const double med = buf[buf.size() / 2] / 0.8392;
    for (std::size_t k = b; k < std::min(b + step, sp.hi); ++k) sp.floor[k] = med;
  }
  return sp;
}

// Least-squares amplitude of a sine at f in v over the record's times.
double sine_amplitude(const std::vector<double>& t, const std::vector<double>& v, double f) {
  double cc = 0, sn2 = 0, cs = 0, vc = 0, vs = 0;
  const double w = 2 * kPi * f;
  for (std::size_t k = 0; k < v.size(); ++k) {
    const double tk = t[k] - t[0], c = std::cos(w * tk), sn = std::sin(w * tk);
    cc += c * c; sn2 += sn * sn; cs += c * sn; vc += v[k] * c; vs += v[k] * sn;
  }
  const double det = cc * sn2 - cs * cs;
  if (!(std::abs(det) > 0)) return 0.0;
  return std::hypot((vc * sn2 - vs * cs) / det, (vs * cc - vc * cs) / det);
}

// Lines: local maxima 12x above the floor (noise alone: below 1e-3 over the band), at
// most 5, strongest first; a mean beyond 6 sigma is a line at 0 Hz.
void find_lines(const MeasuredRecord& r, const std::vector<double>& rx, const std::vector<double>& ry, double mx,
                double my, const ResidualSpectrum& sp, double fs, Unexplained& u) {
  const std::size_t n = rx.size();
  const double sqn = std::sqrt(static_cast<double>(n));
  if ((std::abs(mx) * sqn > 6 * u.noise_m || std::abs(my) * sqn > 6 * u.noise_m) && std::hypot(mx, my) > 0.1 * u.noise_m)
    u.lines.push_back({0.0, mx, my});
  struct Peak { std::size_t k; double p; };
  std::vector<Peak> peaks;
  for (std::size_t k = std::max<std::size_t>(sp.lo, 3); k + 1 < sp.hi; ++k)
    if (sp.P[k] > 12 * sp.floor[k] && sp.P[k] >= sp.P[k - 1] && sp.P[k] > sp.P[k + 1]) peaks.push_back({k, sp.P[k]});
  std::sort(peaks.begin(), peaks.end(), [](const Peak& a, const Peak& b) { return a.p > b.p; });
  std::vector<std::size_t> taken;
  for (const Peak& pk : peaks) {
    if (u.lines.size() >= 5) break;
    bool near = false;
    for (std::size_t t : taken) near = near || (pk.k + 4 > t && pk.k < t + 4);
    if (near) continue;
    taken.push_back(pk.k);
    // Parabolic interpolation of ln P around the bin.
    const double a = std::log(std::max(sp.P[pk.k - 1], 1e-300)), b = std::log(sp.P[pk.k]),
                 c = std::log(std::max(sp.P[pk.k + 1], 1e-300));
    const double den = a - 2 * b + c;
    const double d = den != 0 ? std::clamp(0.5 * (a - c) / den, -0.5, 0.5) : 0.0;
    const double f = (static_cast<double>(pk.k) + d) * fs / static_cast<double>(n);
    u.lines.push_back({f, sine_amplitude(r.t_s, rx, f), sine_amplitude(r.t_s, ry, f)});
  }
}

// The residual's rms in 20 windows, and the spectrum for plots: one-sided PSD per channel
// (mean of x and y), thinned by taking each group's largest bin (lines stay visible).
void envelope_and_psd(const MeasuredRecord& r, const std::vector<double>& rx, const std::vector<double>& ry,
                      const ResidualSpectrum& sp, double fs, Unexplained& u) {
  const std::size_t n = rx.size(), M = std::max<std::size_t>(1, n / 20);
  for (std::size_t a = 0; a + M <= n; a += M) {
    double e = 0;
    for (std::size_t k = a; k < a + M; ++k) e += rx[k] * rx[k] + ry[k] * ry[k];
    u.envelope_t_s.push_back(0.5 * (r.t_s[a] + r.t_s[a + M - 1]));
    u.envelope_rms_m.push_back(std::sqrt(e / (2.0 * static_cast<double>(M))));
  }
  const double to_psd = 2.0 / (2.0 * fs * sp.w2);
  const std::size_t g = std::max<std::size_t>(1, (sp.hi - sp.lo) / 4000);
  for (std::size_t a = sp.lo; a < sp.hi; a += g) {
    double pm = 0, fl = 0;
    std::size_t km = a, cnt = 0;
    for (std::size_t k = a; k < std::min(a + g, sp.hi); ++k, ++cnt) {
      if (sp.P[k] > pm) { pm = sp.P[k]; km = k; }
      fl += sp.floor[k];
    }
    u.psd_f_Hz.push_back(static_cast<double>(km) * fs / static_cast<double>(n));
    u.psd_m2_per_Hz.push_back(pm * to_psd);
    u.floor_m2_per_Hz.push_back(fl / static_cast<double>(cnt) * to_psd);
  }
}

std::string unexplained_note(const Unexplained& u) {
  std::ostringstream os;
  os.precision(3);
  os << "residual " << 1e9 * u.rms_residual_m << " nm rms against " << 1e9 * u.noise_m
     << " nm of noise (the residual spectrum's floor)";
  if (!u.significant) return os.str() + ": the chosen model explains the record to the noise";
  os << ": " << 1e9 * u.rms_excess_m << " nm rms that no cause in the library explains";
  if (!u.lines.empty()) {
    os << "; strongest line" << (u.lines.size() > 1 ? "s" : "");
    for (std::size_t i = 0; i < std::min<std::size_t>(3, u.lines.size()); ++i)
      os << (i ? "," : "") << " " << std::fixed << std::setprecision(1) << u.lines[i].frequency_Hz << " Hz (x "
         << std::setprecision(3) << 1e9 * u.lines[i].amplitude_x_m << " nm, y " << 1e9 * u.lines[i].amplitude_y_m
         << " nm)";
  }
  if (u.envelope_rms_m.size() >= 2)
    os << std::setprecision(3) << "; residual rms " << 1e9 * u.envelope_rms_m.front()
       << " nm in the first twentieth of the record, " << 1e9 * u.envelope_rms_m.back() << " nm in the last";
  os << ". It is not assigned to any cause.";
  return os.str();
}

void assess_unexplained(const MeasuredRecord& r, Analysis& an) {
  Unexplained& u = an.unexplained;
  const std::size_t n = an.n;
  std::vector<double> rx(n), ry(n);
  double ss = 0, mx = 0, my = 0;
  for (std::size_t k = 0; k < n; ++k) {
    rx[k] = r.x_m[k] - an.x_extended_m[k];
    ry[k] = r.y_m[k] - an.y_extended_m[k];
    if (!std::isfinite(rx[k]) || !std::isfinite(ry[k])) {
      u.note = "the chosen model did not stay finite over the record: no residual to assess";
      return;
    }
    ss += rx[k] * rx[k] + ry[k] * ry[k];
    mx += rx[k];
    my += ry[k];
  }
  mx /= static_cast<double>(n);
  my /= static_cast<double>(n);
  u.rms_residual_m = std::sqrt(ss / (2.0 * static_cast<double>(n)));
  const ResidualSpectrum sp = residual_spectrum(rx, ry, an.fs_Hz);
  double fsum = 0;
  for (std::size_t k = sp.lo; k < sp.hi; ++k) fsum += sp.floor[k];
  // E|X_k|^2 = sigma^2 sum(w^2) per channel for white noise; the floor is x+y.
  const double noise2 = sp.hi > sp.lo ? fsum / static_cast<double>(sp.hi - sp.lo) / (2 * sp.w2) : 0;
  u.noise_m = std::sqrt(noise2);
  const double rms2 = u.rms_residual_m * u.rms_residual_m;
  u.rms_excess_m = std::sqrt(std::max(0.0, rms2 - noise2));
  // The excess variance relative to the noise, against the scatter of both estimates.
  const double sd = std::sqrt(1.0 / static_cast<double>(n) +
                              2.0 / static_cast<double>(std::max<std::size_t>(sp.hi - sp.lo, 1)));
  const double ratio = noise2 > 0 ? rms2 / noise2 - 1 : kInf;
  u.significant = ratio > std::max(0.1, 8 * sd);
  find_lines(r, rx, ry, mx, my, sp, an.fs_Hz, u);
  envelope_and_psd(r, rx, ry, sp, an.fs_Hz, u);
  u.note = unexplained_note(u);
}

}  // namespace

Analysis analyze_discrepancy(const MeasuredRecord& r, const NominalDevice& dev, const AnalysisOptions& opt,
                             const Progress& progress) {
  Analysis an;
  const double cycles = check_fittable(r, dev, opt, an);
  if (progress)
    progress(0.0, "start: " + std::to_string(an.n) + " samples, " + std::to_string(static_cast<long>(cycles)) + " cycles");
  Selection sel(r, dev, opt, an, progress);
  sel.fit_batch({Selection::Job{ExtensionSet{}, initial_guess(r, dev), std::nullopt}});
  an.nominal = sel.at(ExtensionSet{});
  if (!an.nominal.train.ok || !std::isfinite(an.nominal.train.sse_m2))
    throw RecordError(r.source + ": the paper's model could not be fitted to the record (the fit left the gap or "
                                 "diverged): is the nominal device right for it?");
  an.log.push_back("paper's model  " + describe(an.nominal));
  if (!an.nominal.train.physical) {
    // Nothing to fall back to: the paper's model is the reference.  Said, not hidden.
    an.log.push_back("the paper's model itself leaves the physical bounds: " + an.nominal.train.bound);
    an.caveats.push_back("the paper's model fits this record only outside the physical bounds (" +
                         an.nominal.train.bound + "): is the record driven, or the nominal device wrong?");
  }
  an.causes = sel.require_holdout_gain(sel.backward(sel.forward(ExtensionSet{})));
  an.chosen = sel.at(an.causes);
  an.gain = an.nominal.rms_holdout_m / an.chosen.rms_holdout_m;
  fit_whole_record(r, dev, opt, an, sel);
  compute_signatures(r, an);
  assess_unexplained(r, an);
  assess_observability(r, dev, an);
  if (progress) progress(1.0, "done: causes " + an.causes.str());
  return an;
}

}  // namespace gyro
