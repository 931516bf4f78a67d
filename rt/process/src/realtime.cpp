#include "gyro/process/realtime.hpp"

#include <sched.h>
#include <sys/mman.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

namespace gyro::process {

std::int64_t mono_ns() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000LL + ts.tv_nsec;
}

double mono_s() { return 1e-9 * static_cast<double>(mono_ns()); }

double process_cpu_s() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

timespec to_timespec(std::int64_t ns) {
  return timespec{static_cast<time_t>(ns / 1'000'000'000LL), static_cast<long>(ns % 1'000'000'000LL)};
}

RealtimeSetup enter_realtime(int priority) {
  RealtimeSetup s;
  if (priority <= 0) return s;
  sched_param sp{};
  sp.sched_priority = std::min(priority, 99);
  if (sched_setscheduler(0, SCHED_FIFO, &sp) == 0) {
    s.fifo = true;
    s.sched = "fifo:" + std::to_string(sp.sched_priority);
  } else {
    s.error = std::string("SCHED_FIFO not permitted (") + std::strerror(errno) + ")";
  }
  if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) {
    s.locked = true;
    s.sched += "+mlockall";
  } else {
    s.error += (s.error.empty() ? "" : "; ") + std::string("mlockall not permitted (") + std::strerror(errno) + ")";
  }
  return s;
}

Wake sleep_until_ns(std::int64_t deadline_ns) {
  const timespec ts = to_timespec(deadline_ns);
  // clock_nanosleep returns the error number (it does not set errno); anything but EINTR
  // (EINVAL for a bad timespec) is not worth a retry.
  return clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR ? Wake::Interrupted
                                                                                : Wake::Deadline;
}

Pacer::Pacer(std::int64_t period_ns, std::int64_t resync_periods)
    : period_ns_(std::max<std::int64_t>(1, period_ns)),
      resync_ns_(std::max<std::int64_t>(1, resync_periods) * std::max<std::int64_t>(1, period_ns)) {}

double Pacer::woke(std::int64_t wake_ns) {
  const double us = 1e-3 * static_cast<double>(wake_ns - deadline_ns_);
  latency_.add(us);
  return us < 0 ? 0 : us;
}

Pacer::End Pacer::finished(std::int64_t end_ns) {
  const std::int64_t late = end_ns - deadline_ns_;
  if (late <= period_ns_) return End::OnTime;
  ++overruns_;
  if (late <= resync_ns_) return End::Overrun;
  deadline_ns_ = end_ns;  // start afresh from now
  ++resyncs_;
  return End::Resync;
}

}  // namespace gyro::process
