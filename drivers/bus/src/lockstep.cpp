#include "gyro/bus/lockstep.hpp"

#include <algorithm>

namespace gyro::bus::lockstep {

DriveVerdict classify_lockstep_drive(const DeviceSeqState& s, std::uint16_t drive_seq,
                                     std::uint16_t answers_seq) {
  if (!s.started) return DriveVerdict::Stale;  // nothing sent yet, nothing to answer
  if (answers_seq == s.last_sample_seq) return DriveVerdict::Answer;
  // The drive that answered the previous sample, again: the runner retried because the
  // sample it produced never arrived.  Both counters must match, so an old drive that
  // happens to answer n - 1 (a reordered or duplicated one) is not taken for a retry.
  if (s.any_drive && answers_seq == static_cast<std::uint16_t>(s.last_sample_seq - 1) &&
      drive_seq == s.last_drive_seq)
    return DriveVerdict::Repeat;
  return DriveVerdict::Stale;
}

RealtimeDriveVerdict classify_realtime_drive(const DeviceSeqState& s, std::uint64_t samples_produced,
                                             std::uint16_t drive_seq, std::uint16_t answers_seq) {
  RealtimeDriveVerdict v;
  if (!s.started) return v;
  v.lag = seq_distance(answers_seq, s.last_sample_seq);
  // Only samples produced (and within half the range, where "behind" still means behind).
  const std::uint64_t window = std::min<std::uint64_t>(kHalfRange, samples_produced);
  // The drive's own counter must move forward: a duplicate or an old drive arriving late
  // must not overwrite newer voltages.
  const std::uint16_t fwd = seq_distance(s.last_drive_seq, drive_seq);
  v.accept = v.lag < window && !(s.any_drive && (fwd == 0 || fwd >= kHalfRange));
  return v;
}

SampleVerdict SampleGate::admit(std::uint16_t seq) {
  const SeqEvent ev = tracker_.update(seq);
  // In lockstep a Gap cannot reach here (ahead() refused it); in realtime the samples
  // between were lost and this newest one is the one to use.
  if (have_sample_ && ev != SeqEvent::InOrder && ev != SeqEvent::Gap) return SampleVerdict::Stale;
  have_sample_ = true;
  last_used_ = seq;
  return SampleVerdict::Use;
}

void SampleGate::reset() {
  tracker_.reset();
  have_sample_ = false;
}

}  // namespace gyro::bus::lockstep
