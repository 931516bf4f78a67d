#include "gyro/model/device.hpp"

#include "gyro/model/motion.hpp"

#include <stdexcept>

namespace gyro {

namespace {
void require(bool ok, const std::string& field, const std::string& why) {
  if (!ok) throw std::invalid_argument(field + ": " + why);
}
bool finite(double v) { return std::isfinite(v); }
}  // namespace

DeviceParams paper_device(double h_rel, double alpha_deg) {
  DeviceParams p;
  p.h_N_per_m = h_rel * p.kn_N_per_m;
  p.alpha_rad = deg2rad(alpha_deg);
  return p;
}

Eigen::Matrix2d anisoelastic(double h, double alpha_rad) {
  const double c = std::cos(2 * alpha_rad), s = std::sin(2 * alpha_rad);
  Eigen::Matrix2d Kn;
  Kn << h * c, h * s, h * s, -h * c;
  return Kn;
}

void DeviceParams::set_Q(double Q) {
  if (!(Q > 0)) throw std::invalid_argument("Q: must be > 0 (got " + std::to_string(Q) + ")");
  const double tau = std::isinf(Q) ? kInf : 2.0 * Q / omega_n();
  tau1_s = tau2_s = tau;
  theta_tau_rad = 0.0;
}

double DeviceParams::Q() const {
  const double rate = 0.5 * (1.0 / tau1_s + 1.0 / tau2_s);  // mean of 1/tau
  if (rate == 0.0) return kInf;
  return omega_n() / (2.0 * rate);
}

void DeviceParams::set_xi(double xi1, double xi2, double xi3, double xi4) {
  kn_N_per_m = xi1;
  h_N_per_m = std::hypot(xi2, xi3);
  alpha_rad = 0.5 * std::atan2(xi3, xi2);
  xi4_N_per_m = xi4;
}

Eigen::Matrix2d DeviceParams::K(double t_s) const {
  Eigen::Matrix2d K = anisoelastic(h_N_per_m, alpha_rad) +
                      anisoelastic(perturb_h_N_per_m, perturb_alpha_rad);
  K(0, 1) += xi4_N_per_m;
  K(1, 0) -= xi4_N_per_m;
  const double kn_t = kn_N_per_m * (1.0 + dkn_per_s * t_s);
  K(0, 0) += kn_t;
  K(1, 1) += kn_t;
  return K;
}

Eigen::Matrix2d DeviceParams::D() const { return damping_matrix(tau1_s, tau2_s, theta_tau_rad); }

bool add_anisoelastic_perturbation(DeviceParams& p, double dh_rel, double dalpha) {
  if (!std::isfinite(dh_rel) || !std::isfinite(dalpha)) return false;
  DeviceParams q = p;
  const double dh = dh_rel * q.kn_N_per_m;
  const double c = q.perturb_h_N_per_m * std::cos(2 * q.perturb_alpha_rad) + dh * std::cos(2 * dalpha);
  const double s = q.perturb_h_N_per_m * std::sin(2 * q.perturb_alpha_rad) + dh * std::sin(2 * dalpha);
  q.perturb_h_N_per_m = std::hypot(c, s);
  q.perturb_alpha_rad = 0.5 * std::atan2(s, c);
  const Eigen::Matrix2d K = q.K(0.0);
  const Eigen::Matrix2d Ks = 0.5 * (K + K.transpose());
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(Ks);
  if (!(es.eigenvalues().minCoeff() > 0)) return false;
  try {
    q.validate();
  } catch (const std::invalid_argument&) {
    return false;
  }
  p = q;
  return true;
}

void DeviceParams::validate() const {
  require(finite(m_kg) && m_kg > 0, "m_kg", "mass must be finite and > 0");
  require(finite(kn_N_per_m) && kn_N_per_m > 0, "kn_N_per_m", "stiffness must be finite and > 0");
  require(finite(h_N_per_m), "h_N_per_m", "must be finite");
  require(std::abs(h_N_per_m) < kn_N_per_m, "h_N_per_m",
          "|h| must be below kn, otherwise a principal stiffness is <= 0");
  require(finite(alpha_rad), "alpha", "must be finite");
  require(finite(xi4_N_per_m), "xi4_N_per_m", "must be finite");
  require(finite(perturb_h_N_per_m), "perturb_h", "must be finite");
  require(finite(perturb_alpha_rad), "perturb_alpha", "must be finite");
  require(!std::isnan(tau1_s) && tau1_s > 0, "tau1_s", "must be > 0 (inf: undamped)");
  require(!std::isnan(tau2_s) && tau2_s > 0, "tau2_s", "must be > 0 (inf: undamped)");
  require(finite(theta_tau_rad), "theta_tau", "must be finite");
  require(finite(k3_N_per_m3), "k3_N_per_m3", "must be finite");
  require(finite(dkn_per_s), "dkn_per_s", "must be finite");
  require(finite(mu_per_m2) && mu_per_m2 >= 0, "mu_per_m2", "must be finite and >= 0");
  require(finite(el.g_m) && el.g_m > 0, "g_m", "plate overlap must be finite and > 0");
  require(finite(el.d_m) && el.d_m > 0, "d_m", "gap must be finite and > 0");
  require(finite(el.t_m) && el.t_m > 0, "t_m", "thickness must be finite and > 0");
  require(finite(el.N) && el.N > 0, "N", "electrode set count must be finite and > 0");
  require(finite(el.eps0_F_per_m) && el.eps0_F_per_m > 0, "eps0_F_per_m",
          "permittivity must be finite and > 0");
}

}  // namespace gyro
