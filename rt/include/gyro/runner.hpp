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
#include "gyro/control.hpp"
#include "gyro/estimator.hpp"
#include "gyro/identification.hpp"
#include "gyro/readout.hpp"
#include "gyro/trim.hpp"

namespace gyro {

struct RunnerConfig {
  DeviceParams nominal;              // m, nominal kn and the electrode geometry
  double control_rate_Hz = 200e3;    // one sample and one drive frame per period
  double noise_m = 1e-9;             // expected sensor noise (estimator)
  double voltage_limit_V = 20.0;     // no electrode is ever commanded beyond this
  double trim_margin_N_per_m = 0.05; // refuse trims leaving less tuned stiffness (must be > 0)
  double sample_deadline_s = 0.05;   // no valid sample for this long -> FAULT
  // Lockstep: no new sample this long after our last drive -> send that drive again.  The
  // emulator answers a repeated drive by re-sending its last sample (a lost sample) or
  // takes it as the drive it never got (a lost drive), so a lost frame costs one retry,
  // not the deadline.  0: never.
  double lockstep_retry_s = 5e-3;
  // calibration
  double settle_s = 0.5e-3;          // at 0 V before anything (front-end offset)
  double deflect_x_m = 0.1e-6;       // deflect-and-release amplitude
  double ramp_s = 3e-3;              // quasi-static ramp of the deflecting force
  double record_s = 20e-3;           // identification record (alpha std ~ T^-1/2, f ~ T^-3/2)
  double verify_deflect_m = 0.01e-6; // verification record after the trim
  double verify_record_s = 10e-3;
  double max_residual_h_rel = 0.005; // verification: worse -> FAULT
  // operate
  double operate_amplitude_m = 0.1e-6;
  double quiet_s = 3e-3;             // damp residual motion before exciting the pattern
  double quiet_rate_per_s = 3e3;     // ... at this velocity-feedback decay rate
  double energy_rate_per_s = 200.0;  // amplitude loop (eq. 28, sign corrected); 0: off
  // Estimator process noise.  Its model has no Coriolis term (the rate is what we measure),
  // so too low a value biases P and the feedback drags the pattern; too high passes the
  // sensor noise into the feedback.  150 balances both at 1 nm and 300 rad/s (README).
  double estimator_accel_noise_m_per_s2 = 150.0;
  double feedback_rate_per_s = 1e4;  // quadrature loop: ellipticity decay rate
  double v_feedback_max_V = 5.0;
  bool auto_operate = true;          // TRIM done -> OPERATE without a command
  // Lockstep: device time stops while the runner does not answer, so the runner waits
  // for its identification (deterministic).  Realtime: it keeps the loop running.
  bool lockstep = true;
  int status_every = 2000;           // periods between Status frames (and on change)
  int angle_every = 200;             // periods between AngleOutput frames
};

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
