// Test helpers for ISO-TP: a one-way fault shim for the data frames, and a simulated link
// that steps an IsoTpSender and an IsoTpReceiver on a fake clock.
#pragma once

#include <optional>
#include <vector>

#include "gyro/bus/isotp.hpp"

namespace gyro::bus::test {

// Passes data frames on, breaking the n-th CF (1-based, counted from each FF) of a
// message while armed.
class FaultShim {
 public:
  enum class Fault { None, Drop, Reorder, Duplicate, FlipPci, FlipData };
  // For test names: "Drop", "FlipPci", ...
  static const char* name(Fault f) {
    switch (f) {
      case Fault::None: return "None";
      case Fault::Drop: return "Drop";
      case Fault::Reorder: return "Reorder";
      case Fault::Duplicate: return "Duplicate";
      case Fault::FlipPci: return "FlipPci";
      case Fault::FlipData: return "FlipData";
    }
    return "Unknown";
  }

  void set(Fault f, int cf_number) {
    fault_ = f;
    target_ = cf_number;
  }
  Fault fault() const { return fault_; }
  int applied() const { return applied_; }

  // The frames to deliver now (a held frame comes out after the next one).
  std::vector<CanFrame> pass(const CanFrame& f) {
    const std::uint8_t type = f.data[0] >> 4;
    if (type == 1) cf_ = 0;
    std::vector<CanFrame> out;
    const bool hit = type == 2 && ++cf_ == target_ && fault_ != Fault::None;
    if (!hit) {
      out.push_back(f);
      if (held_) {
        out.push_back(*held_);
        held_.reset();
      }
      return out;
    }
    ++applied_;
    CanFrame g = f;
    switch (fault_) {
      case Fault::Drop: break;
      case Fault::Reorder: held_ = f; break;
      case Fault::Duplicate: out = {f, f}; break;
      case Fault::FlipPci: g.data[0] ^= 0x40; out.push_back(g); break;  // CF 0x2N -> reserved 0x6N
      case Fault::FlipData: g.data[10] ^= 0x01; out.push_back(g); break;
      case Fault::None: break;
    }
    return out;
  }

 private:
  Fault fault_ = Fault::None;
  int target_ = 0, cf_ = 0, applied_ = 0;
  std::optional<CanFrame> held_;
};

// One message from tx to rx on a fake clock with step dt_s; returns the data frames'
// send times (FF/SF first).  Stops when the sender is idle and the link is quiet for
// quiet_s, or at t_end_s.
struct LinkRun {
  std::vector<double> frame_times_s;
  std::vector<CanFrame> frames;       // as the sender sent them
  std::vector<double> fc_times_s;
  double t_end_s = 0;
};

inline LinkRun run_link(IsoTpSender& tx, IsoTpReceiver& rx, FaultShim& shim, double t0_s,
                        double dt_s, double t_end_s, double quiet_s = 0.3) {
  LinkRun r;
  double t = t0_s, idle_since = -1;
  for (; t < t_end_s; t += dt_s) {
    CanFrame f;
    while (tx.poll(t, f)) {
      r.frame_times_s.push_back(t);
      r.frames.push_back(f);
      for (const CanFrame& g : shim.pass(f)) rx.on_frame(g, t);
    }
    rx.poll(t);
    while (rx.pop_tx(f)) {
      r.fc_times_s.push_back(t);
      tx.on_frame(f, t);
    }
    if (tx.busy()) {
      idle_since = -1;
    } else if (idle_since < 0) {
      idle_since = t;
    } else if (t - idle_since >= quiet_s) {
      break;
    }
  }
  r.t_end_s = t;
  return r;
}

}  // namespace gyro::bus::test
