#include "gyro/discrepancy/discrepancy.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <future>
#include <map>
#include <mutex>
#include <sstream>
#include <unsupported/Eigen/NonLinearOptimization>

#include "gyro/identification/identification.hpp"
#include "gyro/model/lawson.hpp"
#include "gyro/model/motion.hpp"

namespace gyro {

const char* to_string(Extension e) {
  switch (e) {
    case Extension::Anisodamping: return "anisodamping";
    case Extension::CubicStiffness: return "cubic_stiffness";
    case Extension::StiffnessDrift: return "stiffness_drift";
    case Extension::NonlinearDamping: return "nonlinear_damping";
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

bool simulate_model(const MeasuredRecord& r, const NominalDevice& dev, const ModelParams& p,
                    std::size_t n, std::vector<double>& xo, std::vector<double>& yo) {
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

namespace {

// ---- the fit's parameter vector ---------------------------------------------------
// theta (dimensionless, O(1) effect on the output over the fitted span T):
//   0 kn (relative), 1-2 h cos2a, h sin2a (relative to kn), 3 mean decay rate,
//   4-5 decay-rate mismatch (cos, sin 2 theta_tau), 6 k3, 7 dkn_per_s, 8 mu, 9-12 u0.
constexpr int kTheta = 13;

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
  return p;
}

std::vector<int> free_indices(ExtensionSet ext) {
  std::vector<int> f = {0, 1, 2, 3};
  if (ext.has(Extension::Anisodamping)) { f.push_back(4); f.push_back(5); }
  if (ext.has(Extension::CubicStiffness)) f.push_back(6);
  if (ext.has(Extension::StiffnessDrift)) f.push_back(7);
  if (ext.has(Extension::NonlinearDamping)) f.push_back(8);
  for (int i = 9; i < 13; ++i) f.push_back(i);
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
  return p;
}

struct Residuals {
  using Scalar = double;
  enum { InputsAtCompileTime = Eigen::Dynamic, ValuesAtCompileTime = Eigen::Dynamic };
  using InputType = Eigen::VectorXd;
  using ValueType = Eigen::VectorXd;
  using JacobianType = Eigen::MatrixXd;

  const MeasuredRecord& r;
  const NominalDevice& dev;
  Scales s;
  Eigen::Matrix<double, kTheta, 1> fixed;
  std::vector<int> free;
  std::size_t n;
  mutable std::vector<double> xs, ys;
  mutable long evaluations = 0;

  int inputs() const { return static_cast<int>(free.size()); }
  int values() const { return static_cast<int>(2 * n); }
  Eigen::Matrix<double, kTheta, 1> full(const Eigen::VectorXd& z) const {
    auto th = fixed;
    for (std::size_t i = 0; i < free.size(); ++i) th[free[i]] = z[static_cast<Eigen::Index>(i)];
    return th;
  }
  int operator()(const Eigen::VectorXd& z, Eigen::VectorXd& f) const {
    ++evaluations;
    simulate_model(r, dev, from_theta(full(z), s), n, xs, ys);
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
    for (Eigen::Index j = 0; j < z.size(); ++j) {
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
    return std::array<double, 12>{q.kn_N_per_m, q.h_N_per_m, q.alpha_rad, q.tau1_s, q.tau2_s,
                                  q.theta_tau_rad, q.k3_N_per_m3, q.dkn_per_s, q.mu_per_m2,
                                  q.u0[0], q.u0[1], q.Q(dev.m_kg)};
  };
  const auto base = field(p);
  Eigen::MatrixXd G(12, z.size());
  for (Eigen::Index j = 0; j < z.size(); ++j) {
    const double step = 1e-6 * std::max(1.0, std::abs(z[j]));
    Eigen::VectorXd zj = z;
    zj[j] += step;
    const auto fj = field(from_theta(res.full(zj), res.s));
    for (int i = 0; i < 12; ++i) G(i, j) = (fj[static_cast<std::size_t>(i)] - base[static_cast<std::size_t>(i)]) / step;
  }
  const Eigen::MatrixXd CP = G * C * G.transpose();
  std::array<double, 12> sd{};
  for (int i = 0; i < 12; ++i) sd[static_cast<std::size_t>(i)] = std::sqrt(std::max(0.0, CP(i, i)));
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
  return sigma;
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
    Residuals res{r, dev, scales_for(r, dev, p, ns), {}, free, ns, {}, {}, 0};
    res.fixed = to_theta(p, res.s);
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
    }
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
  // counts.  The paper's model is fitted with continuation only.
  CandidateFit fit_candidate(const Job& job) {
    CandidateFit c;
    c.ext = job.ext;
    c.train = fit_model(r_, dev_, job.ext, job.start, an_.n_train, opt_.fit);
    if (job.added) {
      FitOptions warm = opt_.fit;
      warm.stages = {1.0};
      const FitResult w = fit_model(r_, dev_, job.ext, job.start, an_.n_train, warm);
      if (w.ok && (!c.train.ok || w.sse_m2 <= c.train.sse_m2)) c.train = w;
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
  double done_ = 0, total_ = 1 + kExtensionCount + 3 + 2;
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
      if (c.train.ok && (!best || c.train.bic < best->train.bic)) best = &c;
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
  an.causes = sel.require_holdout_gain(sel.backward(sel.forward(ExtensionSet{})));
  an.chosen = sel.at(an.causes);
  an.gain = an.nominal.rms_holdout_m / an.chosen.rms_holdout_m;
  fit_whole_record(r, dev, opt, an, sel);
  compute_signatures(r, an);
  if (progress) progress(1.0, "done: causes " + an.causes.str());
  return an;
}

}  // namespace gyro
