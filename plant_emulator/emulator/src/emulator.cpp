#include "gyro/emulator/emulator.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "gyro/bus/lockstep.hpp"
#include "gyro/model/electrostatics.hpp"

namespace gyro::emu {

namespace lockstep = bus::lockstep;

// --- the emulator --------------------------------------------------------------------

namespace {

ElectrodeVoltages zero_voltages() { return ElectrodeVoltages{}; }

void require(bool ok, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("emulator: ") + what);
}

}  // namespace

Emulator::Emulator(const EmulatorConfig& cfg)
    : cfg_(cfg),
      codec_(cfg.bus),
      dt_(cfg.emulator.dt_s()),
      deadline_periods_(1),
      dev_(cfg.model.device),
      rot_(cfg.model.rotation),
      noise_rng_(cfg.emulator.seed),
      outbox_(cfg.emulator.seed ^ 0x9E3779B97F4A7C15ULL),
      readout_(cfg.emulator.readout_chain()) {
  const EmulatorOptions& o = cfg_.emulator;
  require(std::isfinite(o.control_rate_Hz) && o.control_rate_Hz > 0, "control_rate_Hz must be > 0");
  require(std::isfinite(o.time_scale) && o.time_scale > 0, "time_scale must be > 0");
  require(std::isfinite(o.deadline_s) && o.deadline_s > 0, "deadline_s must be > 0");
  require(std::isfinite(o.voltage_limit_V) && o.voltage_limit_V > 0, "voltage_limit_V must be > 0");
  require(std::isfinite(o.noise_m) && o.noise_m >= 0, "noise_m must be >= 0");
  require(std::isfinite(o.capacitance_quantum_fF) && o.capacitance_quantum_fF >= 0,
          "capacitance_quantum_fF must be >= 0");
  require(std::isfinite(o.resend_s) && o.resend_s > 0, "resend_s must be > 0");
  require(std::isfinite(o.readout_offset_x_m) && std::isfinite(o.readout_offset_y_m) && o.pickoff_gain_y > 0 &&
              std::isfinite(o.pickoff_gain_y) && std::abs(o.pickoff_skew_deg) <= 45,
          "the read-out chain needs finite offsets, a gain > 0 and |skew| <= 45 deg");
  require(std::isfinite(o.x0_m) && std::abs(o.x0_m) < dev_.el.d_m, "x0_m must be inside the gap");
  // Clamped below 2^64: a finite but huge deadline (1e300 s) is "never", not UB (fuzz_config).
  deadline_periods_ = static_cast<std::uint64_t>(
      std::min(1.8e19, std::max(1.0, std::ceil(o.deadline_s / o.period_wall_s() - 1e-9))));
  plant_.emplace(dev_, rot_.profile());
  u_ << o.x0_m, 0, 0, 0;
  // The truth's window holds periods up to twice the mechanical one (k >= kn / 4).
  truth_ = AveragedPattern(static_cast<std::size_t>(std::ceil(2 * kPi / (dev_.omega_n() * dt_))), dt_);
  truth_ideal_.assign(truth_.delay_samples() + 1, {0.0, 0.0});
  update_truth();
}

double Emulator::true_pattern_device_time_s() const {
  const auto d = static_cast<double>(truth_.delay_samples());
  return std::max(0.0, (static_cast<double>(periods_) - d) * dt_);
}

// Once a period, after the state moved: the carrier from the plant's stiffness at the
// applied voltages, the inertial velocity, one window sum (tens of samples), one atan2.
// Real-time safe.
void Emulator::update_truth() {
  const DeviceParams& p = plant_->params();
  const double t = device_time_s();
  Eigen::Matrix2d K = p.K(t);
  if (plant_->options().electrostatics) K += electrostatic_stiffness_at_rest(p.el, applied_);
  const double w2 = 0.5 * K.trace() / p.m_kg;
  const double W = plant_->rotation().rate(t);
  const Eigen::Vector2d v(u_[2] - W * u_[1], u_[3] + W * u_[0]);  // qdot + Omega J q
  truth_.update(u_.head<2>(), v, w2 > 0 ? std::sqrt(w2) : 0.0);
  truth_ideal_[periods_ % truth_ideal_.size()] = {ideal_angle_rad(), W};
  if (!truth_.ready() || !(std::abs(truth_.a_m()) >= kTruthMinAmplitude_m)) truth_angle_.reset(truth_.phi_rad());
  else truth_angle_.update(truth_.phi_rad());
}

std::uint64_t Emulator::device_time_ns() const {
  return static_cast<std::uint64_t>(
      std::llround(static_cast<double>(periods_) * 1e9 / cfg_.emulator.control_rate_Hz));
}

double Emulator::ideal_angle_rad() const {
  return rot_.ideal_angle(device_time_s());
}

void Emulator::event(const std::string& s) {
  if (log_) log_(s);
}

void Emulator::start(double wall_s) {
  if (started_) return;
  started_ = true;
  last_drive_wall_s_ = wall_s;
  last_emit_wall_s_ = wall_s;
  last_seq_ = 0;
  produce_sample();
  emit(wall_s, false);
}

std::uint16_t Emulator::status_bits(double wall_s) const {
  std::uint16_t s = sample_bits_;
  if (tripped_) s |= kSampleDriveDeadline;
  if (outbox_.faults().any(wall_s)) s |= bus::kSampleFaultInjected;
  return s;
}

void Emulator::produce_sample() {
  const ElectrodeGeometry& el = plant_->params().el;
  const double sigma = cfg_.emulator.noise_m;
  Eigen::Vector2d q = readout_.apply(u_.head<2>());  // the chain first, then the C/V noise
  if (sigma > 0) q += sigma * Eigen::Vector2d(normal_(noise_rng_), normal_(noise_rng_));
  std::uint16_t bits = at_stop_ ? kSamplePullIn : 0;
  bool clipped = false;
  const std::array<double, 8> C_fF =
      measured_capacitances_fF(el, q, cfg_.emulator.capacitance_quantum_fF, clipped);
  if (clipped) bits |= bus::kSampleOverrange;
  const bus::BusConfig& b = cfg_.bus;
  // The wire carries int32 counts of capacitance_lsb_fF about capacitance_offset_fF.
  const double lo = b.capacitance_offset_fF + (std::numeric_limits<std::int32_t>::min() + 1.0) * b.capacitance_lsb_fF;
  const double hi = b.capacitance_offset_fF + (std::numeric_limits<std::int32_t>::max() - 1.0) * b.capacitance_lsb_fF;
  bus::CapacitanceSample s;
  s.seq = last_seq_;
  s.device_time_ns = device_time_ns();
  for (std::size_t k = 0; k < 8; ++k) {
    double c = C_fF[k];
    if (!(c >= lo && c <= hi)) {
      c = std::isfinite(c) ? std::clamp(c, lo, hi) : hi;
      bits |= bus::kSampleOverrange;
    }
    s.C_fF[k] = c;
  }
  if (bits & bus::kSampleOverrange) ++stats_.overrange_samples;
  sample_bits_ = bits;
  last_sample_ = s;
  ++stats_.samples_produced;
}

// The truth for the device period the truth now refers to, when it is a multiple of
// truth_every (lockstep and realtime: once a period, after the sample).  Not subject to
// the sample faults: it is the test's reference, not the device's output.  Real-time safe.
void Emulator::send_truth_if_due(double wall_s) {
  const std::uint64_t every = cfg_.emulator.truth_every, d = truth_.delay_samples();
  if (every == 0 || periods_ < d || !truth_.ready()) return;
  const std::uint64_t p = periods_ - d;
  if (p % every != 0) return;
  bus::DeviceTruth t;
  t.seq = truth_seq_++;
  t.device_time_ns = static_cast<std::uint64_t>(std::llround(static_cast<double>(p) * 1e9 / cfg_.emulator.control_rate_Hz));
  t.theta_true_rad = true_pattern_angle_rad();
  t.ideal_rad = truth_ideal_[p % truth_ideal_.size()][0];
  t.Omega_rad_s = truth_ideal_[p % truth_ideal_.size()][1];
  t.a_m = truth_.a_m();
  bus::CanFrame f;
  if (codec_.encode(t, f) != bus::CodecStatus::Ok) return;  // a non-finite state (counted elsewhere)
  outbox_.send_plain(f, wall_s);
  ++stats_.truth_frames;
}

void Emulator::emit(double wall_s, bool resend) {
  if (resend) ++stats_.resends;
  last_emit_wall_s_ = wall_s;
  bus::CapacitanceSample s = last_sample_;
  s.status = status_bits(wall_s);
  bus::CanFrame f;
  if (codec_.encode(s, f) != bus::CodecStatus::Ok) {
    // Not reachable: produce_sample() clamps to the wire range.  Count it as overrange.
    ++stats_.overrange_samples;
    return;
  }
  const FaultyOutbox::Fate fate = outbox_.send(f, wall_s);
  suppressed_ = fate == FaultyOutbox::Fate::Silenced;
  if (fate == FaultyOutbox::Fate::Queued) ++stats_.samples_queued;
  stats_.faults = outbox_.stats();
  stats_.outbox_overflow = outbox_.overflow();
}

bool Emulator::pop_output(double wall_s, bus::CanFrame& out) { return outbox_.pop(wall_s, out); }

double Emulator::next_event_wall_s() const {
  double t = outbox_.next_due_s();
  if (!started_ || cfg_.emulator.mode != Mode::Lockstep) return t;
  const double silence_end = outbox_.faults().silence_until_wall_s;
  if (any_drive_ && !tripped_) t = std::min(t, last_drive_wall_s_ + cfg_.emulator.deadline_s);
  if (lockstep::device_resends_unprompted(any_drive_, tripped_))
    t = std::min(t, std::max(last_emit_wall_s_ + cfg_.emulator.resend_s, silence_end));
  if (suppressed_) t = std::min(t, silence_end);
  return t;
}

void Emulator::trip(double wall_s) {
  tripped_ = true;
  applied_ = zero_voltages();
  ++stats_.deadline_trips;
  std::ostringstream os;
  os << "deadline: no valid drive for "
     << (cfg_.emulator.mode == Mode::Lockstep ? std::to_string(cfg_.emulator.deadline_s) + " s"
                                               : std::to_string(deadline_periods_) + " periods")
     << " at device t = " << device_time_s() << " s: electrodes at 0 V";
  event(os.str());
  if (cfg_.emulator.mode == Mode::Lockstep) emit(wall_s, true);  // tell the runner now
}

void Emulator::poll(double wall_s) {
  if (!started_ || cfg_.emulator.mode != Mode::Lockstep) return;
  const EmulatorOptions& o = cfg_.emulator;
  if (any_drive_ && !tripped_ && lockstep::timer_due(wall_s, last_drive_wall_s_, o.deadline_s)) trip(wall_s);
  const bool silent = wall_s < outbox_.faults().silence_until_wall_s;
  if (silent) return;
  if (suppressed_) {
    emit(wall_s, true);  // the silence swallowed the sample the runner is waiting for
    return;
  }
  if (lockstep::device_resends_unprompted(any_drive_, tripped_) &&
      lockstep::timer_due(wall_s, last_emit_wall_s_, o.resend_s))
    emit(wall_s, true);
}

void Emulator::on_frame(const bus::CanFrame& f, double wall_s) {
  ++stats_.frames_received;
  if (f.error) {
    ++stats_.bad_frames[static_cast<std::size_t>(bus::CodecStatus::ErrorFrame)];
    return;
  }
  switch (codec_.kind(f)) {
    case bus::FrameKind::Drive:
      handle_drive(f, wall_s);
      return;
    case bus::FrameKind::Command: {
      bus::Command c;
      const bus::CodecStatus st = codec_.decode(f, c);
      if (st != bus::CodecStatus::Ok) {
        ++stats_.bad_frames[static_cast<std::size_t>(st)];
        return;
      }
      handle_command(c, wall_s);
      return;
    }
    case bus::FrameKind::Sample:
    case bus::FrameKind::Status:
    case bus::FrameKind::Params:
    case bus::FrameKind::Angle:
    // front-end mode's frames (docs/frontend.md): not for the sample-mode emulator
    case bus::FrameKind::FeCommand:
    case bus::FrameKind::Telemetry:
    case bus::FrameKind::DcVoltages:
    case bus::FrameKind::AngleRate:
    case bus::FrameKind::Truth:
      ++stats_.ignored_frames;
      return;
    case bus::FrameKind::None:
      ++stats_.bad_frames[static_cast<std::size_t>(bus::CodecStatus::UnknownId)];
      return;
  }
}

void Emulator::set_voltages(const bus::DriveVoltages& d) {
  if (d.mode == bus::DriveMode::Safe) {
    commanded_ = zero_voltages();
    ++stats_.safe_drives;
    return;
  }
  const double lim = cfg_.emulator.voltage_limit_V;
  ElectrodeVoltages V;
  for (std::size_t k = 0; k < 8; ++k) {
    double v = d.V[k];
    if (std::abs(v) > lim) {
      v = std::clamp(v, -lim, lim);
      ++stats_.voltages_clamped;
    }
    (k < 4 ? V.Vx[k] : V.Vy[k - 4]) = v;
  }
  commanded_ = V;
}

// Which drives count is bus::lockstep's rule (shared with the runner and the test
// devices); this applies the verdict.  Real-time safe.
void Emulator::handle_drive(const bus::CanFrame& f, double wall_s) {
  bus::DriveVoltages d;
  const bus::CodecStatus st = codec_.decode(f, d);
  if (st != bus::CodecStatus::Ok) {
    ++stats_.bad_frames[static_cast<std::size_t>(st)];
    return;
  }
  const lockstep::DeviceSeqState seq{started_, any_drive_, last_seq_, last_drive_seq_};
  const bool lockstep = cfg_.emulator.mode == Mode::Lockstep;
  if (lockstep) {
    switch (lockstep::classify_lockstep_drive(seq, d.seq, d.answers_seq)) {
      case lockstep::DriveVerdict::Answer: break;
      case lockstep::DriveVerdict::Repeat:
        emit(wall_s, true);  // the sample it answers never arrived; the watchdog is not fed
        return;
      case lockstep::DriveVerdict::Stale:
        ++stats_.stale_drives;
        return;
    }
  } else {
    const auto v = lockstep::classify_realtime_drive(seq, stats_.samples_produced, d.seq, d.answers_seq);
    if (!v.accept) {
      ++stats_.stale_drives;
      return;
    }
    if (v.lag > 0) ++stats_.late_drives;
    stats_.max_drive_lag = std::max<std::uint64_t>(stats_.max_drive_lag, v.lag);
  }
  accept_drive(d, wall_s);
  if (lockstep) {
    advance_one_period();
    produce_sample();
    emit(wall_s, false);
    send_truth_if_due(wall_s);
  }
}

void Emulator::accept_drive(const bus::DriveVoltages& d, double wall_s) {
  set_voltages(d);
  any_drive_ = true;
  last_drive_seq_ = d.seq;
  drive_seq_.update(d.seq);
  stats_.drives_lost = drive_seq_.stats().lost;
  last_drive_wall_s_ = wall_s;
  ticks_since_drive_ = 0;
  ++stats_.drives_accepted;
  if (tripped_) {
    tripped_ = false;
    ++stats_.deadline_recoveries;
    event("deadline: valid drives resumed at device t = " + std::to_string(device_time_s()) +
          " s");
  }
  applied_ = commanded_;
}

void Emulator::tick(double wall_s) {
  if (!started_) {
    start(wall_s);
    return;
  }
  ++ticks_since_drive_;
  if (any_drive_ && !tripped_ && ticks_since_drive_ >= deadline_periods_) trip(wall_s);
  applied_ = tripped_ ? zero_voltages() : commanded_;
  advance_one_period();
  produce_sample();
  emit(wall_s, false);
  send_truth_if_due(wall_s);
}

void Emulator::advance_one_period() {
  PlantInput in;
  in.V = applied_;
  const StepStatus st = integ_.advance(*plant_, u_, device_time_s(), dt_, in);
  if (st == StepStatus::PullIn) {
    // The mass hits the electrode stop: hold it just inside the gap, at rest.
    if (!at_stop_) {
      ++stats_.pull_ins;
      event("pull-in at device t = " + std::to_string(device_time_s()) + " s");
    }
    at_stop_ = true;
    const double lim = 0.99 * plant_->params().el.d_m;
    for (int i = 0; i < 2; ++i) u_[i] = std::isfinite(u_[i]) ? std::clamp(u_[i], -lim, lim) : 0.0;
    u_[2] = u_[3] = 0;
    integ_.reset();
  } else if (st == StepStatus::NonFinite) {
    ++stats_.integrator_errors;
    u_.setZero();
    at_stop_ = false;
    integ_.reset();
  } else {
    at_stop_ = false;
  }
  ++periods_;
  ++last_seq_;
  update_truth();
}

void Emulator::rebuild_plant() {
  plant_.emplace(dev_, rot_.profile(), plant_->options());
  integ_.reset();
}

bool Emulator::set_rotation(const RotationProfile& rot) {
  const double dW = rot_.change(rot, device_time_s());
  rebuild_plant();
  keep_inertial_velocity(u_, dW, plant_->options().full_kinematics);
  return true;
}

bool Emulator::add_perturbation(double dh_rel, double dalpha) {
  if (!add_anisoelastic_perturbation(dev_, dh_rel, dalpha)) return false;
  rebuild_plant();
  return true;
}

// Commands are rare and not on the period's path: they may log (allocate).
void Emulator::handle_command(const bus::Command& c, double wall_s) {
  using bus::CommandCode;
  std::ostringstream os;
  switch (c.code) {
    case CommandCode::StartCalibration:
    case CommandCode::Operate:
    case CommandCode::Rearm:
      ++stats_.commands_for_runner;
      return;
    case CommandCode::Stop:
      stop_ = true;
      ++stats_.commands_applied;
      event("stop command");
      return;
    case CommandCode::SetRotationProfile:
      return command_rotation(c);
    case CommandCode::AddPerturbation:
      if (!add_perturbation(c.arg[0], c.arg[1]))
        return reject(c, "the stiffness would not stay positive definite");
      ++stats_.commands_applied;
      os << "perturbation: + " << 100 * c.arg[0] << " % of kn at " << rad2deg(c.arg[1])
         << " deg at device t = " << device_time_s() << " s (now h2 = "
         << 100 * dev_.perturb_h_N_per_m / dev_.kn_N_per_m << " % at "
         << rad2deg(dev_.perturb_alpha_rad) << " deg)";
      event(os.str());
      return;
    case CommandCode::InjectFault:
      return command_inject_fault(c, wall_s);
  }
  reject(c, "unknown code");
}

void Emulator::reject(const bus::Command& c, const std::string& why) {
  ++stats_.commands_rejected;
  event(std::string("command ") + std::string(bus::to_string(c.code)) + " rejected: " + why);
}

// SetRotationProfile and InjectFault: the argument rules are link_faults.hpp's.
void Emulator::command_rotation(const bus::Command& c) {
  RotationProfile rot;
  std::string what;
  if (!rotation_from_command(c, device_time_s(), rot, what)) return reject(c, what);
  set_rotation(rot);
  ++stats_.commands_applied;
  event(what);
}

void Emulator::command_inject_fault(const bus::Command& c, double wall_s) {
  std::string what;
  if (!apply_fault_command(c, wall_s, false, outbox_.faults(), what)) return reject(c, what);
  stats_.faults.commands = ++outbox_.stats().commands;
  ++stats_.commands_applied;
  event(what);
}

}  // namespace gyro::emu
