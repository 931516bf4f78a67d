// Integration of the plant over one hold interval; both integrate Plant::derivatives.
//  - Integrator: Runge-Kutta-Fehlberg 7(8) from Boost.Odeint, with error control.  The
//    state is scaled internally (positions by the gap d, velocities by d*wn) so that one
//    absolute tolerance serves both; the default tolerance keeps the integration error
//    below 1e-6 of the sensor noise floor of interest (1 nm) over a 10 ms record.  The
//    emulator's and the reference.
//  - ExponentialIntegrator: the linear part (stiffness, damping, rotation at the interval's
//    rate, the electrodes' stiffness at rest for the held voltages) propagated exactly by a
//    matrix exponential, and the remainder (electrode nonlinearity, extensions, changes of
//    the rate) by Lawson RK4 in fixed sub-steps.  The offline simulator's: a few
//    evaluations per 1 us control period instead of 13 per RKF78 step.
#pragma once

#include "gyro/model/lawson.hpp"
#include "gyro/model/plant.hpp"

namespace gyro {

enum class StepStatus { Ok, PullIn, NonFinite };
const char* to_string(StepStatus s);

struct IntegratorOptions {
  double rel_tol = 1e-11;
  double abs_tol = 1e-13;  // in units of the gap d (2e-19 m for the paper's device)
};

// Holds only the integrator's step-size memory; the state and time belong to the caller.
class Integrator {
 public:
  explicit Integrator(IntegratorOptions opt = {}) : opt_(opt) {}
  // Advance u from t0 to t0 + dt with the input held constant.  Not real-time safe in the
  // strict sense (adaptive step count) but allocation-free.
  StepStatus advance(const Plant& plant, State& u, double t0, double dt,
                     const PlantInput& in);
  void reset() { h_ = 0; }
  long steps() const { return steps_; }

 private:
  IntegratorOptions opt_;
  double h_ = 0;     // last accepted step size
  long steps_ = 0;   // accepted steps so far (for benchmarks)
};

struct ExponentialIntegratorOptions {
  double max_step_rad = 0.25;  // sub-step: at most this phase of the linear part
  // The exponential is recomputed when the linear part moves by more than this, relative
  // to its frequency (a new rate, feedback voltages); below it the change is in the
  // remainder, exactly.
  double relinearise_rel = 1e-4;
};

// Holds the exponential of the last linearisation and a step count; the state and time
// belong to the caller.  Fixed steps: real-time safe and allocation-free.
class ExponentialIntegrator {
 public:
  explicit ExponentialIntegrator(ExponentialIntegratorOptions opt = {}) : opt_(opt) {}
  StepStatus advance(const Plant& plant, State& u, double t0, double dt, const PlantInput& in);
  void reset() { have_ = false; }
  long steps() const { return steps_; }
  long exponentials() const { return exponentials_; }

 private:
  bool stale(const Eigen::Matrix4d& A, double w, double h) const;
  ExponentialIntegratorOptions opt_;
  Eigen::Matrix4d A_ = Eigen::Matrix4d::Zero();  // the linear part P_ propagates
  LinearPropagator P_;
  bool have_ = false;
  long steps_ = 0, exponentials_ = 0;
};

}  // namespace gyro
