// The handshake between the runner (drives) and the device (samples), in one place: which
// sample a drive answers, when a drive or a sample is said again, and what counts as stale
// or ahead.  The runner (rt/runner), the emulator (plant_emulator/emulator) and the test
// devices all use these rules, so the two sides cannot drift apart.
//
// Lockstep, one period:
//   device --CapacitanceSample seq n--> runner
//   runner --DriveVoltages {seq d, answers_seq n}--> device
//   device: advances one period, sends seq n + 1.
// Nothing else moves device time, so a lost frame would stall the pair for good.  Recovery:
//   - the runner, having heard nothing new for retry_s after its last drive, sends that
//     drive again, byte for byte (DriveRetry);
//   - the device takes a repeat of the drive that answered the previous sample (same drive
//     seq, answers n - 1) as "my sample n never arrived" and sends sample n again
//     (DriveVerdict::Repeat).  A repeat of a drive it never got answers n and is simply
//     that drive (DriveVerdict::Answer).  A repeat does not feed the device's watchdog;
//   - until a first drive arrives, or while its deadline is tripped, the device re-sends
//     its last sample on its own (device_resends_unprompted).
// The runner uses only the next number: a sample further ahead is not this device's
// (another node's, or a source restarted before the re-arm) and is refused without
// touching the sequence tracker, so the real next sample is still in order (SampleGate).
//
// Realtime (the device paces itself, one sample per tick): a drive is good if it answers a
// sample already produced, within half the counter range, and its own seq moves forward;
// answering an older sample than the newest is allowed and counted as late
// (classify_realtime_drive).
//
// All of it is pure or small value classes with explicit time: no clock, no allocation, no
// exceptions.  Real-time safe.
#pragma once

#include <cstdint>

#include "gyro/bus/sequence.hpp"

namespace gyro::bus::lockstep {

// 16-bit counters wrap; "a - b" is the distance forward from b to a.
constexpr std::uint16_t seq_distance(std::uint16_t from, std::uint16_t to) {
  return static_cast<std::uint16_t>(to - from);
}
// Forward distances below this are "ahead"; the rest of the range is "behind" (as in
// SequenceTracker: half the counter range each way).
inline constexpr std::uint16_t kHalfRange = 0x8000;

// Wall-clock timers (the device's deadline and re-sends) fire at their time, not an ulp
// after it: a timer set for 0.1 s checked at 0.1 s in accumulated floating point is due.
inline constexpr double kTimerSlack_s = 1e-9;
constexpr bool timer_due(double now_s, double since_s, double period_s) {
  return now_s - since_s >= period_s - kTimerSlack_s;
}

// ---- the device's side ----------------------------------------------------------------

// What the device knows of the exchange so far.
struct DeviceSeqState {
  bool started = false;             // sample 0 is out
  bool any_drive = false;           // a drive has been accepted since start
  std::uint16_t last_sample_seq = 0;  // the newest sample produced
  std::uint16_t last_drive_seq = 0;   // the drive seq of the last accepted drive
};

enum class DriveVerdict : std::uint8_t {
  Answer,  // answers the newest sample: apply it, advance one period, send the next sample
  Repeat,  // the runner's retry of the drive that answered the previous sample: the
           // sample it is waiting for was lost; send the newest sample again, nothing else
  Stale,   // anything else (an old or foreign drive, a sample never sent): ignore, count
};

// Lockstep.  `drive_seq`, `answers_seq` are the decoded drive's counters.
DriveVerdict classify_lockstep_drive(const DeviceSeqState& s, std::uint16_t drive_seq,
                                     std::uint16_t answers_seq);

struct RealtimeDriveVerdict {
  bool accept = false;
  std::uint16_t lag = 0;  // samples between the newest and the one it answers (0: on time)
};
// Realtime.  `samples_produced` bounds the window: a drive cannot answer a sample that was
// never produced (right after start only seq 0 exists).
RealtimeDriveVerdict classify_realtime_drive(const DeviceSeqState& s, std::uint64_t samples_produced,
                                             std::uint16_t drive_seq, std::uint16_t answers_seq);

// While nobody drives the device yet, or its deadline is tripped (no valid drive for the
// deadline), its last sample may be lost with no drive coming to ask for it again: the
// device re-sends it every resend period on its own.  In normal running it never does:
// the runner's retry asks for it.
constexpr bool device_resends_unprompted(bool any_drive, bool deadline_tripped) {
  return !any_drive || deadline_tripped;
}

// ---- the runner's side ----------------------------------------------------------------

// The drive answering a sample carries its number (the device checks it).
constexpr std::uint16_t answers(std::uint16_t sample_seq) { return sample_seq; }

enum class SampleVerdict : std::uint8_t {
  Use,    // the next sample (or the first one from a new source): one period
  Stale,  // repeated, reordered or old: never used (counted)
  Ahead,  // lockstep: numbered beyond the next one: never used, not tracked (counted)
};

// Which samples the runner uses.  Two steps, because the runner checks the sample's
// content in between: ahead() before (a refused number must not reach the tracker), then
// admit() for a sample whose content is good (a bad frame must not take the number of the
// good one, so it never reaches admit()).
class SampleGate {
 public:
  // lockstep = false (realtime): a forward jump is a gap (lost samples), not a refusal.
  explicit SampleGate(bool lockstep) : lockstep_(lockstep) {}

  // Lockstep: seq is two or more ahead of the last sample used.
  bool ahead(std::uint16_t seq) const {
    if (!lockstep_ || !have_sample_) return false;
    const std::uint16_t d = seq_distance(last_used_, seq);
    return d >= 2 && d < kHalfRange;
  }
  // The tracker sees the number; Use (and it becomes the last used) or Stale.
  SampleVerdict admit(std::uint16_t seq);
  // A new source (after a re-arm, its sequence may start again): accept its first sample.
  void reset();

  bool have_sample() const { return have_sample_; }
  std::uint16_t last_used() const { return last_used_; }
  std::uint64_t lost() const { return tracker_.stats().lost; }  // sequence gaps

 private:
  bool lockstep_;
  bool have_sample_ = false;
  std::uint16_t last_used_ = 0;
  SequenceTracker tracker_{16};
};

// The runner's lockstep retry: no new sample for retry_s after its last drive -> send that
// drive again.  Its clock restarts at every drive written and every retry, so a long
// outage costs one retry per retry_s, not one per period.
class DriveRetry {
 public:
  explicit DriveRetry(double retry_s) : retry_s_(retry_s) {}  // <= 0: never
  void on_drive(double t_wall_s) { last_s_ = t_wall_s; }     // a drive written (or retried)
  // `have_drive`: a drive frame has gone out to repeat; `have_sample`: the device is there
  // (before its first sample there is nothing to answer yet).
  bool due(double t_wall_s, bool have_drive, bool have_sample) const {
    return retry_s_ > 0 && have_drive && have_sample && t_wall_s - last_s_ >= retry_s_;
  }

 private:
  double retry_s_;
  double last_s_ = 0;
};

}  // namespace gyro::bus::lockstep
