// The front-end runner's side of the bus (docs/frontend.md §4): reading the telemetry and
// the commands (and handing the record's ISO-TP segments to the user-space channel), and
// writing the FeCommands, DcVoltages and the AngleRate that answers each telemetry frame,
// with the Status and IdentifiedParams frames of either mode (ReportFrames).
//
// Which telemetry is used: the first one, then each one numbered after the last one used
// (16-bit, half the range forward).  A frame numbered as the last one is the front end
// saying it again because our answer did not arrive (lockstep, §4): the answer goes out
// again at once, byte for byte.  Gaps are counted as lost, except the thinning of a record
// transfer (one telemetry in transfer_telemetry_every ticks).
//
// Real-time safe: no allocation, no exceptions, no clock (the caller passes the wall time).
#pragma once

#include <array>
#include <chrono>
#include <cstdint>

#include "gyro/bus/codec.hpp"
#include "gyro/bus/message_channel.hpp"
#include "gyro/bus/transport.hpp"
#include "gyro/model/electrostatics.hpp"
#include "gyro/runner/report_frames.hpp"
#include "gyro/runner/runner_config.hpp"
#include "gyro/runner/runner_status.hpp"

namespace gyro {

enum class FeBusEvent : std::uint8_t {
  None,       // nothing more on the bus this period
  Telemetry,  // a new telemetry frame is in use (telemetry())
  Command,    // a command frame (returned through the out parameter)
  BusOff,     // an error frame reported bus-off
};

// What a procedure wants sent this period, in order, before the AngleRate (so that in
// lockstep the front end has them before it moves on).  Fixed capacity.
struct FeOutbox {
  static constexpr int kMaxCommands = 8;
  std::array<bus::FeCommand, kMaxCommands> cmd{};
  int n = 0;
  bool dc_due = false;
  std::array<double, 8> dc_V{};  // x1..x4, y1..y4
  // false (and nothing queued) when full.
  bool push(bus::FeCommandCode code, std::uint8_t arg_u8 = 0, double a0 = 0, double a1 = 0, double a2 = 0);
  void set_mode(bus::FeMode m) { push(bus::FeCommandCode::SetMode, static_cast<std::uint8_t>(m)); }
  // The DC voltages of docs/frontend.md §2 for the trim v (v_x, v_y ignored).
  void set_dc(const DriveVoltages& v);
  void clear() {
    n = 0;
    dc_due = false;
  }
};

// The AngleRate content (docs/frontend.md §4).
struct AngleRateReport {
  std::uint8_t flags = 0;  // bus::kAngleRateValid, bus::kAngleRateRetrim
  double phi_rad = 0, rate_rad_s = 0;
  double age_s = 0;  // phi's instant before the answered telemetry's device time
};

class FrontEndBusSide {
 public:
  // `isotp`: the user-space record channel that takes the ISO-TP data frames from this
  // transport (nullptr: the kernel's channel reads them on its own socket).
  FrontEndBusSide(const RunnerConfig& cfg, const bus::FrameCodec& codec, bus::Transport& bus, RunnerCounters& n,
                  bus::FrameIsoTpChannel* isotp);

  // ---- read ----
  FeBusEvent receive(double t_wall_s, std::chrono::nanoseconds wait, bus::Command& cmd);
  bool have_telemetry() const { return have_; }
  const bus::FeTelemetry& telemetry() const { return tm_; }
  double device_time_s() const { return static_cast<double>(tm_.device_time_ns) * 1e-9; }
  // Device time from the previous telemetry used to this one (0 for the first).
  double dt_s() const { return dt_s_; }
  double silent_for_s(double t_wall_s) const { return t_wall_s - last_wall_s_; }
  void restart_silence_clock(double t_wall_s) { last_wall_s_ = t_wall_s; }
  void accept_new_source() { have_ = false; }
  // An ISO-TP segment arrived since the last call (the record's gap timer restarts).
  bool take_segment_activity() {
    const bool a = segments_;
    segments_ = false;
    return a;
  }

  // ---- write ----
  void status_changed() { report_.status_changed(); }
  void params_ready(const Identified* id, bool verified) { report_.params_ready(id, verified); }
  // The outbox's FeCommands and DcVoltages, then (`answer`) the AngleRate answering the
  // telemetry in use, then the Status and IdentifiedParams frames due.
  void write(const FeOutbox& out, bool answer, const AngleRateReport& angle, bus::RunState state, FaultCode fault);

 private:
  bool use_telemetry(const bus::FeTelemetry& t, double t_wall_s);
  bool on_isotp_frame(const bus::CanFrame& f, double t_wall_s);

  const RunnerConfig& cfg_;
  const bus::FrameCodec& codec_;
  bus::Transport& bus_;
  RunnerCounters& n_;
  bus::FrameIsoTpChannel* isotp_;
  // read
  bool have_ = false, segments_ = false;
  bus::FeTelemetry tm_{};
  double dt_s_ = 0, last_wall_s_ = 0;
  // write
  std::uint8_t fe_seq_ = 0, angle_seq_ = 0;
  std::uint16_t dc_seq_ = 0;
  bool answered_ = false;            // an AngleRate went out for the telemetry in use
  bus::CanFrame last_answer_{};      // what a repeated telemetry gets again
  ReportFrames report_;
};

}  // namespace gyro
