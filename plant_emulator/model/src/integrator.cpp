#include "gyro/model/integrator.hpp"

#include <array>
#include <boost/numeric/odeint.hpp>

namespace gyro {

const char* to_string(StepStatus s) {
  switch (s) {
    case StepStatus::Ok: return "ok";
    case StepStatus::PullIn: return "pull-in";
    case StepStatus::NonFinite: return "non-finite";
  }
  return "?";
}

namespace odeint = boost::numeric::odeint;
using Scaled = std::array<double, 4>;

StepStatus Integrator::advance(const Plant& plant, State& u, double t0, double dt,
                               const PlantInput& in) {
  if (!u.allFinite()) return StepStatus::NonFinite;
  if (!plant.in_gap(u)) return StepStatus::PullIn;
  const double L = plant.params().el.d_m;
  const double V = L * plant.params().omega_n();
  Scaled s{u[0] / L, u[1] / L, u[2] / V, u[3] / V};
  bool left_gap = false;
  auto rhs = [&](const Scaled& z, Scaled& dz, double t) {
    State w(z[0] * L, z[1] * L, z[2] * V, z[3] * V);
    if (!plant.in_gap(w)) {  // keep the stepper finite; the step is flagged below
      left_gap = true;
      dz = {0, 0, 0, 0};
      return;
    }
    const State d = plant.derivatives(t, w, in);
    dz = {d[0] / L, d[1] / L, d[2] / V, d[3] / V};
  };
  auto stepper = odeint::make_controlled(opt_.abs_tol, opt_.rel_tol,
                                         odeint::runge_kutta_fehlberg78<Scaled>());
  // First step: a small fraction of a cycle; the controller grows it.
  double h = (h_ > 0) ? h_ : std::min(dt, 0.05 / plant.params().omega_n());
  double t = t0;
  const double t_end = t0 + dt;
  for (int guard = 0; t < t_end && guard < 10000000; ++guard) {
    const bool clipped = t + h >= t_end;
    double h_step = clipped ? t_end - t : h;
    left_gap = false;  // only an accepted step that left the gap counts
    if (stepper.try_step(rhs, s, t, h_step) == odeint::success) {
      ++steps_;
      if (left_gap) break;
      // A step clipped to the interval end says nothing about the natural step size.
      h = clipped ? std::max(h, h_step) : h_step;
      if (clipped) t = t_end;
    } else {
      h = h_step;  // rejected: try_step shrank it
    }
  }
  h_ = h;
  u << s[0] * L, s[1] * L, s[2] * V, s[3] * V;
  if (left_gap || !plant.in_gap(u)) return StepStatus::PullIn;
  if (!u.allFinite()) return StepStatus::NonFinite;
  return StepStatus::Ok;
}

bool ExponentialIntegrator::stale(const Eigen::Matrix4d& A, double w, double h) const {
  if (!have_ || std::abs(h - P_.h_s()) > 1e-9 * h) return true;
  // In units where velocities are scaled by w: stiffness/m by 1/w, damping and rotation as is.
  const Eigen::Matrix4d dA = A - A_;
  const double moved = std::max(dA.block<2, 2>(2, 0).cwiseAbs().maxCoeff() / w,
                                dA.block<2, 2>(2, 2).cwiseAbs().maxCoeff());
  return moved > opt_.relinearise_rel * w;
}

StepStatus ExponentialIntegrator::advance(const Plant& plant, State& u, double t0, double dt,
                                          const PlantInput& in) {
  if (!u.allFinite()) return StepStatus::NonFinite;
  if (!plant.in_gap(u)) return StepStatus::PullIn;
  const MotionCoefficients& c = plant.coefficients();
  const double W = plant.rotation().rate(t0);
  const Eigen::Matrix2d Ke = plant.options().electrostatics
                                 ? electrostatic_stiffness_at_rest(plant.params().el, in.V)
                                 : Eigen::Matrix2d::Zero();
  const Eigen::Matrix4d A = linear_system(c, W, plant.options().full_kinematics, Ke);
  const double w = linear_frequency_scale(c, W);
  const int nsub = std::max(1, static_cast<int>(std::ceil(w * dt / opt_.max_step_rad)));
  const double h = dt / nsub;
  if (stale(A, w, h)) {
    A_ = A;
    P_.set(A_, w, h);
    have_ = true;
    ++exponentials_;
  }
  // Whatever the exponential does not carry, exactly (the terms of Plant::derivatives,
  // motion.hpp, less the linear part A): the electrodes beyond their stiffness at rest, the
  // extensions, a rate that changes within the interval, and what a skipped
  // relinearisation left (A - A_).
  const bool full = plant.options().full_kinematics;
  const bool rate_varies = !plant.rotation().is_constant();
  const bool relinearised = (A - A_).isZero(0.0);
  const Eigen::Matrix<double, 2, 4> dA = (A - A_).block<2, 4>(2, 0);
  const FrameRate frame_in_A{W, 0.0};
  const double inv_m = 1.0 / c.m_kg;
  const auto remainder = [&](double t, const State& z) -> Eigen::Vector2d {
    const Eigen::Vector2d q = z.head<2>(), v = z.tail<2>();
    Eigen::Vector2d a = (plant.applied_force_N(q, in) + Ke * q) * inv_m;
    if (c.has_extensions()) a += extension_acceleration(c, t, q, v);
    if (rate_varies)
      a += frame_acceleration(plant.frame(t), full, q, v) - frame_acceleration(frame_in_A, full, q, v);
    if (!relinearised) a += dA * z;
    return a;
  };
  double t = t0;
  for (int s = 0; s < nsub; ++s, t += h) {
    lawson_rk4_step<true>(P_, u, t, remainder);
    ++steps_;
    if (!plant.in_gap(u)) return u.allFinite() ? StepStatus::PullIn : StepStatus::NonFinite;
  }
  return StepStatus::Ok;
}

}  // namespace gyro
