#include "gyro/trim/trim.hpp"

#include <boost/math/tools/minima.hpp>
#include <cmath>
#include <sstream>

namespace gyro {

namespace {

// Unchecked core: the voltages of eqs. (32)-(34) and the resulting linear stiffness.
TrimSolution trim_at(const DeviceParams& p, double V) {
  const auto& el = p.el;
  const double c = 4.0 * el.eps0_F_per_m * el.t_m * el.g_m / (el.d_m * el.d_m * el.d_m);
  const double hc = p.h_N_per_m * std::cos(2 * p.alpha_rad);
  const double hs = p.h_N_per_m * std::sin(2 * p.alpha_rad);
  TrimSolution s;
  s.v.V_DC = V;
  // eq. (33)/(34): hd^3 cos2a / (2 eps0 t g) = 2 h cos2a / c.  Tune the stiffer axis down.
  if (hc >= 0) {
    s.v.v_xx = -V + std::sqrt(V * V + 2.0 * hc / c);
  } else {
    s.v.v_yy = -V + std::sqrt(V * V - 2.0 * hc / c);
  }
  const double A = V + s.v.v_xx, B = V + s.v.v_yy;
  // eq. (32)
  s.v.v_q = -0.25 * hs * el.d_m * el.d_m / (el.eps0_F_per_m * el.t_m * el.N * (A + B));
  s.K_total = p.K() + electrostatic_stiffness(el, s.v);
  s.k_tuned_N_per_m = 0.5 * s.K_total.trace();
  return s;
}

void check_inputs(const DeviceParams& p, double margin) {
  p.validate();
  if (!std::isfinite(margin) || margin < 0)
    throw std::invalid_argument("trim: margin_N_per_m must be finite and >= 0");
}

void refuse_if_unstable(const DeviceParams& p, const TrimSolution& s, double margin) {
  if (s.k_tuned_N_per_m > margin) return;
  std::ostringstream os;
  os << "trim refused: with h/kn = " << 100 * p.h_N_per_m / p.kn_N_per_m << " %, alpha = "
     << rad2deg(p.alpha_rad) << " deg the tuned stiffness would be " << s.k_tuned_N_per_m
     << " N/m at V_DC = " << s.v.V_DC << " V (margin " << margin
     << " N/m): the electrostatic softening needed to cancel the mismatch exceeds the "
        "suspension stiffness, so the trimmed device would be unstable (pull-in)";
  throw TrimRefused(os.str());
}

}  // namespace

TrimSolution solve_trim(const DeviceParams& p, double V_DC, double margin) {
  check_inputs(p, margin);
  if (!std::isfinite(V_DC) || V_DC < 0) throw std::invalid_argument("trim: V_DC must be finite and >= 0");
  const TrimSolution s = trim_at(p, V_DC);
  refuse_if_unstable(p, s, margin);
  return s;
}

namespace {
bool usable(const DeviceParams& p, double V_DC, double margin) {
  const auto& el = p.el;
  const auto pos = [](double v) { return v > 0 && std::isfinite(v); };
  return pos(p.m_kg) && pos(p.kn_N_per_m) && std::isfinite(p.h_N_per_m) && std::isfinite(p.alpha_rad) &&
         std::isfinite(p.xi4_N_per_m) && std::isfinite(p.perturb_h_N_per_m) && std::isfinite(p.perturb_alpha_rad) &&
         pos(el.g_m) && pos(el.d_m) && pos(el.t_m) && pos(el.N) && pos(el.eps0_F_per_m) && std::isfinite(V_DC) &&
         V_DC >= 0 && std::isfinite(margin) && margin >= 0;
}
}  // namespace

TrimStatus solve_trim_status(const DeviceParams& p, double V_DC, double margin, TrimSolution& out) noexcept {
  if (!usable(p, V_DC, margin)) return TrimStatus::BadInput;
  const TrimSolution s = trim_at(p, V_DC);
  const auto& v = s.v;
  if (!std::isfinite(v.v_xx) || !std::isfinite(v.v_yy) || !std::isfinite(v.v_q) || !s.K_total.allFinite())
    return TrimStatus::BadInput;
  out = s;
  return s.k_tuned_N_per_m > margin ? TrimStatus::Ok : TrimStatus::Refused;
}

TrimSolution solve_optimal_trim(const DeviceParams& p, double margin) {
  check_inputs(p, margin);
  const auto& el = p.el;
  const double c = 4.0 * el.eps0_F_per_m * el.t_m * el.g_m / (el.d_m * el.d_m * el.d_m);
  const double V_max = std::sqrt(p.kn_N_per_m / c);
  // trace(K) = 2 k_tuned; maximise k_tuned(V).  Unimodal on (0, V_max]: the bias term
  // grows as V^2 while the v_q^2 term falls as 1/V^2.
  const auto r = boost::math::tools::brent_find_minima(
      [&](double V) { return -trim_at(p, V).k_tuned_N_per_m; }, 1e-6 * V_max, V_max, 40);
  const TrimSolution s = trim_at(p, r.first);
  refuse_if_unstable(p, s, margin);
  return s;
}

}  // namespace gyro
