// The HIL runner's loop body: cycle() = read -> update -> write, ros2_control style.
// It owns no clock and no thread: the pacing policy (lockstep: wait for the next sample;
// realtime: absolute deadlines) lives in the gyro-rt process, and tests step cycle() with a
// fake clock against an in-process device.
//
// State machine (reported on the bus in Status frames):
//   IDLE --StartCalibration--> CALIBRATE (offset, deflect-and-release, record, identify)
//        --> TRIM (solve and apply V_DC, v_xx, v_yy, v_q; verify by a second, short
//            identification) --> OPERATE (dual stage: feedforward + quadrature feedback;
//            precession angle out on the bus)
//   any --deadline / refused trim / bad input persisting--> FAULT (safe output, latched)
//   FAULT --Rearm--> IDLE;  any --Stop--> IDLE and the process ends.
// The real-time path (cycle) allocates nothing after configure; the identification (tens
// of ms) runs on a worker thread while the loop keeps the electrodes safe.
//
// Where things are (docs/design.md §5):
//   bus_side.hpp        read/write of frames, counters, the lockstep retry (the handshake
//                       rules are gyro/bus/lockstep.hpp, shared with the emulator)
//   calibrate.hpp       CALIBRATE        trim.hpp  TRIM        operate.hpp  OPERATE
//   deflect_ramp.hpp    the deflect-and-release all three use
//   record_phase.hpp    the record + identification CALIBRATE and TRIM's verification use
//   procedure.hpp       what the procedures share (status out, phase clock, drive writing)
#pragma once

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "gyro/bus/codec.hpp"
#include "gyro/bus/transport.hpp"
#include "gyro/identification/identification.hpp"
#include "gyro/runner/bus_side.hpp"
#include "gyro/runner/calibrate.hpp"
#include "gyro/runner/operate.hpp"
#include "gyro/runner/runner_config.hpp"
#include "gyro/runner/runner_status.hpp"
#include "gyro/runner/trim.hpp"

namespace gyro {

// What the runner found and did, for reports.
struct RunnerResults {
  bool identified = false, trimmed = false, verified = false;
  Identified id;                    // mechanical (kn, h, alpha, Q)
  TrimSolution trim;
  Identified verify;                // on the trimmed device
  double operate_start_device_s = -1;
  double phi_rad = 0;               // precession angle since the start of OPERATE ...
  double phi_device_s = -1;         // ... at this device time (the read-out's window centre)
  double a_m = 0, b_m = 0;
  std::vector<double> record_x_m, record_y_m;  // the identification record (for plots)
  std::vector<bus::RunState> states;           // every state entered, in order
  double record_fs_Hz = 0;          // the record's sample rate (front-end mode: the inner rate)
  double rate_rad_s = 0;            // front-end mode: the rate estimate in OPERATE
  std::string fault_reason;         // what the latched fault was, in words (front-end mode)
};

class Runner {
 public:
  // Throws std::invalid_argument (validate(cfg)) before anything is built.
  Runner(const RunnerConfig& cfg, const bus::FrameCodec& codec, bus::Transport& bus);

  // One period: read (drain the bus, use the newest valid sample) -> update (step the
  // state machine) -> write (the drive frame, and status/params/angle frames when due).
  // t_wall_s is the pacing policy's clock (for the deadline and the retry only).
  // `wait` (lockstep pacing) lets the first receive block until a frame arrives; the
  // realtime policy passes zero.  Real-time safe: no allocation, no exceptions, no locks
  // (the identification's start copies its record once per calibration).
  void cycle(double t_wall_s, std::chrono::nanoseconds wait = std::chrono::nanoseconds(0));

  bus::RunState state() const { return state_; }
  FaultCode fault() const { return fault_; }
  bool stop_requested() const { return stop_; }
  const RunnerCounters& counters() const { return n_; }
  const RunnerResults& results() const { return res_; }
  double device_time_s() const { return bus_.device_time_s(); }
  const Operate& operate() const { return operate_; }  // for inspection (tests, reports)
  // Commands can also come from the process (e.g. --auto-start), not only the bus.
  void command(bus::CommandCode c);

 private:
  bool read(double t_wall_s, std::chrono::nanoseconds wait);
  void on_command(const bus::Command& c);
  void update(bool fresh);
  void write(double t_wall_s, bool fresh);
  void step_calibrate(const Eigen::Vector2d& q_raw_m);
  void step_trim(const Eigen::Vector2d& q_m);
  void step_operate(const Eigen::Vector2d& q_m);
  void enter(bus::RunState s);
  void fault(FaultCode f);

  RunnerConfig cfg_;        // first: the members below keep references to it
  RunnerCounters n_;
  BusSide bus_;
  Calibrate calibrate_;
  Trim trim_;
  Operate operate_;
  bus::RunState state_ = bus::RunState::Idle;
  FaultCode fault_ = FaultCode::None;
  bool stop_ = false;
  Eigen::Vector2d offset_m_ = Eigen::Vector2d::Zero();  // the front end's zero (CALIBRATE)
  bus::DriveVoltages drive_{};
  bool waited_for_job_ = false;  // lockstep: the last cycle blocked on the identification
  RunnerResults res_;
};

}  // namespace gyro
