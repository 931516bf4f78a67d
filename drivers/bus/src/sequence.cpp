#include "gyro/bus/sequence.hpp"

#include <algorithm>

namespace gyro::bus {

SequenceTracker::SequenceTracker(unsigned bits) {
  bits = std::clamp(bits, 2u, 32u);
  mask_ = bits == 32 ? 0xFFFFFFFFu : ((1u << bits) - 1u);
  half_ = bits == 32 ? 0x80000000u : (1u << (bits - 1));
  window_ = static_cast<unsigned>(std::min<std::uint32_t>(64, half_));
}

void SequenceTracker::reset() {
  started_ = false;
  last_ = last_gap_ = 0;
  seen_ = 0;
  span_ = 0;
  stats_ = {};
}

SeqEvent SequenceTracker::update(std::uint32_t seq) {
  seq &= mask_;
  ++stats_.received;
  if (!started_) {
    started_ = true;
    last_ = seq;
    seen_ = 1;
    span_ = 1;
    return SeqEvent::First;
  }
  const std::uint32_t ahead = (seq - last_) & mask_;
  if (ahead == 0) {
    ++stats_.duplicates;
    return SeqEvent::Duplicate;
  }
  if (ahead < half_) {
    seen_ = ahead >= window_ ? 1 : ((seen_ << ahead) | 1);
    span_ = static_cast<unsigned>(std::min<std::uint64_t>(window_, std::uint64_t{span_} + ahead));
    last_ = seq;
    if (ahead == 1) {
      ++stats_.in_order;
      return SeqEvent::InOrder;
    }
    last_gap_ = ahead - 1;
    stats_.lost += last_gap_;
    ++stats_.gaps;
    return SeqEvent::Gap;
  }
  const std::uint32_t behind = (last_ - seq) & mask_;
  if (behind >= span_) {  // older than the window, or from before the first number
    ++stats_.too_old;
    return SeqEvent::TooOld;
  }
  const std::uint64_t bit = std::uint64_t{1} << behind;
  if (seen_ & bit) {
    ++stats_.duplicates;
    return SeqEvent::Duplicate;
  }
  seen_ |= bit;
  if (stats_.lost > 0) --stats_.lost;
  ++stats_.reordered;
  return SeqEvent::Reordered;
}

}  // namespace gyro::bus
