#include "gyro/runner/record_phase.hpp"

#include <pthread.h>
#include <sched.h>

#include <chrono>
#include <cmath>
#include <exception>

#include "gyro/runner/procedure.hpp"

namespace gyro {

RecordPhase::RecordPhase(double record_s, double fs_Hz) : want_(periods(record_s, fs_Hz)) {
  const auto capacity = static_cast<std::size_t>(std::ceil(record_s * fs_Hz)) + 1;
  rec_.x_m.reserve(capacity);
  rec_.y_m.reserve(capacity);
  rec_.fs_Hz = fs_Hz;
}

void RecordPhase::start() {
  rec_.x_m.clear();
  rec_.y_m.clear();
  rec_.F_N.clear();
}

bool RecordPhase::add(const Eigen::Vector2d& q_m) {
  rec_.x_m.push_back(q_m.x());  // within the capacity reserved at configure
  rec_.y_m.push_back(q_m.y());
  return static_cast<long>(rec_.x_m.size()) >= want_;
}

IdentificationJob::~IdentificationJob() {
  if (job_.valid()) job_.wait();
}

void IdentificationJob::start(const Record& r, double m_kg, double kn_nominal_N_per_m) {
  job_ = std::async(std::launch::async, [r, m_kg, kn_nominal_N_per_m] {
    // The worker must not compete with the real-time loop: drop to SCHED_OTHER (a
    // SCHED_FIFO loop's threads inherit its policy).
    sched_param sp{};
    sp.sched_priority = 0;
    pthread_setschedparam(pthread_self(), SCHED_OTHER, &sp);
    Outcome out;
    try {
      PreciseOptions opt;
      opt.estimate_rate = true;  // the device may be turning while it is calibrated
      out.id = identify_precise(r, m_kg, kn_nominal_N_per_m, opt);
      out.ok = true;
    } catch (const std::exception&) {
      out.ok = false;  // a fit that failed: the runner faults (IdentificationFailed)
    }
    return out;
  });
}

IdentificationJob::Poll IdentificationJob::poll(bool lockstep, bool& waited) {
  if (!job_.valid()) return Poll::Failed;
  if (lockstep) {
    job_.wait();
    waited = true;
  }
  if (job_.wait_for(std::chrono::seconds(0)) != std::future_status::ready) return Poll::Pending;
  const Outcome out = job_.get();
  if (!out.ok) return Poll::Failed;
  result_ = out.id;
  return Poll::Ready;
}

}  // namespace gyro
