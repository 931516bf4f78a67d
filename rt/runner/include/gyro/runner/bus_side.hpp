// The runner's side of the bus: reading frames (decode, counters, which samples are used)
// and writing them (the drive, and the Status / IdentifiedParams / AngleOutput frames when
// due), with the lockstep retry.  The handshake rules themselves are bus::lockstep's
// (gyro/bus/lockstep.hpp), shared with the emulator.  Knows nothing of the state machine:
// commands and bus-off are handed back to the caller as events.
// Everything here is real-time safe: no allocation, no exceptions, no clock (the caller
// passes the wall time).
#pragma once

#include <chrono>
#include <cstdint>

#include <Eigen/Dense>

#include "gyro/bus/codec.hpp"
#include "gyro/bus/lockstep.hpp"
#include "gyro/bus/transport.hpp"
#include "gyro/identification/identification.hpp"
#include "gyro/runner/report_frames.hpp"
#include "gyro/runner/runner_config.hpp"
#include "gyro/runner/runner_status.hpp"

namespace gyro {

// What one receive() brought that the state machine must act on.
enum class BusEvent : std::uint8_t {
  None,     // nothing more on the bus this period
  Sample,   // a new sample is in use (q_raw_m(), device_time_s())
  Command,  // a command frame (returned through the out parameter)
  BusOff,   // an error frame reported bus-off: nothing we send arrives
};

// AngleOutput content; `valid` only while OPERATE runs its dual-stage loop and the
// read-out's window is full.  The angle refers to device_time_ns (the read-out window's
// centre), which the frame carries; frames go out for the device periods that are
// multiples of angle_every (the emulator's DeviceTruth frames use the same periods).
struct AngleReport {
  bool valid = false;
  std::uint64_t device_time_ns = 0;
  double phi_rad = 0, a_m = 0, b_m = 0;
};

class BusSide {
 public:
  // `n` is the runner's counter block: this class fills its frame counters.
  BusSide(const RunnerConfig& cfg, const bus::FrameCodec& codec, bus::Transport& bus, RunnerCounters& n);

  // ---- read ----
  // Receives frames until one carries an event (the first receive may block up to
  // `wait`, the rest do not).  Bad, foreign, stale and ahead frames are counted and
  // skipped.
  BusEvent receive(double t_wall_s, std::chrono::nanoseconds wait, bus::Command& cmd);
  bool have_sample() const { return gate_.have_sample(); }
  // Front-end deflection of the sample in use, before the calibrated offset is removed.
  const Eigen::Vector2d& q_raw_m() const { return q_raw_m_; }
  double device_time_s() const { return static_cast<double>(sample_.device_time_ns) * 1e-9; }
  std::uint64_t device_time_ns() const { return sample_.device_time_ns; }
  // Wall time since the last sample used (the sample deadline).
  double silent_for_s(double t_wall_s) const { return t_wall_s - last_sample_wall_s_; }
  // Lockstep: the device answers only after our drive, so a period the runner itself
  // stalled (waiting for its identification) is not the device's silence.
  void restart_silence_clock(double t_wall_s) { last_sample_wall_s_ = t_wall_s; }
  // Re-arm: the source may have restarted (its sequence starts again); accept it afresh.
  void accept_new_source() {
    gate_.reset();
    next_angle_period_ = 0;  // its device time starts again too
  }

  // ---- write ----
  void status_changed() { report_.status_changed(); }  // a Status frame with the next write
  // An IdentifiedParams frame with the next write.  `id` must outlive that write.
  void params_ready(const Identified* id, bool verified) { report_.params_ready(id, verified); }
  // The drive answering the sample in use, and the frames due this period.
  void write(double t_wall_s, bus::DriveVoltages drive, bus::RunState state, FaultCode fault,
             const AngleReport& angle);
  // Lockstep: no new sample since our last drive for lockstep_retry_s: send it again.
  void retry_if_due(double t_wall_s);

 private:
  bool use_sample(const bus::CapacitanceSample& s, double t_wall_s);
  bool angle_due(const AngleReport& angle);

  const RunnerConfig& cfg_;
  const bus::FrameCodec& codec_;
  bus::Transport& bus_;
  RunnerCounters& n_;
  // read
  bus::lockstep::SampleGate gate_;
  bus::CapacitanceSample sample_{};
  Eigen::Vector2d q_raw_m_ = Eigen::Vector2d::Zero();
  double last_sample_wall_s_ = 0;
  // write
  bus::lockstep::DriveRetry retry_;
  std::uint16_t drive_seq_ = 0;
  bool drive_sent_ = false;       // a drive frame went out (a retry repeats it)
  bus::CanFrame last_drive_frame_{};
  std::uint8_t angle_seq_ = 0;
  std::uint64_t next_angle_period_ = 0;  // the next device period due an AngleOutput
  ReportFrames report_;  // Status and IdentifiedParams, and the sending of every frame
};

}  // namespace gyro
