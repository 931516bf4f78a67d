// Real-time process basics shared by gyro-rt and gyro-emulator: the monotonic clock,
// scheduling (SCHED_FIFO + mlockall), and the realtime pacing policy -- absolute
// deadlines on CLOCK_MONOTONIC, next += period, so that the loop's rate does not drift
// with the time the cycle takes or the wake-up latency.  The policy is kept apart from
// the loop body (Runner::cycle(), Emulator::tick()): the body never sleeps or reads a
// clock, the Pacer never touches the bus.
#pragma once

#include <time.h>

#include <cstdint>
#include <string>

#include "gyro/process/latency_stats.hpp"

namespace gyro::process {

// CLOCK_MONOTONIC.  Real-time safe (vDSO, no allocation).
std::int64_t mono_ns();
double mono_s();
// The process's CPU time (CLOCK_PROCESS_CPUTIME_ID, every thread), s.  Real-time safe.
double process_cpu_s();
// ns since the clock's epoch as a timespec; ns >= 0.  Real-time safe.
timespec to_timespec(std::int64_t ns);

// What enter_realtime() got; `sched` is the report string ("other", "fifo:80",
// "fifo:80+mlockall", "other+mlockall").
struct RealtimeSetup {
  bool fifo = false;
  bool locked = false;
  std::string sched = "other";
  std::string error;  // why SCHED_FIFO or mlockall was refused ("" when both worked)
};

// priority 1..99: SCHED_FIFO at that priority and mlockall(MCL_CURRENT | MCL_FUTURE), each
// when permitted (a refusal is reported, not fatal: the run goes on SCHED_OTHER, which
// the latency figures then show).  priority 0: neither.  Not real-time safe: call it once
// before the loop.
RealtimeSetup enter_realtime(int priority);

// How a sleep to the deadline ended.
enum class Wake { Deadline, Interrupted };

// Sleeps until `deadline_ns` (absolute, CLOCK_MONOTONIC; clock_nanosleep TIMER_ABSTIME).
// Interrupted: a signal arrived first (EINTR); the caller decides whether to sleep again.
// Real-time safe.
Wake sleep_until_ns(std::int64_t deadline_ns);

// The pacing arithmetic of a periodic loop, with no clock of its own (the caller passes
// times in, so tests drive it with made-up ones).  Per period:
//   advance()            the next absolute deadline (previous deadline + period);
//   woke(wake_ns)        the wake-up latency (wake - deadline), recorded in latency();
//   finished(end_ns)     the cycle's end: an overrun when it ended after the following
//                        deadline (the next period is already late); when it ended more
//                        than resync_periods periods late the loop is hopelessly
//                        behind, and the deadlines restart from end_ns (a resync) instead
//                        of racing through every missed period.
// Real-time safe: no allocation, no system calls.
class Pacer {
 public:
  explicit Pacer(std::int64_t period_ns, std::int64_t resync_periods = 100);
  void start(std::int64_t now_ns) { deadline_ns_ = now_ns; }
  std::int64_t period_ns() const { return period_ns_; }
  std::int64_t deadline_ns() const { return deadline_ns_; }
  std::int64_t advance() { return deadline_ns_ += period_ns_; }
  double woke(std::int64_t wake_ns);  // latency in us, >= 0 recorded (early: 0)
  enum class End { OnTime, Overrun, Resync };
  End finished(std::int64_t end_ns);
  std::uint64_t overruns() const { return overruns_; }  // includes the resyncs
  std::uint64_t resyncs() const { return resyncs_; }
  const LatencyStats& latency() const { return latency_; }

 private:
  std::int64_t period_ns_;
  std::int64_t resync_ns_;
  std::int64_t deadline_ns_ = 0;
  std::uint64_t overruns_ = 0, resyncs_ = 0;
  LatencyStats latency_;
};

// One realtime period's wait: advance the deadline, sleep to it (again after a signal
// unless `stop()` says to end), record the wake-up latency.  Returns the wake-up time, or
// -1 when stop() ended the wait.  Real-time safe when stop() is.
template <class Stop>
std::int64_t wait_next_period(Pacer& p, Stop&& stop) {
  const std::int64_t deadline = p.advance();
  while (sleep_until_ns(deadline) == Wake::Interrupted)
    if (stop()) return -1;
  const std::int64_t wake = mono_ns();
  p.woke(wake);
  return wake;
}

}  // namespace gyro::process
