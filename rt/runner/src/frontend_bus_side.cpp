#include "gyro/runner/frontend_bus_side.hpp"

#include <algorithm>
#include <cmath>

#include "gyro/bus/lockstep.hpp"

namespace gyro {

using bus::CodecStatus;

namespace {
constexpr std::uint32_t kCanErrBusOff = 0x040;  // CAN_ERR_BUSOFF (linux/can/error.h)
}  // namespace

bool FeOutbox::push(bus::FeCommandCode code, std::uint8_t arg_u8, double a0, double a1, double a2) {
  if (n >= kMaxCommands) return false;
  bus::FeCommand& c = cmd[static_cast<std::size_t>(n++)];
  c.code = code;
  c.arg_u8 = arg_u8;
  c.arg = {a0, a1, a2};
  return true;
}

void FeOutbox::set_dc(const DriveVoltages& v) {
  DriveVoltages dc = v;
  dc.v_x = dc.v_y = 0;
  const ElectrodeVoltages V = electrode_voltages(dc);
  for (int k = 0; k < 4; ++k) {
    dc_V[static_cast<std::size_t>(k)] = V.Vx[static_cast<std::size_t>(k)];
    dc_V[static_cast<std::size_t>(4 + k)] = V.Vy[static_cast<std::size_t>(k)];
  }
  dc_due = true;
}

FrontEndBusSide::FrontEndBusSide(const RunnerConfig& cfg, const bus::FrameCodec& codec, bus::Transport& bus,
                                 RunnerCounters& n, bus::FrameIsoTpChannel* isotp)
    : cfg_(cfg), codec_(codec), bus_(bus), n_(n), isotp_(isotp), report_(cfg, codec, bus, n) {}

// ---- read -------------------------------------------------------------------------------

FeBusEvent FrontEndBusSide::receive(double t_wall_s, std::chrono::nanoseconds wait, bus::Command& cmd) {
  bus::CanFrame f;
  while (bus_.receive(f, wait) == bus::IoStatus::Ok) {
    wait = std::chrono::nanoseconds(0);  // only the first receive may block
    ++n_.frames_received;
    bool bus_off = false;
    if (f.error) {
      ++n_.error_frames;
      if (f.id & kCanErrBusOff) {
        ++n_.bus_off;
        bus_off = true;
      }
    } else if (on_isotp_frame(f, t_wall_s)) {
      continue;
    }
    bus::Message m;
    const CodecStatus st = codec_.decode(f, m);
    if (st != CodecStatus::Ok) {
      ++n_.bad_frames;
      ++n_.bad_by_status[static_cast<std::size_t>(st)];
      if (bus_off) return FeBusEvent::BusOff;
      continue;
    }
    if (const auto* t = std::get_if<bus::FeTelemetry>(&m)) {
      if (use_telemetry(*t, t_wall_s)) return FeBusEvent::Telemetry;
    } else if (const auto* c = std::get_if<bus::Command>(&m)) {
      cmd = *c;
      return FeBusEvent::Command;
    } else {
      ++n_.foreign_frames;  // truth, another runner's frames, ...
    }
  }
  return FeBusEvent::None;
}

bool FrontEndBusSide::on_isotp_frame(const bus::CanFrame& f, double t_wall_s) {
  if (!isotp_ || f.id != codec_.config().ids.isotp_data) return false;
  if (isotp_->on_frame(f, t_wall_s)) {
    ++n_.isotp_frames;
    segments_ = true;
  }
  return true;
}

bool FrontEndBusSide::use_telemetry(const bus::FeTelemetry& t, double t_wall_s) {
  if (have_) {
    const std::uint16_t d = bus::lockstep::seq_distance(tm_.seq, t.seq);
    if (d == 0) {
      // Said again: our answer was lost (lockstep).  Answer again, use nothing.
      ++n_.stale_samples;
      if (answered_) {
        report_.send_frame(last_answer_);
        ++n_.answer_resends;
      }
      return false;
    }
    if (d >= bus::lockstep::kHalfRange) {
      ++n_.stale_samples;  // old or reordered
      return false;
    }
    const bool thinned = t.capture == bus::CapturePhase::Transfer || tm_.capture == bus::CapturePhase::Transfer;
    const std::uint16_t expected = thinned ? static_cast<std::uint16_t>(cfg_.frontend.transfer_telemetry_every) : 1;
    if (d > expected) n_.samples_lost += d - expected;
    dt_s_ = static_cast<double>(t.device_time_ns - tm_.device_time_ns) * 1e-9;
  } else {
    dt_s_ = 0;
  }
  have_ = true;
  answered_ = false;
  tm_ = t;
  last_wall_s_ = t_wall_s;
  ++n_.samples;
  if (t.status & bus::kFeCommandRefused) ++n_.fe_refused_ticks;
  return true;
}

// ---- write ------------------------------------------------------------------------------

void FrontEndBusSide::write(const FeOutbox& out, bool answer, const AngleRateReport& angle, bus::RunState state,
                            FaultCode fault) {
  bus::CanFrame f;
  for (int k = 0; k < out.n; ++k) {
    bus::FeCommand c = out.cmd[static_cast<std::size_t>(k)];
    c.seq = fe_seq_++;
    if (report_.send(c, f)) ++n_.fe_commands_sent;
    if (c.code == bus::FeCommandCode::RequestBlocks) ++n_.block_requests;
  }
  if (out.dc_due) {
    bus::DcVoltages dc;
    dc.seq = dc_seq_++;
    dc.V = out.dc_V;
    if (report_.send(dc, f)) ++n_.dc_frames_sent;
  }
  if (answer && have_) {
    bus::AngleRate a;
    a.seq = angle_seq_++;
    a.flags = angle.flags;
    a.answers_seq = tm_.seq;
    a.phi_rad = std::isfinite(angle.phi_rad) ? angle.phi_rad : 0.0;
    a.rate_rad_s = std::isfinite(angle.rate_rad_s) ? angle.rate_rad_s : 0.0;
    a.age_s = std::isfinite(angle.age_s) ? std::clamp(angle.age_s, 0.0, bus::kAngleRateMaxAge_s) : 0.0;
    if (report_.send(a, f)) {
      last_answer_ = f;
      answered_ = true;
    }
  }
  report_.write(state, fault);
}

}  // namespace gyro
