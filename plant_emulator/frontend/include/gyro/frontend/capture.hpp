// The ring-down capture of docs/frontend.md §5, as a sequencer of inner samples: settle
// (the mean of x, y is the zero), ramp, hold, release and record (x, y minus the zero, as
// float, at the inner rate), then the record waits to be transferred.  Pure: the board
// feeds it one read-out per inner sample and applies the deflection it asks for.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace gyro::fe {

enum class CapturePhase : std::uint8_t { Idle = 0, Settle = 1, Ramp = 2, Hold = 3, Record = 4, Transfer = 5 };
const char* to_string(CapturePhase p);

struct CaptureTiming {
  double settle_s = 0.5e-3;
  double ramp_s = 3e-3;
  double hold_s = 0.5e-3;
};

struct RecordHeader {
  std::uint32_t n_samples = 0;
  double fs_Hz = 0;
  std::uint64_t release_ns = 0;  // device time of the release: the time of sample 0
  float zero_x_m = 0, zero_y_m = 0;
};

class Capture {
 public:
  // Reserves the record for max_record_s at fs_Hz (allocates once).
  Capture(double fs_Hz, double max_record_s);

  // Each duration finite, in [0, 10] s, settle at least one inner sample.  False: refused.
  bool set_timing(const CaptureTiming& t);
  const CaptureTiming& timing() const { return timing_; }
  // Starts (or restarts) a capture of record_s (0 < record_s <= max_record_s).  False:
  // refused, nothing changed.  The previous record's data are dropped.
  bool start(std::uint8_t record_id, double record_s);
  void abort();  // back to Idle; a finished record's data stay readable

  // One inner sample read at device time sample_ns.  Returns the deflection's force
  // fraction r in [0, 1] for the hold interval that follows (0 outside ramp and hold).
  // Real-time safe.
  double step(double x_m, double y_m, std::uint64_t sample_ns);

  CapturePhase phase() const { return phase_; }
  bool active() const { return phase_ != CapturePhase::Idle; }
  bool ready() const { return phase_ == CapturePhase::Transfer; }
  void consumed();  // Transfer -> Idle (the data stay until the next start)
  std::uint8_t record_id() const { return id_; }
  const RecordHeader& header() const { return header_; }
  const std::vector<float>& xy() const { return xy_; }  // x0, y0, x1, y1, ...

 private:
  std::size_t samples(double s) const;
  void enter(CapturePhase p, double x_m, double y_m, std::uint64_t sample_ns);
  void record(double x_m, double y_m);

  double fs_;
  std::size_t max_samples_;
  CaptureTiming timing_;
  CapturePhase phase_ = CapturePhase::Idle;
  std::uint8_t id_ = 0;
  std::size_t k_ = 0;  // samples done in the current phase
  std::size_t n_settle_ = 0, n_ramp_ = 0, n_hold_ = 0, n_record_ = 0;
  double sum_x_ = 0, sum_y_ = 0;
  RecordHeader header_;
  std::vector<float> xy_;
};

}  // namespace gyro::fe
