// What both emulators (the sample-mode Emulator and the FrontEndEmulator) share on their
// way to the bus: the outbox of frames waiting for their due time, the test faults
// applied to the frames that go into it (InjectFault), and the Command frames' argument
// rules for SetRotationProfile and InjectFault.  Pure of clocks and sockets: the caller
// passes the wall time.
#pragma once

#include <cstddef>
#include <cstdint>
#include <random>
#include <string>

#include <boost/circular_buffer.hpp>

#include "gyro/bus/codec.hpp"
#include "gyro/model/rotation.hpp"

namespace gyro::emu {

struct FaultStats {
  std::uint64_t dropped = 0;     // frames not sent (drop fault)
  std::uint64_t corrupted = 0;   // frames sent with a flipped byte (bad CRC)
  std::uint64_t delayed = 0;     // frames held back by the delay fault
  std::uint64_t silenced = 0;    // frames swallowed by a silence fault
  std::uint64_t commands = 0;    // InjectFault commands accepted
  // Front-end mode: the record transfer's ISO-TP segments.
  std::uint64_t segments_dropped = 0, segments_reordered = 0, segments_duplicated = 0,
                segments_corrupted = 0;
};

// Active test faults (InjectFault).  The first five act on the periodic frames (samples,
// telemetry); the segment faults on the record transfer's ISO-TP frames (front-end mode).
struct Faults {
  double drop_probability = 0;
  double corrupt_probability = 0;
  double delay_s = 0;
  double silence_until_wall_s = -1;  // wall time the silence ends (< now: none)
  std::uint64_t drop_burst = 0;      // the next this many transmissions are dropped
  double segment_drop = 0, segment_reorder = 0, segment_duplicate = 0, segment_corrupt = 0;
  bool any(double wall_s) const {
    return drop_probability > 0 || corrupt_probability > 0 || delay_s > 0 || drop_burst > 0 ||
           wall_s < silence_until_wall_s || segment_drop > 0 || segment_reorder > 0 ||
           segment_duplicate > 0 || segment_corrupt > 0;
  }
};

// InjectFault (docs/design.md §4; kinds 6..9 docs/frontend.md §6): arg_u8 0 clear,
// 1 drop (p = arg0), 2 delay (arg2 s), 3 corrupt (p = arg0), 4 silence (arg1 s), 5 drop
// burst (arg0 transmissions); with `segments`, 6 drop, 7 reorder, 8 duplicate and
// 9 corrupt the record's ISO-TP segments (p = arg0 each).  Applies it to `f` and returns
// true with `what` describing it, or returns false with `what` saying why not (f kept).
bool apply_fault_command(const bus::Command& c, double wall_s, bool segments, Faults& f, std::string& what);

// SetRotationProfile: arg_u8 0 constant arg0; 1 arg0 + arg1 sin(2 pi arg2 (t - t_s)), the
// sine starting (phase 0) at device time t_s.  False with `what` saying why.
bool rotation_from_command(const bus::Command& c, double t_s, RotationProfile& out, std::string& what);

// Frames waiting for their due time (FIFO), with the periodic frames' faults applied on
// the way in.  A ring, so the period's path does not allocate: kInitial slots, doubled
// only when full (a delay fault holding many frames), up to kMax, past which the oldest
// is dropped and counted.  Real-time safe.
class FaultyOutbox {
 public:
  static constexpr std::size_t kInitial = 64;
  static constexpr std::size_t kMax = 65536;
  explicit FaultyOutbox(std::uint64_t seed) : rng_(seed) {}

  enum class Fate : std::uint8_t { Queued, Silenced, Dropped };
  // A periodic frame (sample, telemetry) under the faults: silenced, dropped, corrupted,
  // delayed.
  Fate send(bus::CanFrame f, double wall_s);
  // A record segment under the segment faults (dropped, held back for one segment,
  // duplicated, corrupted).  A segment held back goes out after the next one, or with
  // flush_segments().
  void send_segment(bus::CanFrame f, double wall_s);
  void flush_segments(double wall_s);
  // Any other frame, as is.
  void send_plain(const bus::CanFrame& f, double wall_s) { push(f, wall_s); }

  bool pop(double wall_s, bus::CanFrame& out);
  double next_due_s() const;  // +inf: empty
  std::size_t size() const { return q_.size(); }
  std::uint64_t overflow() const { return overflow_; }
  Faults& faults() { return faults_; }
  const Faults& faults() const { return faults_; }
  const FaultStats& stats() const { return stats_; }
  FaultStats& stats() { return stats_; }

 private:
  struct Pending {
    bus::CanFrame frame;
    double due_wall_s;
  };
  void push(const bus::CanFrame& f, double due_wall_s);
  void flip_byte(bus::CanFrame& f, std::size_t first, std::size_t end);
  bool draw(double p) { return p > 0 && uniform_(rng_) < p; }

  Faults faults_;
  FaultStats stats_;
  std::mt19937_64 rng_;
  std::uniform_real_distribution<double> uniform_{0.0, 1.0};
  boost::circular_buffer<Pending> q_{kInitial};
  std::uint64_t overflow_ = 0;
  bool held_ = false;  // a segment held back by the reorder fault
  bus::CanFrame held_frame_{};
};

}  // namespace gyro::emu
