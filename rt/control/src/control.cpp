#include "gyro/control/control.hpp"

#include <algorithm>
#include <cmath>

namespace gyro {

ControlStatus force_to_feedback_voltages(const ElectrodeGeometry& el, const DriveVoltages& ff,
                                         const Eigen::Vector2d& F, double& v_x, double& v_y) {
  // F = 4 eps0 t / d^2 [[g A, -N d vq], [-N d vq, g B]] (v_x, v_y)  =>  exact inverse.
  const double A = ff.V_DC + ff.v_xx, B = ff.V_DC + ff.v_yy, g = el.g_m, d = el.d_m;
  const double Nd = el.N * d * ff.v_q;
  const double det = g * g * A * B - Nd * Nd;
  if (!(std::abs(det) > 1e-12 * g * g) || !F.allFinite()) {
    v_x = v_y = 0;
    return ControlStatus::Singular;
  }
  const double s = d * d / (4.0 * el.eps0_F_per_m * el.t_m * det);
  v_x = s * (g * B * F.x() + Nd * F.y());
  v_y = s * (Nd * F.x() + g * A * F.y());
  return ControlStatus::Ok;
}

ControlStatus DualStageController::update(const State& u, DriveVoltages& out,
                                          const Eigen::Vector2d& extra) {
  out = cfg_.feedforward;
  out.v_x = out.v_y = 0;
  const bool any_extra = extra.x() != 0 || extra.y() != 0;
  if (!cfg_.feedback && !any_extra) return ControlStatus::Ok;
  if (!u.allFinite()) return ControlStatus::Singular;
  const Eigen::Vector2d F = (cfg_.feedback ? cfg_.quadrature.force(u) : Eigen::Vector2d::Zero()) + extra;
  double vx = 0, vy = 0;
  const ControlStatus st = force_to_feedback_voltages(cfg_.el, cfg_.feedforward, F, vx, vy);
  if (st != ControlStatus::Ok) return st;
  const double lim = cfg_.v_feedback_max_V;
  const bool sat = std::abs(vx) > lim || std::abs(vy) > lim;
  out.v_x = std::clamp(vx, -lim, lim);
  out.v_y = std::clamp(vy, -lim, lim);
  if (sat) {
    ++saturations_;
    return ControlStatus::Saturated;
  }
  return ControlStatus::Ok;
}

}  // namespace gyro
