#include "gyro/runner/frontend_runner.hpp"

#include "gyro/runner/commands.hpp"

namespace gyro {

using bus::RunState;

namespace {
const RunnerConfig& validated(const RunnerConfig& cfg) {
  validate(cfg);
  return cfg;
}
}  // namespace

FrontEndRunner::FrontEndRunner(const RunnerConfig& cfg, const bus::FrameCodec& codec, bus::Transport& bus,
                               bus::MessageChannel& records)
    : cfg_(validated(cfg)),
      bus_(cfg_, codec, bus, n_, dynamic_cast<bus::FrameIsoTpChannel*>(&records)),
      capture_(cfg_, records),
      calibrate_(cfg_, capture_),
      trim_(cfg_, capture_),
      operate_(cfg_) {
  res_.states.reserve(64);
  res_.states.push_back(state_);
  res_.fault_reason.reserve(256);
  fe_.calibrate_bias_V = cfg_.calibrate_bias_V;
}

void FrontEndRunner::command(bus::CommandCode c) {
  bus::Command cmd;
  cmd.code = c;
  on_command(cmd);
}

void FrontEndRunner::cycle(double t_wall_s, std::chrono::nanoseconds wait) {
  const bool fresh = read(t_wall_s, wait);
  if (!fresh) ++n_.periods_without_sample;
  // Lockstep: the front end answers only after we write, so time spent waiting for our
  // own identification is not its silence.
  if (waited_for_job_) {
    bus_.restart_silence_clock(t_wall_s);
    waited_for_job_ = false;
  }
  capture_.pump(t_wall_s, bus_.take_segment_activity());
  if (state_ != RunState::Fault && state_ != RunState::Idle && bus_.have_telemetry() &&
      bus_.silent_for_s(t_wall_s) > cfg_.sample_deadline_s)
    fault(FaultCode::SampleDeadline);
  check_front_end(fresh);
  update(fresh, t_wall_s);
  const AngleRateReport angle = state_ == RunState::Operate ? operate_.report() : AngleRateReport{};
  bus_.write(out_, fresh, angle, state_, fault_);
  ++n_.periods;
}

// ---- read -------------------------------------------------------------------------------

bool FrontEndRunner::read(double t_wall_s, std::chrono::nanoseconds wait) {
  const bool lockstep_wait = wait.count() > 0;
  bool fresh = false;
  bus::Command cmd;
  for (;;) {
    const FeBusEvent ev = bus_.receive(t_wall_s, wait, cmd);
    wait = std::chrono::nanoseconds(0);
    switch (ev) {
      case FeBusEvent::None: return fresh;
      case FeBusEvent::BusOff: fault(FaultCode::BusOff); break;
      case FeBusEvent::Command: on_command(cmd); break;
      case FeBusEvent::Telemetry:
        fresh = true;
        if (lockstep_wait) return fresh;  // one telemetry is one tick
        break;
    }
  }
}

void FrontEndRunner::on_command(const bus::Command& c) {
  ++n_.commands;
  switch (command_action(state_, trim_.phase() == FeTrim::Phase::Done, c.code)) {
    case CommandAction::Refuse: ++n_.commands_refused; return;
    case CommandAction::StartCalibration: enter(RunState::Calibrate); return;
    case CommandAction::Operate: enter(RunState::Operate); return;
    case CommandAction::Rearm:
      fault_ = FaultCode::None;
      res_.fault_reason.clear();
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

// What the front end says of itself: the mass at the stop, or its own deadline tripped
// (it put the electrodes at 0 V: the trim and the loops are gone) in an active state.
void FrontEndRunner::check_front_end(bool fresh) {
  if (!fresh || state_ == RunState::Idle || state_ == RunState::Fault) return;
  const std::uint16_t st = bus_.telemetry().status;
  if (st & bus::kFePullIn) return fault(FaultCode::DeflectionOutOfRange);
  if (!(st & bus::kFeDeadline)) deadline_clear_ = true;
  else if (deadline_clear_) fault(FaultCode::FrontEndDeadline);  // newly tripped, not left over
}

// ---- update -----------------------------------------------------------------------------

void FrontEndRunner::enter(RunState s) {
  if (state_ != s) {
    state_ = s;
    if (res_.states.size() < res_.states.capacity()) res_.states.push_back(s);
    bus_.status_changed();
  }
  deadline_clear_ = false;
  switch (s) {
    case RunState::Calibrate: calibrate_.reset(next_record_id()); break;
    case RunState::Trim: trim_.reset(next_record_id()); break;
    case RunState::Operate: operate_.reset(trim_.solution(), res_.id); break;
    case RunState::Idle:
    case RunState::Fault:
      capture_.abandon();
      safe_due_ = true;
      break;
  }
}

void FrontEndRunner::fault(FaultCode f) {
  if (state_ == RunState::Fault) return;
  fault_ = f;
  ++n_.faults;
  // The capture's own words when it failed (e.g. "record 3: block 7 of 17 missing after 3
  // requests (CRC mismatch)"); the code's name otherwise.
  const bool from_capture = capture_.phase() == FeCapture::Phase::Failed && !capture_.failure_reason().empty();
  res_.fault_reason = from_capture ? capture_.failure_reason().c_str() : to_string(f);
  out_.clear();
  enter(RunState::Fault);
}

std::uint8_t FrontEndRunner::next_record_id() {
  record_id_ = static_cast<std::uint8_t>(record_id_ % 255 + 1);  // 1..255
  fe_.record_id = record_id_;
  return record_id_;
}

void FrontEndRunner::update(bool fresh, double t_wall_s) {
  out_.clear();
  const bus::FeTelemetry* tm = fresh ? &bus_.telemetry() : nullptr;
  if (tm) {
    fe_.a_m = std::sqrt(std::max(0.0, bus::averaged_variables(*tm).E));
    fe_.u_Q_V_per_m = tm->u_Q_V_per_m;
    fe_.status = tm->status;
  }
  switch (state_) {
    case RunState::Idle:
    case RunState::Fault: safe(tm, t_wall_s); break;
    case RunState::Calibrate: step_calibrate(tm, t_wall_s); break;
    case RunState::Trim: step_trim(tm, t_wall_s); break;
    case RunState::Operate: step_operate(tm); break;
  }
  // A state left this period for IDLE or FAULT: its procedure's frames are dropped, Safe
  // goes out instead.
  if ((state_ == RunState::Idle || state_ == RunState::Fault) && safe_due_) safe(tm, t_wall_s);
  n_.capture_repeats = capture_.repeats();
  fe_.blocks = capture_.assembler().block_count();
  fe_.block_requests = capture_.assembler().requests_made();
}

// IDLE and FAULT: SetMode Safe at the entry; then again every fe_safe_every_s in FAULT
// ("keeps sending it"), and in IDLE when the front end is seen in another mode.
void FrontEndRunner::safe(const bus::FeTelemetry* tm, double t_wall_s) {
  const bool again = t_wall_s - last_safe_wall_s_ >= cfg_.fe_safe_every_s;
  const bool wanted = safe_due_ || (again && (state_ == RunState::Fault || (tm && tm->mode != bus::FeMode::Safe)));
  if (!wanted) return;
  out_.set_mode(bus::FeMode::Safe);
  safe_due_ = false;
  last_safe_wall_s_ = t_wall_s;
}

void FrontEndRunner::step_calibrate(const bus::FeTelemetry* tm, double t_wall_s) {
  const ProcedureStatus st = calibrate_.update(tm, bus_.device_time_s(), t_wall_s, out_);
  waited_for_job_ = waited_for_job_ || st.waited_for_identification;
  fe_.capture_V = capture_.capture_V();
  if (st.recorded) {  // for reports and plots: a copy once per calibration
    res_.record_x_m = capture_.record().x_m;
    res_.record_y_m = capture_.record().y_m;
    res_.record_fs_Hz = capture_.record().fs_Hz;
  }
  if (st.fault != FaultCode::None) return fault(st.fault);
  if (!st.finished) return;
  res_.id = calibrate_.identified();
  res_.identified = true;
  bus_.params_ready(&res_.id, false);
  enter(RunState::Trim);
}

void FrontEndRunner::step_trim(const bus::FeTelemetry* tm, double t_wall_s) {
  const ProcedureStatus st = trim_.update(tm, res_.id, bus_.device_time_s(), t_wall_s, out_);
  waited_for_job_ = waited_for_job_ || st.waited_for_identification;
  if (st.trim_applied || st.fault == FaultCode::TrimRefused) res_.trim = fe_.trim_now = trim_.solution();
  if (st.trim_applied) {
    res_.trimmed = true;
    fe_.verify_capture_V = capture_.capture_V();
  }
  if (st.identified) {
    res_.verify = trim_.verification();
    bus_.params_ready(&res_.verify, true);
  }
  if (st.fault != FaultCode::None) return fault(st.fault);
  if (!st.finished) return;
  res_.verified = true;
  if (cfg_.auto_operate) enter(RunState::Operate);
}

void FrontEndRunner::step_operate(const bus::FeTelemetry* tm) {
  const ProcedureStatus st = operate_.update(tm, bus_.dt_s(), bus_.device_time_s(), out_);
  fe_.loops = operate_.settings();
  if (st.fault != FaultCode::None) return fault(st.fault);
  if (out_.dc_due) ++n_.retrims;
  fe_.retrims = operate_.retrims();
  fe_.trim_now = operate_.trim();
  fe_.retrim_c_N_per_m = operate_.retrim_c_N_per_m();
  fe_.retrim_s_N_per_m = operate_.retrim_s_N_per_m();
  res_.operate_start_device_s = operate_.start_device_s();
  res_.phi_rad = operate_.phi_rad();
  res_.phi_device_s = operate_.started() ? device_time_s() - operate_.age_s() : -1.0;
  res_.rate_rad_s = operate_.rate_rad_s();
  res_.a_m = operate_.amplitude_m();
}

}  // namespace gyro
