#include "gyro/frontend/capture.hpp"

#include <cmath>
#include <stdexcept>

namespace gyro::fe {

const char* to_string(CapturePhase p) {
  switch (p) {
    case CapturePhase::Idle: return "idle";
    case CapturePhase::Settle: return "settle";
    case CapturePhase::Ramp: return "ramp";
    case CapturePhase::Hold: return "hold";
    case CapturePhase::Record: return "record";
    case CapturePhase::Transfer: return "transfer";
  }
  return "?";
}

Capture::Capture(double fs_Hz, double max_record_s) : fs_(fs_Hz) {
  if (!(fs_Hz > 0) || !std::isfinite(fs_Hz) || !(max_record_s > 0) || !(max_record_s <= 100))
    throw std::invalid_argument("Capture: the inner rate must be > 0 and max_record_s in (0, 100] s");
  max_samples_ = static_cast<std::size_t>(std::llround(max_record_s * fs_Hz));
  xy_.reserve(2 * max_samples_);
}

std::size_t Capture::samples(double s) const { return static_cast<std::size_t>(std::llround(s * fs_)); }

bool Capture::set_timing(const CaptureTiming& t) {
  const auto ok = [](double s) { return std::isfinite(s) && s >= 0 && s <= 10; };
  if (!ok(t.settle_s) || !ok(t.ramp_s) || !ok(t.hold_s) || samples(t.settle_s) < 1) return false;
  timing_ = t;
  return true;
}

bool Capture::start(std::uint8_t record_id, double record_s) {
  if (!std::isfinite(record_s) || !(record_s > 0)) return false;
  const std::size_t n = samples(record_s);
  if (n < 1 || n > max_samples_) return false;
  id_ = record_id;
  n_settle_ = samples(timing_.settle_s);
  n_ramp_ = samples(timing_.ramp_s);
  n_hold_ = samples(timing_.hold_s);
  n_record_ = n;
  xy_.clear();
  header_ = RecordHeader{};
  header_.fs_Hz = fs_;
  sum_x_ = sum_y_ = 0;
  phase_ = CapturePhase::Settle;
  k_ = 0;
  return true;
}

void Capture::abort() { phase_ = CapturePhase::Idle; }

void Capture::consumed() {
  if (phase_ == CapturePhase::Transfer) phase_ = CapturePhase::Idle;
}

void Capture::record(double x, double y) {
  xy_.push_back(static_cast<float>(x - static_cast<double>(header_.zero_x_m)));  // reserved
  xy_.push_back(static_cast<float>(y - static_cast<double>(header_.zero_y_m)));
  if (xy_.size() >= 2 * n_record_) {
    header_.n_samples = static_cast<std::uint32_t>(n_record_);
    phase_ = CapturePhase::Transfer;
  }
}

// Enters phase p at the sample (x, y, sample_ns), skipping phases of zero length.  The
// release sample is the record's first: the deflection acted up to it, not after.
void Capture::enter(CapturePhase p, double x, double y, std::uint64_t sample_ns) {
  k_ = 0;
  phase_ = p;
  if (p == CapturePhase::Ramp && n_ramp_ == 0) return enter(CapturePhase::Hold, x, y, sample_ns);
  if (p == CapturePhase::Hold && n_hold_ == 0) return enter(CapturePhase::Record, x, y, sample_ns);
  if (p == CapturePhase::Record) {
    header_.release_ns = sample_ns;
    record(x, y);
  }
}

double Capture::step(double x, double y, std::uint64_t sample_ns) {
  switch (phase_) {
    case CapturePhase::Idle:
    case CapturePhase::Transfer:
      return 0;
    case CapturePhase::Settle:
      sum_x_ += x;
      sum_y_ += y;
      if (++k_ >= n_settle_) {
        header_.zero_x_m = static_cast<float>(sum_x_ / static_cast<double>(k_));
        header_.zero_y_m = static_cast<float>(sum_y_ / static_cast<double>(k_));
        enter(CapturePhase::Ramp, x, y, sample_ns);
      }
      break;
    case CapturePhase::Ramp:
      if (++k_ >= n_ramp_) enter(CapturePhase::Hold, x, y, sample_ns);
      break;
    case CapturePhase::Hold:
      if (++k_ >= n_hold_) enter(CapturePhase::Record, x, y, sample_ns);
      break;
    case CapturePhase::Record:
      record(x, y);
      break;
  }
  // The fraction for the interval that follows this sample.
  if (phase_ == CapturePhase::Ramp) return static_cast<double>(k_ + 1) / static_cast<double>(n_ramp_);
  return phase_ == CapturePhase::Hold ? 1.0 : 0.0;
}

}  // namespace gyro::fe
