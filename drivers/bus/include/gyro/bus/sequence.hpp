// Sequence-counter tracking with wraparound: counts lost, duplicated and reordered
// frames from an N-bit counter (8 and 16 in this project; 2..32 supported).
// A 64-entry window remembers which recent numbers arrived (like the IPsec anti-replay
// window), so a late frame that fills a gap is "reordered" (and no longer lost), a number
// seen again is a "duplicate", and one older than the window is "too_old".
// Forward jumps of less than half the counter range are gaps; anything else is behind.
// Pure, real-time safe.
#pragma once

#include <cstdint>

namespace gyro::bus {

enum class SeqEvent : std::uint8_t {
  First,      // the first number seen (or after reset)
  InOrder,    // last + 1
  Gap,        // ahead of last + 1: the numbers between are counted lost
  Duplicate,  // seen before (equal to last, or already in the window)
  Reordered,  // behind last, filling a gap: un-counts one loss
  TooOld,     // behind last by more than the window
};

struct SeqStats {
  std::uint64_t received = 0;   // every update()
  std::uint64_t in_order = 0;
  std::uint64_t lost = 0;       // currently missing (gaps not filled later)
  std::uint64_t gaps = 0;       // Gap events
  std::uint64_t duplicates = 0;
  std::uint64_t reordered = 0;
  std::uint64_t too_old = 0;
};

class SequenceTracker {
 public:
  explicit SequenceTracker(unsigned bits = 16);
  SeqEvent update(std::uint32_t seq);
  void reset();  // forget history, keep nothing (stats too)

  const SeqStats& stats() const { return stats_; }
  bool started() const { return started_; }
  std::uint32_t last() const { return last_; }   // highest (newest) number seen
  std::uint32_t last_gap() const { return last_gap_; }  // numbers skipped by the last Gap
  std::uint32_t expected() const { return (last_ + 1) & mask_; }
  unsigned window() const { return window_; }

 private:
  std::uint32_t mask_;
  std::uint32_t half_;
  unsigned window_;
  bool started_ = false;
  std::uint32_t last_ = 0;
  std::uint32_t last_gap_ = 0;
  std::uint64_t seen_ = 0;  // bit i: number (last_ - i) arrived
  unsigned span_ = 0;       // how many of those bits describe history since First
  SeqStats stats_;
};

}  // namespace gyro::bus
