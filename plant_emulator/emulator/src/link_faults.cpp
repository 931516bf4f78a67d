#include "gyro/emulator/link_faults.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "gyro/model/device.hpp"

namespace gyro::emu {

namespace {
bool probability(double p) { return p >= 0 && p <= 1; }

bool segment_fault(const bus::Command& c, Faults& f, std::string& what) {
  static constexpr const char* kName[] = {"drop", "reorder", "duplicate", "corrupt"};
  double* const slot[] = {&f.segment_drop, &f.segment_reorder, &f.segment_duplicate, &f.segment_corrupt};
  const int k = c.arg_u8 - 6;
  if (!probability(c.arg[0])) {
    what = std::string("segment ") + kName[k] + " probability must be in [0, 1]";
    return false;
  }
  *slot[k] = c.arg[0];
  std::ostringstream os;
  os << "fault: " << kName[k] << " record segments with probability " << c.arg[0];
  what = os.str();
  return true;
}
}  // namespace

bool apply_fault_command(const bus::Command& c, double wall_s, bool segments, Faults& f, std::string& what) {
  std::ostringstream os;
  const auto refuse = [&](const char* why) {
    what = why;
    return false;
  };
  switch (c.arg_u8) {
    case 0: f = Faults{}; os << "faults cleared"; break;
    case 1:
      if (!probability(c.arg[0])) return refuse("drop probability must be in [0, 1]");
      f.drop_probability = c.arg[0];
      os << "fault: drop frames with probability " << c.arg[0];
      break;
    case 2:
      if (!(c.arg[2] >= 0 && c.arg[2] <= 10)) return refuse("delay must be in [0, 10] s");
      f.delay_s = c.arg[2];
      os << "fault: delay frames by " << c.arg[2] << " s";
      break;
    case 3:
      if (!probability(c.arg[0])) return refuse("corrupt probability must be in [0, 1]");
      f.corrupt_probability = c.arg[0];
      os << "fault: corrupt frames with probability " << c.arg[0];
      break;
    case 4:
      if (!(c.arg[1] >= 0 && c.arg[1] <= 3600)) return refuse("silence must be in [0, 3600] s");
      f.silence_until_wall_s = wall_s + c.arg[1];
      os << "fault: silent for " << c.arg[1] << " s";
      break;
    case 5:
      if (!(c.arg[0] >= 1 && c.arg[0] <= 1e6 && std::floor(c.arg[0]) == c.arg[0]))
        return refuse("burst count must be an integer in [1, 1e6]");
      f.drop_burst = static_cast<std::uint64_t>(c.arg[0]);
      os << "fault: drop the next " << f.drop_burst << " transmissions";
      break;
    case 6: case 7: case 8: case 9:
      if (segments) return segment_fault(c, f, what);
      [[fallthrough]];
    default:
      what = "kind " + std::to_string(c.arg_u8) + " (0 clear, 1 drop, 2 delay, 3 corrupt, 4 silence, 5 drop burst" +
             (segments ? ", 6..9 drop, reorder, duplicate, corrupt record segments)" : ")");
      return false;
  }
  what = os.str();
  return true;
}

bool rotation_from_command(const bus::Command& c, double t, RotationProfile& rot, std::string& what) {
  std::ostringstream os;
  if (c.arg_u8 == 0) {
    rot = RotationProfile::constant(c.arg[0]);
    os << "rotation: constant " << c.arg[0] << " rad/s";
  } else if (c.arg_u8 == 1) {
    if (!(c.arg[2] >= 0)) {
      what = "sine frequency must be >= 0";
      return false;
    }
    rot = RotationProfile::constant(c.arg[0]);
    RotationTerm s;
    s.kind = RotationTerm::Kind::Sine;
    s.a = c.arg[1];
    s.f = c.arg[2];
    s.phase = -2 * kPi * s.f * t;  // starts (phase 0) now
    try {
      rot.add(s);
    } catch (const std::invalid_argument& e) {
      what = e.what();
      return false;
    }
    os << "rotation: " << c.arg[0] << " + " << c.arg[1] << " sin(2 pi " << c.arg[2] << " Hz (t - t0)) rad/s";
  } else {
    what = "kind " + std::to_string(c.arg_u8) + " (0 constant, 1 sine)";
    return false;
  }
  os << " from device t = " << t << " s";
  what = os.str();
  return true;
}

void FaultyOutbox::push(const bus::CanFrame& f, double due) {
  if (q_.full()) {
    if (q_.capacity() < kMax) {
      q_.set_capacity(std::min(kMax, 2 * q_.capacity()));  // rare: keeps the frames
    } else {
      q_.pop_front();
      ++overflow_;
    }
  }
  q_.push_back({f, due});
}

// One payload byte in [first, end) flipped (never the CRC-16 of a codec frame).
void FaultyOutbox::flip_byte(bus::CanFrame& f, std::size_t first, std::size_t end) {
  if (end <= first) return;
  const auto idx = first + static_cast<std::size_t>(rng_() % (end - first));
  f.data[idx] ^= static_cast<std::uint8_t>(1u + rng_() % 255u);
}

FaultyOutbox::Fate FaultyOutbox::send(bus::CanFrame f, double wall_s) {
  if (wall_s < faults_.silence_until_wall_s) {
    ++stats_.silenced;
    return Fate::Silenced;
  }
  if (faults_.drop_burst > 0) {
    --faults_.drop_burst;
    ++stats_.dropped;
    return Fate::Dropped;
  }
  if (draw(faults_.drop_probability)) {
    ++stats_.dropped;
    return Fate::Dropped;
  }
  if (draw(faults_.corrupt_probability)) {  // the receiver sees BadCheck
    flip_byte(f, 0, f.len - 2u);
    ++stats_.corrupted;
  }
  double due = wall_s;
  if (faults_.delay_s > 0) {
    due += faults_.delay_s;
    ++stats_.delayed;
  }
  push(f, due);
  return Fate::Queued;
}

void FaultyOutbox::send_segment(bus::CanFrame f, double wall_s) {
  if (draw(faults_.segment_drop)) {
    ++stats_.segments_dropped;
    return;
  }
  if (draw(faults_.segment_corrupt)) {  // after the PCI byte: the block's CRC-32 catches it
    flip_byte(f, 1, f.len);
    ++stats_.segments_corrupted;
  }
  const bool twice = draw(faults_.segment_duplicate);
  if (twice) ++stats_.segments_duplicated;
  if (!held_ && draw(faults_.segment_reorder)) {
    held_ = true;
    held_frame_ = f;
    ++stats_.segments_reordered;
    return;
  }
  push(f, wall_s);
  if (twice) push(f, wall_s);
  flush_segments(wall_s);
}

void FaultyOutbox::flush_segments(double wall_s) {
  if (!held_) return;
  held_ = false;
  push(held_frame_, wall_s);
}

bool FaultyOutbox::pop(double wall_s, bus::CanFrame& out) {
  if (q_.empty() || q_.front().due_wall_s > wall_s) return false;
  out = q_.front().frame;
  q_.pop_front();
  return true;
}

double FaultyOutbox::next_due_s() const { return q_.empty() ? kInf : q_.front().due_wall_s; }

}  // namespace gyro::emu
