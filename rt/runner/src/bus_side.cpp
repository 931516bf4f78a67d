#include "gyro/runner/bus_side.hpp"

#include <array>
#include <cmath>

#include "gyro/model/readout.hpp"

namespace gyro {

using bus::CodecStatus;
namespace lockstep = bus::lockstep;

namespace {
constexpr std::uint32_t kCanErrBusOff = 0x040;  // CAN_ERR_BUSOFF (linux/can/error.h)
}  // namespace

BusSide::BusSide(const RunnerConfig& cfg, const bus::FrameCodec& codec, bus::Transport& bus,
                 RunnerCounters& n)
    : cfg_(cfg),
      codec_(codec),
      bus_(bus),
      n_(n),
      gate_(cfg.lockstep),
      retry_(cfg.lockstep ? cfg.lockstep_retry_s : 0.0),
      report_(cfg, codec, bus, n) {}

// ---- read -------------------------------------------------------------------------------

BusEvent BusSide::receive(double t_wall_s, std::chrono::nanoseconds wait, bus::Command& cmd) {
  bus::CanFrame f;
  while (bus_.receive(f, wait) == bus::IoStatus::Ok) {
    wait = std::chrono::nanoseconds(0);  // only the first receive may block
    ++n_.frames_received;
    bool bus_off = false;
    if (f.error) {
      // The controller's bus errors: counted; bus-off means our node is off the bus, so
      // nothing we send arrives (the caller faults, in any state).
      ++n_.error_frames;
      if (f.id & kCanErrBusOff) {
        ++n_.bus_off;
        bus_off = true;
      }
    }
    bus::Message m;
    const CodecStatus st = codec_.decode(f, m);
    if (st != CodecStatus::Ok) {
      // Foreign IDs on a shared bus are not errors of ours, but they are counted.
      ++n_.bad_frames;
      ++n_.bad_by_status[static_cast<std::size_t>(st)];
      if (bus_off) return BusEvent::BusOff;
      continue;
    }
    if (const auto* s = std::get_if<bus::CapacitanceSample>(&m)) {
      if (use_sample(*s, t_wall_s)) return BusEvent::Sample;
    } else if (const auto* c = std::get_if<bus::Command>(&m)) {
      cmd = *c;
      return BusEvent::Command;
    } else {
      ++n_.foreign_frames;  // drive frames of another runner, status of others, ...
    }
  }
  return BusEvent::None;
}

// The order of the checks is the point: a number ahead is refused before its content is
// read, and a sample whose content is bad is refused before the sequence gate sees it, so
// neither can take the number of the device's real next sample.
bool BusSide::use_sample(const bus::CapacitanceSample& s, double t_wall_s) {
  if (gate_.ahead(s.seq)) {
    ++n_.sequence_errors;
    return false;
  }
  std::array<double, 8> C;
  for (int k = 0; k < 8; ++k) C[k] = s.C_fF[k] * 1e-15;
  const Eigen::Vector2d q_raw = deflection_from_capacitances(cfg_.nominal.el, C);
  if (!q_raw.allFinite() || q_raw.cwiseAbs().maxCoeff() >= cfg_.nominal.el.d_m) {
    ++n_.bad_frames;
    ++n_.bad_by_status[static_cast<std::size_t>(CodecStatus::OutOfRange)];
    return false;
  }
  const lockstep::SampleVerdict v = gate_.admit(s.seq);
  n_.samples_lost = gate_.lost();
  if (v != lockstep::SampleVerdict::Use) {
    ++n_.stale_samples;  // repeated, reordered or old: never used
    return false;
  }
  sample_ = s;
  q_raw_m_ = q_raw;
  last_sample_wall_s_ = t_wall_s;
  ++n_.samples;
  return true;
}

// ---- write ------------------------------------------------------------------------------

void BusSide::write(double t_wall_s, bus::DriveVoltages drive, bus::RunState state, FaultCode fault,
                    const AngleReport& angle) {
  bus::CanFrame f;
  drive.seq = drive_seq_++;
  drive.answers_seq = lockstep::answers(sample_.seq);
  if (report_.send(drive, f)) {
    last_drive_frame_ = f;  // what a lockstep retry repeats
    drive_sent_ = true;
  }
  retry_.on_drive(t_wall_s);
  report_.write(state, fault);
  if (angle_due(angle)) {
    bus::AngleOutput a;
    a.seq = angle_seq_++;
    a.flags = bus::kAngleValid;
    a.device_time_ns = angle.device_time_ns;
    a.phi_rad = angle.phi_rad;
    a.ideal_rad = 0.0;  // unknown to the runner (it does not know Omega); DeviceTruth carries it
    a.a_m = angle.a_m;
    a.b_m = angle.b_m;
    report_.send(a, f);
  }
}

// On the device's clock, not the runner's cycle count (cycles without a sample, retries
// and the lockstep waits would shift it): the first angle at or past each multiple of
// angle_every device periods.  In lockstep that is every multiple exactly.
bool BusSide::angle_due(const AngleReport& angle) {
  if (!angle.valid) return false;
  const auto every = static_cast<std::uint64_t>(cfg_.angle_every);
  const auto period = static_cast<std::uint64_t>(
      std::llround(static_cast<double>(angle.device_time_ns) * 1e-9 * cfg_.control_rate_Hz));
  if (period < next_angle_period_) return false;
  next_angle_period_ = (period / every + 1) * every;
  return true;
}

void BusSide::retry_if_due(double t_wall_s) {
  if (!retry_.due(t_wall_s, drive_sent_, gate_.have_sample())) return;
  // Our drive or the sample answering it was lost (or is late): say it again.
  report_.send_frame(last_drive_frame_);
  ++n_.drive_resends;
  retry_.on_drive(t_wall_s);
}

}  // namespace gyro
