// The runner in front-end mode (docs/frontend.md §8): the sample mode's state machine,
//   IDLE --StartCalibration--> CALIBRATE --> TRIM --(auto_operate, or Operate)--> OPERATE
//   any --no telemetry for sample_deadline_s, a failed capture or transfer, a refused
//         trim, a failed verification--> FAULT (SetMode Safe, again every fe_safe_every_s)
//   FAULT --Rearm--> IDLE;  any --Stop--> IDLE and the process ends,
// with the same commands, counters, Status and IdentifiedParams frames, and the same public
// surface as Runner; the procedures are front-end mode's (frontend_procedures.hpp), and
// every telemetry frame is answered by one AngleRate, in every state (the heartbeat;
// flagged valid in OPERATE).
//
// cycle() = read (drain the bus; the newest telemetry is used, ISO-TP segments go to the
// record channel) -> update (the state's procedure, its FeCommands and DcVoltages into an
// outbox) -> write (the outbox, then the AngleRate, then Status / IdentifiedParams).  It
// owns no clock and no thread but the identification worker; the pacing (lockstep: wait
// for the next telemetry; realtime: the loop rate) is gyro-rt's.  Real-time safe in IDLE,
// FAULT and OPERATE; CALIBRATE and TRIM allocate while a record arrives (FeCapture).
#pragma once

#include <chrono>
#include <cstdint>

#include "gyro/bus/codec.hpp"
#include "gyro/bus/message_channel.hpp"
#include "gyro/bus/transport.hpp"
#include "gyro/runner/frontend_bus_side.hpp"
#include "gyro/runner/frontend_capture.hpp"
#include "gyro/runner/frontend_procedures.hpp"
#include "gyro/runner/runner.hpp"
#include "gyro/runner/runner_config.hpp"
#include "gyro/runner/runner_status.hpp"

namespace gyro {

// What front-end mode did beyond RunnerResults, for reports.
struct FrontEndReport {
  double calibrate_bias_V = 0;
  double capture_V = 0, verify_capture_V = 0;  // the two captures' deflection voltages
  FeLoopSettings loops;                         // what OPERATE's entry sent
  TrimSolution trim_now;                        // the trim in use (re-trims included)
  std::uint64_t retrims = 0;
  double retrim_c_N_per_m = 0, retrim_s_N_per_m = 0;  // moved into the trim so far
  double a_m = 0, u_Q_V_per_m = 0;              // the last telemetry's amplitude and effort
  std::uint16_t status = 0;                     // ... and its status bits
  std::uint8_t record_id = 0;                   // the last capture's
  std::size_t blocks = 0;                       // ... its block count
  int block_requests = 0;                       // ... and the request rounds it took
};

class FrontEndRunner {
 public:
  // `records`: the record channel (KernelIsoTpChannel on SocketCAN; a FrameIsoTpChannel
  // over `bus` that does not read the transport itself, fed by this runner, otherwise).
  // Throws std::invalid_argument (validate(cfg)) before anything is built.
  FrontEndRunner(const RunnerConfig& cfg, const bus::FrameCodec& codec, bus::Transport& bus,
                 bus::MessageChannel& records);

  void cycle(double t_wall_s, std::chrono::nanoseconds wait = std::chrono::nanoseconds(0));

  bus::RunState state() const { return state_; }
  FaultCode fault() const { return fault_; }
  bool stop_requested() const { return stop_; }
  const RunnerCounters& counters() const { return n_; }
  const RunnerResults& results() const { return res_; }
  const FrontEndReport& frontend() const { return fe_; }
  double device_time_s() const { return bus_.device_time_s(); }
  void command(bus::CommandCode c);

 private:
  bool read(double t_wall_s, std::chrono::nanoseconds wait);
  void on_command(const bus::Command& c);
  void check_front_end(bool fresh);
  void update(bool fresh, double t_wall_s);
  void safe(const bus::FeTelemetry* tm, double t_wall_s);
  void step_calibrate(const bus::FeTelemetry* tm, double t_wall_s);
  void step_trim(const bus::FeTelemetry* tm, double t_wall_s);
  void step_operate(const bus::FeTelemetry* tm);
  void enter(bus::RunState s);
  void fault(FaultCode f);
  std::uint8_t next_record_id();

  RunnerConfig cfg_;  // first: the members below keep references to it
  RunnerCounters n_;
  FrontEndBusSide bus_;
  FeCapture capture_;
  FeCalibrate calibrate_;
  FeTrim trim_;
  FeOperate operate_;
  bus::RunState state_ = bus::RunState::Idle;
  FaultCode fault_ = FaultCode::None;
  bool stop_ = false;
  FeOutbox out_;
  bool safe_due_ = true;           // SetMode Safe with the next write
  double last_safe_wall_s_ = -1e300;
  bool deadline_clear_ = false;    // the front end's deadline bit was clear in this state
  bool waited_for_job_ = false;
  std::uint8_t record_id_ = 0;
  RunnerResults res_;
  FrontEndReport fe_;
};

}  // namespace gyro
