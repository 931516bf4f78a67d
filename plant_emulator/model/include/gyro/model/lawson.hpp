// Exact propagation of the linear part and integrating-factor (Lawson) Runge-Kutta 4 for
// the rest.  For u' = A u + N(t, u), RK4 is applied to w = exp(-A t) u: the linear motion is
// exact (a matrix exponential), and the error scales with the small remainder N instead
// of with the oscillation itself.  The discrepancy fit and ExponentialIntegrator use it;
// each supplies its own remainder (motion.hpp defines the terms).
#pragma once

#include <Eigen/Dense>

namespace gyro {

// exp(A h/2) and exp(A h) for a fixed step h.
class LinearPropagator {
 public:
  // w_scale: frequency scale of A (rad/s).  In SI units A mixes w^2 ~ 4e9 with 1 and the
  // Pade/squaring of exp() loses ~1e-9 per step; with velocities in units of w the
  // exponential is accurate to rounding.
  void set(const Eigen::Matrix4d& A, double w_scale_rad_per_s, double h_s);
  const Eigen::Matrix4d& half() const { return E1_; }
  const Eigen::Matrix4d& full() const { return E2_; }
  double h_s() const { return h_; }

 private:
  Eigen::Matrix4d E1_ = Eigen::Matrix4d::Identity(), E2_ = Eigen::Matrix4d::Identity();
  double h_ = 0;
};

// One Lawson RK4 step of u' = A u + (0, 0, a(t, u)) over P.h_s(), where a(t, u) returns the
// remainder acceleration (Eigen::Vector2d).  The remainder acts on the velocities only, so
// E (0, 0, a) = E.rightCols<2>() a; which form GCC compiles faster depends on the caller
// (measured: columns for ExponentialIntegrator, 1.2 against 1.8 ms for the 10 ms bench
// case; full 4-vectors for the discrepancy fit, 7.7 against 10.4 s CPU on the 0.2 s
// record), hence the switch.  Same arithmetic either way.
template <bool kVelocityColumns = false, class Remainder>
inline void lawson_rk4_step(const LinearPropagator& P, Eigen::Vector4d& u, double t, Remainder&& a) {
  const double h = P.h_s();
  const Eigen::Matrix4d& E1 = P.half();
  const Eigen::Matrix4d& E2 = P.full();
  const auto lift = [](const Eigen::Vector2d& acc) {
    Eigen::Vector4d z;
    z << 0, 0, acc;
    return z;
  };
  if constexpr (kVelocityColumns) {
    const auto E1v = E1.rightCols<2>();
    const auto E2v = E2.rightCols<2>();
    const Eigen::Vector2d k1 = a(t, u);
    const Eigen::Vector4d u2 = E1 * (u + 0.5 * h * lift(k1));
    const Eigen::Vector2d k2 = a(t + 0.5 * h, u2);
    const Eigen::Vector4d u3 = E1 * u + 0.5 * h * lift(k2);
    const Eigen::Vector2d k3 = a(t + 0.5 * h, u3);
    const Eigen::Vector4d E2u = E2 * u;
    const Eigen::Vector4d u4 = E2u + h * (E1v * k3);
    const Eigen::Vector2d k4 = a(t + h, u4);
    u = E2u + (h / 6.0) * (E2v * k1 + 2.0 * (E1v * (k2 + k3)) + lift(k4));
  } else {
    const Eigen::Vector4d k1 = lift(a(t, u));
    const Eigen::Vector4d u2 = E1 * (u + 0.5 * h * k1);
    const Eigen::Vector4d k2 = lift(a(t + 0.5 * h, u2));
    const Eigen::Vector4d u3 = E1 * u + 0.5 * h * k2;
    const Eigen::Vector4d k3 = lift(a(t + 0.5 * h, u3));
    const Eigen::Vector4d E2u = E2 * u;
    const Eigen::Vector4d u4 = E2u + h * (E1 * k3);
    const Eigen::Vector4d k4 = lift(a(t + h, u4));
    u = E2u + (h / 6.0) * (E2 * k1 + 2.0 * (E1 * (k2 + k3)) + k4);
  }
}

}  // namespace gyro
