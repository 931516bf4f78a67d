#include "gyro/runner/runner.hpp"

#include <algorithm>
#include <cmath>
#include "gyro/runner/commands.hpp"

namespace gyro {

using bus::CommandCode;
using bus::RunState;

const char* to_string(FaultCode f) {
  switch (f) {
    case FaultCode::None: return "none";
    case FaultCode::SampleDeadline: return "sample deadline";
    case FaultCode::TrimRefused: return "trim refused";
    case FaultCode::IdentificationFailed: return "identification failed";
    case FaultCode::VerificationFailed: return "trim verification failed";
    case FaultCode::DeflectionOutOfRange: return "deflection out of range";
    case FaultCode::BusOff: return "bus-off";
    case FaultCode::TransferFailed: return "record transfer failed";
    case FaultCode::CaptureFailed: return "capture failed";
    case FaultCode::FrontEndDeadline: return "front-end deadline";
  }
  return "?";
}

namespace {
const RunnerConfig& validated(const RunnerConfig& cfg) {
  validate(cfg);
  return cfg;
}
}  // namespace

Runner::Runner(const RunnerConfig& cfg, const bus::FrameCodec& codec, bus::Transport& bus)
    : cfg_(validated(cfg)),
      bus_(cfg_, codec, bus, n_),
      calibrate_(cfg_),
      trim_(cfg_),
      operate_(cfg_) {
  res_.states.reserve(64);
  res_.states.push_back(state_);
  drive_safe(drive_);
}

void Runner::command(CommandCode c) {
  bus::Command cmd;
  cmd.code = c;
  on_command(cmd);
}

void Runner::cycle(double t_wall_s, std::chrono::nanoseconds wait) {
  const bool fresh = read(t_wall_s, wait);
  if (!fresh) ++n_.periods_without_sample;
  // Lockstep: the source answers only after we write, so time spent waiting for our own
  // identification must not count as its silence.
  if (waited_for_job_) {
    bus_.restart_silence_clock(t_wall_s);
    waited_for_job_ = false;
  }
  // Deadline: in every active state a silent source ends in FAULT (safe output).
  if (state_ != RunState::Fault && state_ != RunState::Idle && bus_.have_sample() &&
      bus_.silent_for_s(t_wall_s) > cfg_.sample_deadline_s)
    fault(FaultCode::SampleDeadline);
  update(fresh);
  write(t_wall_s, fresh);
  ++n_.periods;
}

// ---- read -------------------------------------------------------------------------------

// Returns whether a new sample is in use.  Commands act at once, in bus order.
bool Runner::read(double t_wall_s, std::chrono::nanoseconds wait) {
  // Lockstep: one sample is one period.  Leave anything behind it for the next cycle
  // rather than pay a failed read every period (it is the bus's round trip we race).
  const bool lockstep_wait = wait.count() > 0;
  bool fresh = false;
  bus::Command cmd;
  for (;;) {
    const BusEvent ev = bus_.receive(t_wall_s, wait, cmd);
    wait = std::chrono::nanoseconds(0);
    switch (ev) {
      case BusEvent::None: return fresh;
      case BusEvent::BusOff: fault(FaultCode::BusOff); break;  // FAULT in any state, latched
      case BusEvent::Command: on_command(cmd); break;
      case BusEvent::Sample:
        fresh = true;
        if (lockstep_wait) return fresh;
        break;
    }
  }
}

void Runner::on_command(const bus::Command& c) {
  ++n_.commands;
  switch (command_action(state_, trim_.phase() == Trim::Phase::Done, c.code)) {
    case CommandAction::Refuse: ++n_.commands_refused; return;
    case CommandAction::StartCalibration: enter(RunState::Calibrate); return;
    case CommandAction::Operate: enter(RunState::Operate); return;
    case CommandAction::Rearm:
      fault_ = FaultCode::None;
      bus_.accept_new_source();
      enter(RunState::Idle);
      return;
    case CommandAction::Stop:
      stop_ = true;
      enter(RunState::Idle);
      return;
    case CommandAction::NotOurs:
      --n_.commands;  // addressed to the emulator
      ++n_.foreign_frames;
      return;
  }
}

// ---- update -----------------------------------------------------------------------------

// The transition: the new state's procedure starts from its entry (its first period is the
// next one with a sample), and the output is safe until then.
void Runner::enter(RunState s) {
  if (state_ != s) {
    state_ = s;
    if (res_.states.size() < res_.states.capacity()) res_.states.push_back(s);
    bus_.status_changed();
  }
  switch (s) {
    case RunState::Calibrate: calibrate_.reset(); break;
    case RunState::Trim: trim_.reset(); break;
    case RunState::Operate: operate_.reset(trim_.solution()); break;
    case RunState::Idle:
    case RunState::Fault: break;
  }
  drive_safe(drive_);
}

void Runner::fault(FaultCode f) {
  if (state_ == RunState::Fault) return;
  fault_ = f;
  ++n_.faults;
  enter(RunState::Fault);
}

void Runner::update(bool fresh) {
  if (!fresh) return;  // device time did not advance
  const Eigen::Vector2d& q_raw = bus_.q_raw_m();
  switch (state_) {
    case RunState::Idle:
    case RunState::Fault: drive_safe(drive_); break;
    case RunState::Calibrate: step_calibrate(q_raw); break;
    case RunState::Trim: step_trim(q_raw - offset_m_); break;
    case RunState::Operate: step_operate(q_raw - offset_m_); break;
  }
}

void Runner::step_calibrate(const Eigen::Vector2d& q_raw_m) {
  const ProcedureStatus st = calibrate_.update(q_raw_m, offset_m_, drive_, n_);
  waited_for_job_ = waited_for_job_ || st.waited_for_identification;
  if (st.recorded) {  // for reports and plots: a copy once per calibration, kept on failure
    res_.record_x_m = calibrate_.record().x_m;
    res_.record_y_m = calibrate_.record().y_m;
  }
  if (st.fault != FaultCode::None) return fault(st.fault);
  if (!st.finished) return;
  res_.id = calibrate_.identified();
  res_.identified = true;
  bus_.params_ready(&res_.id, false);
  enter(RunState::Trim);
}

void Runner::step_trim(const Eigen::Vector2d& q_m) {
  const ProcedureStatus st = trim_.update(q_m, res_.id, drive_, n_);
  waited_for_job_ = waited_for_job_ || st.waited_for_identification;
  if (st.trim_applied || st.fault == FaultCode::TrimRefused) res_.trim = trim_.solution();
  if (st.trim_applied) res_.trimmed = true;
  if (st.identified) {
    res_.verify = trim_.verification();
    bus_.params_ready(&res_.verify, true);
  }
  if (st.fault != FaultCode::None) return fault(st.fault);
  if (!st.finished) return;
  res_.verified = true;
  if (cfg_.auto_operate) enter(RunState::Operate);
}

void Runner::step_operate(const Eigen::Vector2d& q_m) {
  operate_.update(q_m, bus_.device_time_s(), drive_, n_);
  if (!operate_.running()) return;
  res_.operate_start_device_s = operate_.release_device_s();
  if (!operate_.angle_valid()) return;
  res_.phi_rad = operate_.phi_rad();
  res_.phi_device_s = operate_.phi_device_s();
  res_.a_m = operate_.a_m();
  res_.b_m = operate_.b_m();
}

// ---- write ------------------------------------------------------------------------------

// A drive goes out for every sample used, and every period in FAULT (safe output keeps
// coming, so the device's watchdog sees a live runner).  Otherwise, in lockstep, the
// retry.
void Runner::write(double t_wall_s, bool fresh) {
  if (fresh || state_ == RunState::Fault) {
    AngleReport angle;
    angle.valid = state_ == RunState::Operate && operate_.angle_valid();
    angle.device_time_ns = static_cast<std::uint64_t>(std::llround(std::max(0.0, res_.phi_device_s) * 1e9));
    angle.phi_rad = res_.phi_rad;
    angle.a_m = res_.a_m;
    angle.b_m = res_.b_m;
    bus_.write(t_wall_s, drive_, state_, fault_, angle);
  } else {
    bus_.retry_if_due(t_wall_s);
  }
}

}  // namespace gyro
