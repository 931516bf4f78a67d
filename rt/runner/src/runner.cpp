#include "gyro/runner/runner.hpp"

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "gyro/model/electrostatics.hpp"
#include "gyro/model/readout.hpp"

namespace gyro {

using bus::CodecStatus;
using bus::CommandCode;
using bus::RunState;

namespace {
constexpr std::uint32_t kCanErrBusOff = 0x040;  // CAN_ERR_BUSOFF (linux/can/error.h)
}  // namespace

const char* to_string(FaultCode f) {
  switch (f) {
    case FaultCode::None: return "none";
    case FaultCode::SampleDeadline: return "sample deadline";
    case FaultCode::TrimRefused: return "trim refused";
    case FaultCode::IdentificationFailed: return "identification failed";
    case FaultCode::VerificationFailed: return "trim verification failed";
    case FaultCode::DeflectionOutOfRange: return "deflection out of range";
    case FaultCode::BusOff: return "bus-off";
  }
  return "?";
}

Runner::Runner(const RunnerConfig& cfg, const bus::FrameCodec& codec, bus::Transport& bus)
    : cfg_(cfg), codec_(codec), bus_(bus), dt_(1.0 / cfg.control_rate_Hz) {
  validate(cfg_);
  const double rec_samples = std::ceil(std::max(cfg_.record_s, cfg_.verify_record_s) * cfg_.control_rate_Hz);
  rec_capacity_ = static_cast<std::size_t>(rec_samples) + 1;
  rec_.x_m.reserve(rec_capacity_);
  rec_.y_m.reserve(rec_capacity_);
  rec_.fs_Hz = cfg_.control_rate_Hz;
  res_.states.reserve(64);
  res_.states.push_back(state_);
  drive_safe();
}

Runner::~Runner() {
  if (job_.valid()) job_.wait();
}

void Runner::command(CommandCode c) {
  bus::Command cmd;
  cmd.code = c;
  on_command(cmd);
}

void Runner::cycle(double t_wall_s, std::chrono::nanoseconds wait) {
  bool fresh = false;
  read(t_wall_s, wait, fresh);
  // Deadline: in every active state a silent source ends in FAULT (safe output).
  if (!fresh) ++n_.periods_without_sample;
  // Lockstep: the source answers only after we write, so time spent waiting for our own
  // identification must not count as its silence.
  if (waited_for_job_) {
    last_sample_wall_ = t_wall_s;
    waited_for_job_ = false;
  }
  if (state_ != RunState::Fault && state_ != RunState::Idle && have_any_sample_ &&
      t_wall_s - last_sample_wall_ > cfg_.sample_deadline_s)
    fault(FaultCode::SampleDeadline);
  update(fresh);
  if (fresh || state_ == RunState::Fault) {
    write();
    last_drive_wall_ = t_wall_s;
  } else if (cfg_.lockstep && cfg_.lockstep_retry_s > 0 && drive_sent_ && have_any_sample_ &&
             t_wall_s - last_drive_wall_ >= cfg_.lockstep_retry_s) {
    // Lockstep: our drive or the sample answering it was lost (or is late): say it again.
    if (bus_.send(last_drive_frame_) == bus::IoStatus::Ok) ++n_.frames_sent; else ++n_.send_errors;
    ++n_.drive_resends;
    last_drive_wall_ = t_wall_s;
  }
  ++n_.periods;
}

// ---- read -------------------------------------------------------------------------------

void Runner::read(double t_wall, std::chrono::nanoseconds wait, bool& fresh) {
  bus::CanFrame f;
  const bool lockstep_wait = wait.count() > 0;
  while (bus_.receive(f, wait) == bus::IoStatus::Ok) {
    wait = std::chrono::nanoseconds(0);  // only the first receive may block
    ++n_.frames_received;
    if (f.error) {
      // The controller's bus errors: counted; bus-off means our node is off the bus, so
      // nothing we send arrives: FAULT (safe output, latched) in any state.
      ++n_.error_frames;
      if (f.id & kCanErrBusOff) {
        ++n_.bus_off;
        fault(FaultCode::BusOff);
      }
    }
    bus::Message m;
    const CodecStatus st = codec_.decode(f, m);
    if (st != CodecStatus::Ok) {
      // Foreign IDs on a shared bus are not errors of ours, but they are counted.
      ++n_.bad_frames;
      ++n_.bad_by_status[static_cast<std::size_t>(st)];
      continue;
    }
    if (const auto* s = std::get_if<bus::CapacitanceSample>(&m)) {
      // Lockstep: the source sends seq + 1 only after our drive answering seq, and
      // re-sends seq itself when something was lost; a number further ahead is not the
      // device's (another node's, or a restarted source before the re-arm): never used,
      // and kept out of the tracker so that the real next sample is still in order.
      if (cfg_.lockstep && have_any_sample_ &&
          static_cast<std::uint16_t>(s->seq - last_seq_) >= 2 &&
          static_cast<std::uint16_t>(s->seq - last_seq_) < 0x8000) {
        ++n_.sequence_errors;
        continue;
      }
      std::array<double, 8> C;
      for (int k = 0; k < 8; ++k) C[k] = s->C_fF[k] * 1e-15;
      const Eigen::Vector2d q_raw = deflection_from_capacitances(cfg_.nominal.el, C);
      if (!q_raw.allFinite() || q_raw.cwiseAbs().maxCoeff() >= cfg_.nominal.el.d_m) {
        // Before the tracker: a bad frame must not take the number of the good one.
        ++n_.bad_frames;
        ++n_.bad_by_status[static_cast<std::size_t>(CodecStatus::OutOfRange)];
        continue;
      }
      const bus::SeqEvent ev = seq_tracker_.update(s->seq);
      n_.samples_lost = seq_tracker_.stats().lost;
      if (have_any_sample_ && ev != bus::SeqEvent::InOrder && ev != bus::SeqEvent::Gap) {
        ++n_.stale_samples;  // repeated, reordered or old: never used
        continue;
      }
      sample_ = *s;
      last_seq_ = s->seq;
      q_ = q_raw - offset_;
      have_any_sample_ = true;
      last_sample_wall_ = t_wall;
      t_dev_ = static_cast<double>(s->device_time_ns) * 1e-9;
      fresh = true;
      ++n_.samples;
      // Lockstep: one sample is one period.  Leave anything behind it for the next cycle
      // rather than pay a failed read every period (it is the bus's round trip we race).
      if (lockstep_wait) break;
    } else if (const auto* c = std::get_if<bus::Command>(&m)) {
      on_command(*c);
    } else {
      ++n_.foreign_frames;  // drive frames of another runner, status of others, ...
    }
  }
}

void Runner::on_command(const bus::Command& c) {
  ++n_.commands;
  auto refuse = [&] { ++n_.commands_refused; };
  switch (c.code) {
    case CommandCode::StartCalibration:
      if (state_ != RunState::Idle) return refuse();
      enter(RunState::Calibrate);
      return;
    case CommandCode::Operate:
      if (!(state_ == RunState::Trim && phase_ == Phase::Done)) return refuse();
      enter(RunState::Operate);
      return;
    case CommandCode::Rearm:
      if (state_ != RunState::Fault) return refuse();
      fault_ = FaultCode::None;
      // The source may have restarted (its sequence starts again): accept it afresh.
      seq_tracker_.reset();
      have_any_sample_ = false;
      enter(RunState::Idle);
      return;
    case CommandCode::Stop:
      stop_ = true;
      enter(RunState::Idle);
      return;
    default:
      --n_.commands;  // addressed to the emulator
      ++n_.foreign_frames;
      return;
  }
}

// ---- update -----------------------------------------------------------------------------

void Runner::enter(RunState s) {
  if (state_ != s) {
    state_ = s;
    if (res_.states.size() < res_.states.capacity()) res_.states.push_back(s);
    status_due_ = true;
  }
  phase_ = (s == RunState::Idle || s == RunState::Fault) ? Phase::None : Phase::Settle;
  phase_n_ = 0;
  acc_.setZero();
  if (s != RunState::Operate && s != RunState::Trim) ff_ = DriveVoltages{};
  drive_safe();
}

void Runner::fault(FaultCode f) {
  if (state_ == RunState::Fault) return;
  fault_ = f;
  ++n_.faults;
  enter(RunState::Fault);
}

void Runner::drive_safe() {
  drive_.mode = bus::DriveMode::Safe;
  drive_.V.fill(0.0);
}

void Runner::set_drive(const DriveVoltages& v) {
  const ElectrodeVoltages V = electrode_voltages(v);
  for (int k = 0; k < 4; ++k) {
    drive_.V[k] = V.Vx[k];
    drive_.V[4 + k] = V.Vy[k];
  }
  const double lim = cfg_.voltage_limit_V;
  for (auto& x : drive_.V) {
    if (!std::isfinite(x)) x = 0.0;
    if (std::abs(x) > lim) {
      x = std::clamp(x, -lim, lim);
      ++n_.voltage_clamps;
    }
  }
  drive_.mode = state_ == RunState::Operate ? bus::DriveMode::Operate : bus::DriveMode::Excite;
}

void Runner::start_identification(double kn_nom) {
  // Copy the record into the job (the only allocation, once per identification).
  job_ = std::async(std::launch::async, [r = rec_, m = cfg_.nominal.m_kg, kn_nom] {
    // The worker must not compete with the real-time loop: drop to SCHED_OTHER (a
    // SCHED_FIFO loop's threads inherit its policy).
    sched_param sp{};
    sp.sched_priority = 0;
    pthread_setschedparam(pthread_self(), SCHED_OTHER, &sp);
    PreciseOptions opt;
    opt.estimate_rate = true;  // the device may be turning while it is calibrated
    return identify_precise(r, m, kn_nom, opt);
  });
}

bool Runner::job_ready() {
  if (cfg_.lockstep) {
    job_.wait();
    waited_for_job_ = true;  // our own stall, not the source's silence (see cycle())
  }
  return job_.wait_for(std::chrono::seconds(0)) == std::future_status::ready;
}

void Runner::update(bool fresh) {
  if (!fresh) return;  // device time did not advance
  const RunState before = state_;
  const Phase phase_before = phase_;
  switch (state_) {
    case RunState::Idle:
    case RunState::Fault: drive_safe(); break;
    case RunState::Calibrate: step_calibrate(); break;
    case RunState::Trim: step_trim(); break;
    case RunState::Operate: step_operate(); break;
  }
  // phase_n_ counts the periods already spent in the current phase.
  if (state_ == before && phase_ == phase_before) {
    ++phase_n_;
  } else {
    phase_n_ = 0;
  }
}

namespace {
long periods(double s, double fs) { return std::max(1L, std::lround(s * fs)); }
}  // namespace

// Deflect-and-release: ramp the pull of electrodes x1, x2 (V^2 linear in time, so the
// force rises smoothly and the mass follows quasi-statically), then ground everything and
// record the free vibration.
void Runner::step_calibrate() {
  const double fs = cfg_.control_rate_Hz;
  const auto& el = cfg_.nominal.el;
  switch (phase_) {
    case Phase::Settle:
      drive_safe();
      acc_ += q_ + offset_;
      if (phase_n_ + 1 >= periods(cfg_.settle_s, fs)) {
        offset_ = acc_ / static_cast<double>(phase_n_ + 1);  // the front end's zero
        phase_ = Phase::Ramp;
      }
      break;
    case Phase::Ramp: {
      const long N = periods(cfg_.ramp_s, fs);
      const double x0 = cfg_.deflect_x_m, d = el.d_m;
      // static balance kn x0 = eps0 t g V^2 / (d - x0)^2
      const double V2 = cfg_.nominal.kn_N_per_m * x0 * (d - x0) * (d - x0) /
                        (el.eps0_F_per_m * el.t_m * el.g_m);
      const double Vk = std::sqrt(V2 * std::min(1.0, static_cast<double>(phase_n_ + 1) / N));
      drive_.V.fill(0.0);
      drive_.V[0] = drive_.V[1] = std::min(Vk, cfg_.voltage_limit_V);
      if (Vk > cfg_.voltage_limit_V) ++n_.voltage_clamps;
      drive_.mode = bus::DriveMode::Excite;
      if (phase_n_ + 1 >= N + periods(0.2e-3, fs)) {
        phase_ = Phase::Record;
        rec_.x_m.clear();
        rec_.y_m.clear();
        rec_.F_N.clear();
        drive_safe();  // release
      }
      break;
    }
    case Phase::Record:
      drive_safe();
      drive_.mode = bus::DriveMode::Free;
      rec_.x_m.push_back(q_.x());
      rec_.y_m.push_back(q_.y());
      if (static_cast<long>(rec_.x_m.size()) >= periods(cfg_.record_s, fs)) {
        res_.record_x_m = rec_.x_m;
        res_.record_y_m = rec_.y_m;
        start_identification(cfg_.nominal.kn_N_per_m);
        phase_ = Phase::Identify;
      }
      break;
    case Phase::Identify:
      drive_safe();
      if (job_ready()) {
        try {
          res_.id = job_.get();
          res_.identified = true;
          params_src_ = &res_.id;
          params_due_ = true;
          enter(RunState::Trim);
        } catch (const std::exception&) {
          fault(FaultCode::IdentificationFailed);
        }
      }
      break;
    default: break;
  }
}

void Runner::step_trim() {
  const double fs = cfg_.control_rate_Hz;
  switch (phase_) {
    case Phase::Settle: {
      if (phase_n_ == 0) {
        DeviceParams mech = cfg_.nominal;
        mech.kn_N_per_m = res_.id.kn_N_per_m;
        mech.h_N_per_m = res_.id.h_N_per_m;
        mech.alpha_rad = res_.id.alpha_rad;
        try {
          res_.trim = solve_optimal_trim(mech, cfg_.trim_margin_N_per_m);
        } catch (const std::exception&) {
          return fault(FaultCode::TrimRefused);
        }
        // The solver refuses k_tuned <= margin; never apply one that slipped through.
        if (!(res_.trim.k_tuned_N_per_m > cfg_.trim_margin_N_per_m)) return fault(FaultCode::TrimRefused);
        // A trim the electrodes cannot carry within the limit would be applied clipped,
        // i.e. wrong: refuse it rather than drive a mis-trimmed device.
        const ElectrodeVoltages Vff = electrode_voltages(res_.trim.v);
        double vmax = 0;
        for (int k = 0; k < 4; ++k) vmax = std::max({vmax, std::abs(Vff.Vx[k]), std::abs(Vff.Vy[k])});
        if (vmax > cfg_.voltage_limit_V) return fault(FaultCode::TrimRefused);
        res_.trimmed = true;
        ff_ = res_.trim.v;
        omega_eff_ = std::sqrt(res_.trim.k_tuned_N_per_m / cfg_.nominal.m_kg);
      }
      set_drive(ff_);
      if (phase_n_ + 1 >= periods(cfg_.settle_s, fs)) {
        phase_ = Phase::Ramp;
      }
      break;
    }
    case Phase::Ramp: {
      // Deflect with the (linear at rest) feedback voltage, quasi-statically.
      const long N = periods(cfg_.ramp_s, fs);
      const double F = res_.trim.k_tuned_N_per_m * cfg_.verify_deflect_m *
                       std::min(1.0, static_cast<double>(phase_n_ + 1) / N);
      DriveVoltages v = ff_;
      force_to_feedback_voltages(cfg_.nominal.el, ff_, Eigen::Vector2d(F, 0), v.v_x, v.v_y);
      set_drive(v);
      if (phase_n_ + 1 >= N + periods(0.2e-3, fs)) {
        phase_ = Phase::Record;
        rec_.x_m.clear();
        rec_.y_m.clear();
        set_drive(ff_);  // release
      }
      break;
    }
    case Phase::Record:
      set_drive(ff_);
      rec_.x_m.push_back(q_.x());
      rec_.y_m.push_back(q_.y());
      if (static_cast<long>(rec_.x_m.size()) >= periods(cfg_.verify_record_s, fs)) {
        start_identification(res_.trim.k_tuned_N_per_m);
        phase_ = Phase::Identify;
      }
      break;
    case Phase::Identify:
      set_drive(ff_);
      if (job_ready()) {
        try {
          res_.verify = job_.get();
        } catch (const std::exception&) {
          return fault(FaultCode::IdentificationFailed);
        }
        params_src_ = &res_.verify;
        params_due_ = true;
        if (!(std::abs(res_.verify.h_rel()) <= cfg_.max_residual_h_rel))
          return fault(FaultCode::VerificationFailed);
        res_.verified = true;
        phase_ = Phase::Done;
        if (cfg_.auto_operate) enter(RunState::Operate);
      }
      break;
    case Phase::Done: set_drive(ff_); break;
    default: break;
  }
}

// OPERATE: quiet the residual motion (velocity feedback from the estimator), excite the
// pattern along x quasi-statically, release, then dual stage control with an amplitude
// loop; phi is measured from the release.
void Runner::step_operate() {
  const double fs = cfg_.control_rate_Hz;
  const double m = cfg_.nominal.m_kg;
  if (phase_ == Phase::Settle) {
    ctl_ = DualStageController(DualStageConfig{
        .el = cfg_.nominal.el, .feedforward = ff_, .feedback = true,
        .quadrature = QuadratureFeedback::for_decay_rate(m, cfg_.feedback_rate_per_s, cfg_.operate_amplitude_m),
        .v_feedback_max_V = cfg_.v_feedback_max_V});
    est_ = StateEstimator({.omega_rad_per_s = omega_eff_, .dt_s = 1.0 / fs, .m_kg = m,
                           .noise_m = std::max(cfg_.noise_m, 1e-12),
                           .accel_noise_m_per_s2 = cfg_.estimator_accel_noise_m_per_s2});
    est_.reset(State(q_.x(), q_.y(), 0, 0));
    energy_ = EnergyController{omega_eff_, EnergyController::energy_for_amplitude(omega_eff_, cfg_.operate_amplitude_m),
                               cfg_.energy_rate_per_s};
    F_prev_.setZero();
    phase_ = Phase::Quiet;
  }
  est_.update(q_, F_prev_);
  Eigen::Vector2d F = Eigen::Vector2d::Zero();
  switch (phase_) {
    case Phase::Quiet:
      F = -2.0 * m * cfg_.quiet_rate_per_s * est_.state().tail<2>();
      if (phase_n_ + 1 >= periods(cfg_.quiet_s, fs)) phase_ = Phase::Ramp;
      break;
    case Phase::Ramp: {
      const long N = periods(cfg_.ramp_s, fs);
      F.x() = res_.trim.k_tuned_N_per_m * cfg_.operate_amplitude_m *
              std::min(1.0, static_cast<double>(phase_n_ + 1) / N);
      if (phase_n_ + 1 >= N + periods(0.2e-3, fs)) {
        phase_ = Phase::Apply;  // release: the pattern starts along x
        phi_.reset(0.0);
        res_.operate_start_device_s = t_dev_;
        F.setZero();
      }
      break;
    }
    case Phase::Apply:
      break;
    default: return;
  }
  DriveVoltages v = ff_;
  if (phase_ == Phase::Apply) {
    const Eigen::Vector2d Fe = cfg_.energy_rate_per_s > 0 ? energy_.force(est_.state(), m) : Eigen::Vector2d::Zero();
    ctl_.update(est_.state(), v, Fe);
    const Orbit o = orbit(est_.state(), omega_eff_);
    res_.phi_rad = phi_.update(o.phi_rad);
    res_.a_m = o.a_m;
    res_.b_m = o.b_m;
  } else {
    force_to_feedback_voltages(cfg_.nominal.el, ff_, F, v.v_x, v.v_y);
  }
  set_drive(v);
  F_prev_ = feedback_force_map(cfg_.nominal.el, v) * Eigen::Vector2d(v.v_x, v.v_y);
}

// ---- write ------------------------------------------------------------------------------

void Runner::write() {
  bus::CanFrame f;
  auto send = [&](const auto& msg) {
    if (codec_.encode(msg, f) != CodecStatus::Ok) {
      ++n_.send_errors;
      return false;
    }
    if (bus_.send(f) == bus::IoStatus::Ok) ++n_.frames_sent; else ++n_.send_errors;
    return true;
  };
  drive_.seq = drive_seq_++;
  drive_.answers_seq = sample_.seq;
  if (send(drive_)) {
    last_drive_frame_ = f;  // what a lockstep retry repeats
    drive_sent_ = true;
  }
  if (status_due_ || n_.periods % static_cast<std::uint64_t>(cfg_.status_every) == 0) {
    bus::StatusReport s;
    s.seq = status_seq_++;
    s.state = state_;
    s.fault_code = static_cast<std::uint16_t>(fault_);
    s.periods = static_cast<std::uint32_t>(n_.periods);
    s.frames_received = static_cast<std::uint32_t>(n_.frames_received);
    s.frames_lost = static_cast<std::uint32_t>(n_.samples_lost);
    s.bad_frames = static_cast<std::uint32_t>(n_.bad_frames);
    s.stale_samples = static_cast<std::uint32_t>(n_.stale_samples);
    send(s);
    status_due_ = false;
  }
  if (params_due_ && params_src_) {
    bus::IdentifiedParams p;
    p.seq = params_seq_++;
    const Identified& id = *params_src_;
    p.flags = bus::kParamsValid | (params_src_ == &res_.verify ? bus::kParamsVerified : 0);
    p.h_N_per_m = id.h_N_per_m;
    p.kn_N_per_m = id.kn_N_per_m;
    p.alpha_rad = id.alpha_rad;
    p.Q = std::isfinite(id.Q) ? id.Q : 0.0;
    send(p);
    params_due_ = false;
  }
  if (state_ == RunState::Operate && phase_ == Phase::Apply &&
      n_.periods % static_cast<std::uint64_t>(cfg_.angle_every) == 0) {
    bus::AngleOutput a;
    a.seq = angle_seq_++;
    a.flags = bus::kAngleValid;
    a.device_time_ns = sample_.device_time_ns;
    a.phi_rad = res_.phi_rad;
    a.ideal_rad = 0.0;  // the runner does not know the applied rate
    a.a_m = res_.a_m;
    a.b_m = res_.b_m;
    send(a);
  }
}

}  // namespace gyro
