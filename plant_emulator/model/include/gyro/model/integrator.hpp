// Accurate integration of the plant over one hold interval, with error control
// (Runge-Kutta-Fehlberg 7(8) from Boost.Odeint).  The state is scaled internally
// (positions by the gap d, velocities by d*wn) so that one absolute tolerance serves
// both; the default tolerance keeps the integration error below 1e-6 of the sensor
// noise floor of interest (1 nm) over a 10 ms record.
#pragma once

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

}  // namespace gyro
