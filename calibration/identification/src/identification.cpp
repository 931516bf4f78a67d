#include "gyro/identification/identification.hpp"


#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <unsupported/Eigen/NonLinearOptimization>  // MINPACK LM
#include <unsupported/Eigen/MatrixFunctions>
#include <unsupported/Eigen/NumericalDiff>

#include "gyro/model/device.hpp"
#include "gyro/identification/spectrum.hpp"

namespace gyro {

void Record::validate() const {
  if (!(fs_Hz > 0) || !std::isfinite(fs_Hz)) throw std::invalid_argument("record: fs_Hz must be > 0");
  if (x_m.size() != y_m.size()) throw std::invalid_argument("record: x and y differ in length");
  if (x_m.size() < 64) throw std::invalid_argument("record: too short to identify (< 64 samples)");
  if (!F_N.empty() && F_N.size() != x_m.size())
    throw std::invalid_argument("record: force history length differs from the samples");
  for (std::size_t k = 0; k < x_m.size(); ++k)
    if (!std::isfinite(x_m[k]) || !std::isfinite(y_m[k]))
      throw std::invalid_argument("record: non-finite sample at index " + std::to_string(k));
  if (!std::isfinite(omega_rad_per_s)) throw std::invalid_argument("record: rate not finite");
}

double pca_alpha(const std::vector<double>& x, const std::vector<double>& y) {
  // eq. (17): unbiased covariance with the n(n-1) normalisation.
  const double n = static_cast<double>(x.size());
  double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
  for (std::size_t k = 0; k < x.size(); ++k) {
    sx += x[k];
    sy += y[k];
    sxx += x[k] * x[k];
    syy += y[k] * y[k];
    sxy += x[k] * y[k];
  }
  Eigen::Matrix2d S;
  S(0, 0) = (n * sxx - sx * sx) / (n * (n - 1));
  S(1, 1) = (n * syy - sy * sy) / (n * (n - 1));
  S(0, 1) = S(1, 0) = (n * sxy - sx * sy) / (n * (n - 1));
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(S);
  // Either eigenvector designates a principal axis (eq. 20); the ambiguity of eq. (26) is
  // resolved by folding into (-pi/4, pi/4].
  const Eigen::Vector2d e = es.eigenvectors().col(1);
  double a = std::atan2(e.y(), e.x());
  while (a > kPi / 4) a -= kPi / 2;
  while (a <= -kPi / 4) a += kPi / 2;
  return a;
}

namespace {

void principal_coordinates(const Record& r, double alpha, std::vector<double>& q1,
                           std::vector<double>& q2) {
  const double c = std::cos(alpha), s = std::sin(alpha);
  q1.resize(r.size());
  q2.resize(r.size());
  for (std::size_t k = 0; k < r.size(); ++k) {
    q1[k] = c * r.x_m[k] + s * r.y_m[k];
    q2[k] = -s * r.x_m[k] + c * r.y_m[k];
  }
}

Identified from_frequencies(double m, double w1, double w2, double alpha, const char* method) {
  Identified id;
  id.method = method;
  id.alpha_rad = alpha;
  id.omega_q1 = w1;
  id.omega_q2 = w2;
  id.h_N_per_m = 0.5 * m * (w1 * w1 - w2 * w2);   // eq. (25)
  id.kn_N_per_m = 0.5 * m * (w1 * w1 + w2 * w2);
  id.Q = kInf;
  return id;
}

}  // namespace

Identified identify_paper(const Record& r, double m) {
  r.validate();
  const double alpha = pca_alpha(r.x_m, r.y_m);
  std::vector<double> q1, q2;
  principal_coordinates(r, alpha, q1, q2);
  const double w1 = 2 * kPi * largest_bin_frequency(q1, r.fs_Hz);
  const double w2 = 2 * kPi * largest_bin_frequency(q2, r.fs_Hz);
  return from_frequencies(m, w1, w2, alpha, "paper: PCA + largest FFT bin (eqs. 16-25)");
}

Identified identify_two_peak(const Record& r, double m) {
  r.validate();
  const auto peaks = largest_peaks(r.x_m, r.fs_Hz, 2);
  if (peaks.size() < 2) throw std::runtime_error("two-peak identification: fewer than two peaks in X");
  const double alpha = pca_alpha(r.x_m, r.y_m);
  return from_frequencies(m, 2 * kPi * peaks[0], 2 * kPi * peaks[1], alpha,
                          "paper: two peaks of X (eqs. 22-23)");
}

// ---------------------------------------------------------------------------------------
// Precise mode: output-error maximum likelihood.

namespace {

// Linear model of eq. (9) with isotropic damping D = (wn / Q) I and constant rotation
// Omega (Coriolis + centrifugal), discretised exactly for a zero-order-hold force.
// Everything is dimensionless - positions in units of the amplitude A, velocities in
// A wn, time in 1/wn, force in m A wn^2 - so the matrix exponential is well scaled (in SI
// units the 1/m and wn^2 entries make its rounding error swamp the finite-difference
// Jacobian).
struct Discrete {
  Eigen::Matrix4d Phi;
  Eigen::Matrix<double, 4, 2> Gam;
};

Discrete discretise(const Eigen::Matrix2d& K_hat, double D_hat, double W_hat, double h_hat) {
  Eigen::Matrix<double, 6, 6> M = Eigen::Matrix<double, 6, 6>::Zero();
  M.block<2, 2>(0, 2).setIdentity();
  M.block<2, 2>(2, 0) = -K_hat + W_hat * W_hat * Eigen::Matrix2d::Identity();
  Eigen::Matrix2d J;
  J << 0, -1, 1, 0;
  M.block<2, 2>(2, 2) = -D_hat * Eigen::Matrix2d::Identity() - 2 * W_hat * J;
  M.block<2, 2>(2, 4).setIdentity();
  const Eigen::Matrix<double, 6, 6> E = (M * h_hat).exp();
  return {E.block<4, 4>(0, 0), E.block<4, 2>(0, 4)};
}

// Parameters: p = (kn/kn_nom, h/kn, alpha, 1/Q, x0/A, y0/A, vx0/(A wn), vy0/(A wn),
// Omega/wn), wn = sqrt(kn_nom / m).  The rate is a parameter only when estimated;
// otherwise the record's known rate is used.
struct Model {
  const Record& r;
  double m, kn_nom, A, wn;
  bool damping;
  bool rate = false;

  // K / (m wn^2)
  Eigen::Matrix2d K_hat(const Eigen::VectorXd& p) const {
    const double c = std::cos(2 * p[2]), s = std::sin(2 * p[2]);
    Eigen::Matrix2d Kn;
    Kn << 1 + p[1] * c, p[1] * s, p[1] * s, 1 - p[1] * c;
    return p[0] * Kn;
  }

  // Residuals (model - data) / A, x then y interleaved.
  void residuals(const Eigen::VectorXd& p, Eigen::VectorXd& out) const {
    const double W_hat = rate ? p[8] : r.omega_rad_per_s / wn;
    const Discrete dm = discretise(K_hat(p), damping ? p[3] : 0.0, W_hat, wn / r.fs_Hz);
    Eigen::Vector4d u = p.segment<4>(4);
    const std::size_t n = r.size();
    out.resize(2 * n);
    const bool forced = !r.F_N.empty();
    const double f_scale = 1.0 / (m * A * wn * wn);
    for (std::size_t k = 0; k < n; ++k) {
      out[2 * k] = u[0] - r.x_m[k] / A;
      out[2 * k + 1] = u[1] - r.y_m[k] / A;
      Eigen::Vector4d next = dm.Phi * u;
      if (forced) next += dm.Gam * (f_scale * r.F_N[k]);
      u = next;
    }
  }
};

struct LmFunctor {
  using Scalar = double;
  enum { InputsAtCompileTime = Eigen::Dynamic, ValuesAtCompileTime = Eigen::Dynamic };
  using InputType = Eigen::VectorXd;
  using ValueType = Eigen::VectorXd;
  using JacobianType = Eigen::MatrixXd;
  const Model& model;
  Eigen::VectorXd fixed;   // full parameter vector; free entries overwritten
  std::vector<int> free;   // indices of the free parameters
  int inputs() const { return static_cast<int>(free.size()); }
  int values() const { return static_cast<int>(2 * model.r.size()); }
  Eigen::VectorXd full(const Eigen::VectorXd& z) const {
    Eigen::VectorXd p = fixed;
    for (std::size_t i = 0; i < free.size(); ++i) p[free[i]] = z[i];
    return p;
  }
  int operator()(const Eigen::VectorXd& z, Eigen::VectorXd& f) const {
    model.residuals(full(z), f);
    return 0;
  }
};

// Initial state by linear least squares at fixed dynamics: the output is linear in u0
// (and affine through the known force).
void fit_initial_state(const Model& mdl, Eigen::VectorXd& p) {
  Eigen::VectorXd base = p;
  base.segment<4>(4).setZero();
  Eigen::VectorXd r0;
  mdl.residuals(base, r0);  // forced response minus data
  Eigen::MatrixXd G(r0.size(), 4);
  for (int j = 0; j < 4; ++j) {
    Eigen::VectorXd pj = base, rj;
    pj[4 + j] = 1.0;
    mdl.residuals(pj, rj);
    G.col(j) = rj - r0;
  }
  p.segment<4>(4) = G.colPivHouseholderQr().solve(-r0);
}

}  // namespace

Identified identify_precise(const Record& r, double m, double kn_nom, const PreciseOptions& opt) {
  r.validate();
  if (!(m > 0) || !(kn_nom > 0)) throw std::invalid_argument("identify_precise: m and kn_nominal must be > 0");
  // Start: PCA, then interpolated peaks of windowed, zero-padded spectra.
  const double alpha0 = pca_alpha(r.x_m, r.y_m);
  std::vector<double> q1, q2;
  principal_coordinates(r, alpha0, q1, q2);
  const double w1 = 2 * kPi * interpolated_peak_frequency(q1, r.fs_Hz);
  const double w2 = 2 * kPi * interpolated_peak_frequency(q2, r.fs_Hz);
  double A = 0;
  for (std::size_t k = 0; k < r.size(); ++k) A = std::max(A, std::hypot(r.x_m[k], r.y_m[k]));
  if (!(A > 0)) throw std::invalid_argument("record: all samples are zero");

  const Model mdl{r, m, kn_nom, A, std::sqrt(kn_nom / m), opt.estimate_damping, opt.estimate_rate};
  Eigen::VectorXd p = Eigen::VectorXd::Zero(9);
  p[8] = r.omega_rad_per_s / mdl.wn;
  const double kn0 = 0.5 * m * (w1 * w1 + w2 * w2);
  p[0] = kn0 / kn_nom;
  p[1] = (w1 * w1 - w2 * w2) / (w1 * w1 + w2 * w2);
  p[2] = alpha0;
  p[3] = 0.0;
  fit_initial_state(mdl, p);

  LmFunctor f{mdl, p, {}};
  for (int i = 0; i < 8; ++i)
    if (i != 3 || opt.estimate_damping) f.free.push_back(i);
  if (opt.estimate_rate) f.free.push_back(8);
  Eigen::VectorXd z(f.free.size());
  for (std::size_t i = 0; i < f.free.size(); ++i) z[i] = p[f.free[i]];

  Eigen::NumericalDiff<LmFunctor, Eigen::Central> nd(f);
  Eigen::LevenbergMarquardt<Eigen::NumericalDiff<LmFunctor, Eigen::Central>> lm(nd);
  lm.parameters.maxfev = opt.max_iterations * static_cast<int>(2 * z.size() + 1);
  lm.parameters.xtol = 1e-14;
  lm.parameters.ftol = 1e-14;
  lm.minimize(z);
  p = f.full(z);

  Eigen::VectorXd res;
  mdl.residuals(p, res);
  Identified id;
  id.method = "precise: output-error ML fit (ZOH-exact linear model), PCA/FFT start";
  id.kn_N_per_m = kn_nom * p[0];
  id.h_N_per_m = id.kn_N_per_m * p[1];
  double a = p[2];
  // Keep the paper's (-pi/4, pi/4] convention: (alpha + pi/2, -h) is the same stiffness.
  while (a > kPi / 4) { a -= kPi / 2; id.h_N_per_m = -id.h_N_per_m; }
  while (a <= -kPi / 4) { a += kPi / 2; id.h_N_per_m = -id.h_N_per_m; }
  id.alpha_rad = a;
  id.Q = (opt.estimate_damping && p[3] > 0) ? 1.0 / p[3] : kInf;
  id.omega_q1 = std::sqrt((id.kn_N_per_m + id.h_N_per_m) / m);
  id.omega_q2 = std::sqrt((id.kn_N_per_m - id.h_N_per_m) / m);
  id.iterations = static_cast<int>(lm.iter);
  id.omega_rad_per_s = opt.estimate_rate ? p[8] * mdl.wn : r.omega_rad_per_s;
  id.rms_residual_m = A * std::sqrt(res.squaredNorm() / static_cast<double>(res.size()));
  return id;
}

Crlb crlb(const TrueRecordSpec& s) {
  Record r;
  r.fs_Hz = s.fs_Hz;
  r.x_m.assign(s.n_samples, 0.0);
  r.y_m.assign(s.n_samples, 0.0);
  const double wn = std::sqrt(s.kn_N_per_m / s.m_kg);
  const double A = s.u0.head<2>().norm() > 0 ? s.u0.head<2>().norm() : 1e-7;
  const Model mdl{r, s.m_kg, s.kn_N_per_m, A, wn, s.damping_estimated};
  Eigen::VectorXd p(9);
  p << 1.0, s.h_N_per_m / s.kn_N_per_m, s.alpha_rad, std::isinf(s.Q) ? 0.0 : 1.0 / s.Q,
      s.u0[0] / A, s.u0[1] / A, s.u0[2] / (A * wn), s.u0[3] / (A * wn), 0.0;
  std::vector<int> idx;
  for (int i = 0; i < 8; ++i)
    if (i != 3 || s.damping_estimated) idx.push_back(i);
  // Jacobian of the noise-free output (in units of A) by central differences.
  Eigen::MatrixXd J(2 * s.n_samples, idx.size());
  for (std::size_t j = 0; j < idx.size(); ++j) {
    const double step = 1e-6 * std::max(1e-3, std::abs(p[idx[j]]));
    Eigen::VectorXd pp = p, pm = p, rp, rm;
    pp[idx[j]] += step;
    pm[idx[j]] -= step;
    mdl.residuals(pp, rp);
    mdl.residuals(pm, rm);
    J.col(j) = (rp - rm) / (2 * step);
  }
  const double sigma = s.noise_m / A;
  const Eigen::MatrixXd Fisher = J.transpose() * J / (sigma * sigma);
  const Eigen::MatrixXd C = Fisher.inverse();
  Crlb out;
  out.kn_rel = std::sqrt(C(0, 0));
  out.h_rel = std::sqrt(C(1, 1));
  out.alpha_rad = std::sqrt(C(2, 2));
  return out;
}

}  // namespace gyro
