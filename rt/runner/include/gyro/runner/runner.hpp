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
#pragma once

#include <array>
#include <chrono>
#include <cstdint>
#include <future>
#include <string>
#include <vector>

#include "gyro/bus/codec.hpp"
#include "gyro/bus/sequence.hpp"
#include "gyro/bus/transport.hpp"
#include "gyro/control/control.hpp"
#include "gyro/control/estimator.hpp"
#include "gyro/identification/identification.hpp"
#include "gyro/model/readout.hpp"
#include "gyro/runner/runner_config.hpp"
#include "gyro/trim/trim.hpp"

namespace gyro {

enum class FaultCode : std::uint16_t {
  None = 0,
  SampleDeadline = 1,
  TrimRefused = 2,
  IdentificationFailed = 3,
  VerificationFailed = 4,
  DeflectionOutOfRange = 5,
  BusOff = 6,                // an error frame reported bus-off (CAN_ERR_BUSOFF)
};
const char* to_string(FaultCode f);

struct RunnerCounters {
  std::uint64_t periods = 0;
  std::uint64_t samples = 0;          // valid samples used
  std::uint64_t frames_received = 0;
  std::uint64_t bad_frames = 0;       // any decode status other than Ok
  std::array<std::uint64_t, 7> bad_by_status{};  // indexed by CodecStatus
  std::uint64_t foreign_frames = 0;   // valid frames not for us (status of others, ...)
  std::uint64_t stale_samples = 0;    // seq not newer than the last one used
  std::uint64_t sequence_errors = 0;  // lockstep: seq ahead of the next one (never used)
  std::uint64_t samples_lost = 0;     // sequence gaps
  std::uint64_t periods_without_sample = 0;
  std::uint64_t commands = 0, commands_refused = 0;
  std::uint64_t error_frames = 0;     // CAN error frames (also in bad_frames, ErrorFrame)
  std::uint64_t bus_off = 0;          // ... of them reporting bus-off (-> FAULT BusOff)
  std::uint64_t drive_resends = 0;    // lockstep retries (lockstep_retry_s)
  std::uint64_t voltage_clamps = 0;
  std::uint64_t frames_sent = 0, send_errors = 0;
  std::uint64_t faults = 0;
};

// What the runner found and did, for reports.
struct RunnerResults {
  bool identified = false, trimmed = false, verified = false;
  Identified id;                    // mechanical (kn, h, alpha, Q)
  TrimSolution trim;
  Identified verify;                // on the trimmed device
  double operate_start_device_s = -1;
  double phi_rad = 0;               // precession angle since the start of OPERATE
  double a_m = 0, b_m = 0;
  std::vector<double> record_x_m, record_y_m;  // the identification record (for plots)
  std::vector<bus::RunState> states;           // every state entered, in order
};

class Runner {
 public:
  Runner(const RunnerConfig& cfg, const bus::FrameCodec& codec, bus::Transport& bus);
  ~Runner();

  // One period: drain the bus, use the newest valid sample, step the state machine, write
  // the drive frame (and status/params/angle frames when due).  t_wall_s is the pacing
  // policy's clock (for the deadline only).  Real-time safe.
  // `wait` (lockstep pacing) lets the first receive block until a frame arrives; the
  // realtime policy passes zero.
  void cycle(double t_wall_s, std::chrono::nanoseconds wait = std::chrono::nanoseconds(0));

  bus::RunState state() const { return state_; }
  FaultCode fault() const { return fault_; }
  bool stop_requested() const { return stop_; }
  const RunnerCounters& counters() const { return n_; }
  const RunnerResults& results() const { return res_; }
  double device_time_s() const { return t_dev_; }
  // Commands can also come from the process (e.g. --auto-start), not only the bus.
  void command(bus::CommandCode c);

 private:
  enum class Phase { None, Settle, Quiet, Ramp, Record, Identify, Apply, Done };
  void read(double t_wall_s, std::chrono::nanoseconds wait, bool& have_sample);
  void on_command(const bus::Command& c);
  void update(bool have_sample);
  void write();
  void enter(bus::RunState s);
  void fault(FaultCode f);
  void drive_safe();
  void set_drive(const DriveVoltages& v);
  void start_identification(double kn_nom);
  void step_calibrate();
  void step_trim();
  void step_operate();
  bool job_ready();

  RunnerConfig cfg_;
  const bus::FrameCodec& codec_;
  bus::Transport& bus_;
  double dt_;
  // input
  bus::CapacitanceSample sample_{};
  bool have_any_sample_ = false;
  std::uint16_t last_seq_ = 0;
  double last_sample_wall_ = 0;
  bus::SequenceTracker seq_tracker_{16};
  Eigen::Vector2d q_ = Eigen::Vector2d::Zero();  // front-end deflection (m)
  Eigen::Vector2d offset_ = Eigen::Vector2d::Zero();
  double t_dev_ = 0;
  // state
  bus::RunState state_ = bus::RunState::Idle;
  FaultCode fault_ = FaultCode::None;
  bool stop_ = false;
  Phase phase_ = Phase::None;
  long phase_n_ = 0;           // periods in the current phase
  Eigen::Vector2d acc_ = Eigen::Vector2d::Zero();
  Record rec_;                 // preallocated record buffer
  std::size_t rec_capacity_ = 0;
  std::future<Identified> job_;
  bool waited_for_job_ = false;  // lockstep: the last cycle blocked on the identification
  // output
  bus::DriveVoltages drive_{};
  DriveVoltages ff_{};         // feedforward voltages in force
  DualStageController ctl_;
  StateEstimator est_;
  PatternAngleTracker phi_;
  EnergyController energy_;
  double omega_eff_ = 0;
  Eigen::Vector2d F_prev_ = Eigen::Vector2d::Zero();
  std::uint16_t drive_seq_ = 0;
  bool drive_sent_ = false;    // a drive frame went out (lockstep retries repeat it)
  double last_drive_wall_ = 0;
  bus::CanFrame last_drive_frame_{};
  std::uint8_t status_seq_ = 0, params_seq_ = 0, angle_seq_ = 0;
  bool status_due_ = true, params_due_ = false;
  const Identified* params_src_ = nullptr;  // what the next IdentifiedParams frame carries
  RunnerCounters n_;
  RunnerResults res_;
};

}  // namespace gyro
