#include "gyro/emulator/frontend_emulator.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <sstream>
#include <stdexcept>

#include "gyro/bus/lockstep.hpp"

namespace gyro::emu {

static_assert(std::endian::native == std::endian::little, "the record's f32 samples are sent as they lie in memory");

namespace {

void require(bool ok, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("front-end emulator: ") + what);
}

bus::IsoTpConfig sender_config(const EmulatorConfig& c) {
  bus::IsoTpConfig i;
  i.tx_id = c.bus.ids.isotp_data;
  i.rx_id = c.bus.ids.isotp_fc;
  i.extended = c.bus.extended_ids;
  i.brs = c.bus.brs;
  i.max_message = c.frontend.block_bytes + bus::kBlockOverheadBytes;
  return i;
}

bus::FeTelemetry to_frame(const fe::Telemetry& t) {
  bus::FeTelemetry m;
  m.seq = static_cast<std::uint16_t>(t.tick);
  m.status = t.status;
  m.device_time_ns = t.device_time_ns;
  m.Cx_m = t.Cx_m;
  m.Sx_m = t.Sx_m;
  m.Cy_m = t.Cy_m;
  m.Sy_m = t.Sy_m;
  m.omega_rad_s = t.omega_rad_s;
  m.u_E_V = t.u_E_V;
  m.u_Q_V_per_m = t.u_Q_V_per_m;
  m.mode = static_cast<bus::FeMode>(t.mode);
  m.capture = static_cast<bus::CapturePhase>(t.capture_phase);
  m.record_id = t.record_id;
  return m;
}

}  // namespace

fe::FrontEndBoardConfig board_config(const EmulatorConfig& cfg) {
  fe::FrontEndBoardConfig b;
  b.device = cfg.model.device;
  b.rotation = cfg.model.rotation;
  b.inner_rate_Hz = cfg.frontend.inner_rate_Hz;
  b.loop_rate_Hz = cfg.frontend.loop_rate_Hz;
  b.noise_m = cfg.emulator.noise_m;
  b.readout = cfg.emulator.readout_chain();
  b.capacitance_quantum_fF = cfg.emulator.capacitance_quantum_fF;
  b.voltage_limit_V = cfg.emulator.voltage_limit_V;
  b.seed = cfg.emulator.seed;
  b.u0 << cfg.emulator.x0_m, 0, 0, 0;
  return b;
}

FrontEndEmulator::FrontEndEmulator(const EmulatorConfig& cfg)
    : cfg_(cfg),
      codec_(cfg.bus),
      board_(board_config(cfg)),
      outbox_(cfg.emulator.seed ^ 0x9E3779B97F4A7C15ULL),
      sender_(sender_config(cfg)),
      block_(cfg.frontend.block_bytes + bus::kBlockOverheadBytes + bus::kRecordHeaderBytes) {
  const EmulatorOptions& o = cfg_.emulator;
  require(std::isfinite(o.time_scale) && o.time_scale > 0, "time_scale must be > 0");
  require(std::isfinite(o.deadline_s) && o.deadline_s > 0, "deadline_s must be > 0");
  require(std::isfinite(o.resend_s) && o.resend_s > 0, "resend_s must be > 0");
  require(cfg_.frontend.block_bytes > 0 && cfg_.frontend.block_bytes % 8 == 0,
          "frontend.block_bytes must be a positive multiple of 8");
  telemetry_every_ = std::max<std::uint32_t>(1, cfg_.frontend.transfer_telemetry_every);
  deadline_periods_ = static_cast<std::uint64_t>(
      std::min(1.8e19, std::max(1.0, std::ceil(o.deadline_s / period_wall_s() - 1e-9))));
}

double FrontEndEmulator::period_wall_s() const {
  return 1.0 / (cfg_.frontend.loop_rate_Hz * cfg_.emulator.time_scale);
}

void FrontEndEmulator::event(const std::string& s) {
  if (log_) log_(s);
}

bool FrontEndEmulator::sending_record() const { return first_pass_ || runs_n_ > 0 || sender_.busy(); }

void FrontEndEmulator::start(double wall_s) {
  if (started_) return;
  started_ = true;
  last_runner_wall_s_ = last_emit_wall_s_ = wall_s;
  last_tm_ = to_frame(board_.current_telemetry());
  last_seq_ = last_tm_.seq;
  ++stats_.telemetry_produced;
  emit(wall_s, false);
}

// --- sending ---------------------------------------------------------------------------

void FrontEndEmulator::emit(double wall_s, bool resend) {
  if (resend) ++stats_.resends;
  last_emit_wall_s_ = wall_s;
  bus::FeTelemetry t = last_tm_;
  if (outbox_.faults().any(wall_s)) t.status |= bus::kFeFaultInjected;
  bus::CanFrame f;
  if (codec_.encode(t, f) != bus::CodecStatus::Ok) {
    ++stats_.bad_frames[static_cast<std::size_t>(bus::CodecStatus::NonFinite)];  // not reachable
    return;
  }
  const FaultyOutbox::Fate fate = outbox_.send(f, wall_s);
  suppressed_ = fate == FaultyOutbox::Fate::Silenced;
  if (fate == FaultyOutbox::Fate::Queued) ++stats_.telemetry_queued;
  stats_.faults = outbox_.stats();
  stats_.outbox_overflow = outbox_.overflow();
}

void FrontEndEmulator::send_truth(double wall_s) {
  bus::DeviceTruth t;
  t.seq = truth_seq_++;
  // All at the truth's own time: the previous tick's end (board.hpp: the period mean
  // centred on an instant needs half a period after it).
  t.device_time_ns = board_.true_pattern_time_ns();
  t.theta_true_rad = board_.true_pattern_angle_rad();
  t.ideal_rad = board_.true_pattern_ideal_rad();
  t.Omega_rad_s = board_.true_pattern_Omega_rad_s();
  t.a_m = board_.true_pattern_amplitude_m();
  bus::CanFrame f;
  if (codec_.encode(t, f) != bus::CodecStatus::Ok) return;
  outbox_.send_plain(f, wall_s);
  ++stats_.truth_sent;
}

// --- ticks -----------------------------------------------------------------------------

// One board tick, the truth when due, and the record's transfer when it became ready.
void FrontEndEmulator::one_tick(double wall_s) {
  const fe::Telemetry t = board_.tick();
  ++stats_.ticks;
  last_tm_ = to_frame(t);
  const std::uint64_t every = cfg_.emulator.truth_every;
  if (every > 0 && t.tick % every == 0) send_truth(wall_s);
  if (board_.record_ready() && !first_pass_) {
    const fe::RecordHeader& h = board_.record_header();
    transfer_id_ = board_.record_id();
    transfer_header_ = bus::RecordHeader{h.n_samples, h.fs_Hz, h.release_ns, h.zero_x_m, h.zero_y_m};
    block_count_ = static_cast<std::uint16_t>(bus::record_block_count(h.n_samples, cfg_.frontend.block_bytes));
    next_block_ = 0;
    runs_n_ = 0;
    first_pass_ = true;
    std::ostringstream os;
    os << "record " << int(transfer_id_) << ": " << h.n_samples << " samples ready, " << block_count_ << " blocks";
    event(os.str());
  }
}

void FrontEndEmulator::advance(int ticks, double wall_s) {
  for (int i = 0; i < ticks; ++i) one_tick(wall_s);
  last_seq_ = last_tm_.seq;
  ++stats_.telemetry_produced;
  emit(wall_s, false);
  pump(wall_s);
}

void FrontEndEmulator::tick(double wall_s) {
  if (!started_) {
    start(wall_s);
    return;
  }
  ++ticks_since_runner_;
  if (any_runner_ && !tripped_ && ticks_since_runner_ >= deadline_periods_) trip(wall_s);
  const bool thinned = sending_record();
  one_tick(wall_s);
  if (!thinned || last_tm_.seq % telemetry_every_ == 0) {
    last_seq_ = last_tm_.seq;
    ++stats_.telemetry_produced;
    emit(wall_s, false);
  }
  pump(wall_s);
}

void FrontEndEmulator::trip(double wall_s) {
  tripped_ = true;
  board_.set_deadline_tripped(true);
  ++stats_.deadline_trips;
  std::ostringstream os;
  os << "deadline: no runner frame for " << cfg_.emulator.deadline_s << " s at device t = " << device_time_s()
     << " s: electrodes at 0 V";
  event(os.str());
  last_tm_.status |= bus::kFeDeadline;
  if (started_ && cfg_.emulator.mode == Mode::Lockstep) emit(wall_s, true);  // tell the runner now
}

void FrontEndEmulator::runner_frame(double wall_s) {
  any_runner_ = true;
  last_runner_wall_s_ = wall_s;
  ticks_since_runner_ = 0;
  if (!tripped_) return;
  tripped_ = false;
  board_.set_deadline_tripped(false);
  ++stats_.deadline_recoveries;
  event("deadline: runner frames resumed at device t = " + std::to_string(device_time_s()) + " s");
}

void FrontEndEmulator::poll(double wall_s) {
  pump(wall_s);
  if (!started_ || cfg_.emulator.mode != Mode::Lockstep) return;
  const EmulatorOptions& o = cfg_.emulator;
  if (any_runner_ && !tripped_ && bus::lockstep::timer_due(wall_s, last_runner_wall_s_, o.deadline_s)) trip(wall_s);
  if (wall_s < outbox_.faults().silence_until_wall_s) return;
  if (suppressed_ || bus::lockstep::timer_due(wall_s, last_emit_wall_s_, o.resend_s)) emit(wall_s, true);
}

double FrontEndEmulator::next_event_wall_s() const {
  double t = std::min(outbox_.next_due_s(), sender_.next_due_s());
  if (!started_ || cfg_.emulator.mode != Mode::Lockstep) return t;
  const double silence_end = outbox_.faults().silence_until_wall_s;
  if (any_runner_ && !tripped_) t = std::min(t, last_runner_wall_s_ + cfg_.emulator.deadline_s);
  t = std::min(t, std::max(last_emit_wall_s_ + cfg_.emulator.resend_s, silence_end));
  if (suppressed_) t = std::min(t, silence_end);
  return t;
}

// --- received frames ---------------------------------------------------------------------

void FrontEndEmulator::on_frame(const bus::CanFrame& f, double wall_s) {
  ++stats_.frames_received;
  if (f.error) {
    ++stats_.bad_frames[static_cast<std::size_t>(bus::CodecStatus::ErrorFrame)];
    return;
  }
  if (f.id == cfg_.bus.ids.isotp_fc && f.extended == cfg_.bus.extended_ids) {
    if (sender_.on_frame(f, wall_s)) {  // the runner's flow control for the record
      ++stats_.flow_controls;
      runner_frame(wall_s);
      pump(wall_s);
    } else {
      ++stats_.ignored_frames;
    }
    return;
  }
  handle_codec_frame(f, wall_s);
}

void FrontEndEmulator::handle_codec_frame(const bus::CanFrame& f, double wall_s) {
  bus::Message m;
  const bus::CodecStatus st = codec_.decode(f, m);
  const bus::FrameKind kind = codec_.kind(f);
  if (st != bus::CodecStatus::Ok) {
    ++stats_.bad_frames[static_cast<std::size_t>(st)];
    // A command the codec refuses for its code or arguments is a refused command (§4).
    const bool refused = st == bus::CodecStatus::OutOfRange || st == bus::CodecStatus::NonFinite;
    if (refused && kind == bus::FrameKind::FeCommand) {
      ++stats_.fe_commands_refused;
      board_.note_refused();
    } else if (refused && kind == bus::FrameKind::DcVoltages) {
      ++stats_.dc_refused;
      board_.note_refused();
    }
    return;
  }
  if (const auto* a = std::get_if<bus::AngleRate>(&m)) return handle_answer(*a, wall_s);
  if (const auto* c = std::get_if<bus::FeCommand>(&m)) return handle_fe_command(*c, wall_s);
  if (const auto* d = std::get_if<bus::DcVoltages>(&m)) return handle_dc(*d, wall_s);
  if (const auto* c = std::get_if<bus::Command>(&m)) return handle_command(*c, wall_s);
  ++stats_.ignored_frames;  // telemetry, truth, samples, status ... of other nodes
}

void FrontEndEmulator::handle_answer(const bus::AngleRate& a, double wall_s) {
  runner_frame(wall_s);
  if (!started_) return;
  if (cfg_.emulator.mode == Mode::Lockstep) {
    if (a.answers_seq != last_seq_) {
      ++stats_.stale_answers;
      return;
    }
    ++stats_.answers_accepted;
    advance(sending_record() ? static_cast<int>(telemetry_every_) : 1, wall_s);
    return;
  }
  const auto lag = static_cast<std::uint16_t>(last_seq_ - a.answers_seq);
  if (lag >= 0x8000) {  // ahead of the newest: not an answer to us
    ++stats_.stale_answers;
    return;
  }
  ++stats_.answers_accepted;
  if (lag > 0) ++stats_.late_answers;
  stats_.max_answer_lag = std::max<std::uint64_t>(stats_.max_answer_lag, lag);
}

void FrontEndEmulator::handle_dc(const bus::DcVoltages& d, double wall_s) {
  runner_frame(wall_s);
  if (board_.set_dc_voltages(d.V)) ++stats_.dc_applied;
  else ++stats_.dc_refused;
}

void FrontEndEmulator::handle_fe_command(const bus::FeCommand& c, double wall_s) {
  runner_frame(wall_s);
  if (apply_fe_command(c)) {
    ++stats_.fe_commands_applied;
  } else {
    ++stats_.fe_commands_refused;
    std::ostringstream os;
    os << "FeCommand " << bus::to_string(c.code) << " (" << int(c.arg_u8) << ", " << c.arg[0] << ", " << c.arg[1]
       << ", " << c.arg[2] << ") refused";
    event(os.str());
  }
}

// docs/frontend.md §4's codes onto the board's settings.  False: refused (the board has
// set its refused bit, or it is set here).
bool FrontEndEmulator::apply_fe_command(const bus::FeCommand& c) {
  const auto& a = c.arg;
  switch (c.code) {
    case bus::FeCommandCode::SetMode:
      if (c.arg_u8 > 2) break;
      return board_.set_mode(static_cast<fe::Mode>(c.arg_u8));
    case bus::FeCommandCode::SetEnergyLoop: return board_.set_energy_loop(a[0], a[1], a[2]);
    case bus::FeCommandCode::SetQuadLoop:
      if (c.arg_u8 > 1) break;
      return board_.set_quad_loop(c.arg_u8 == 1, a[1], a[2]);
    case bus::FeCommandCode::SetPll: return board_.set_pll(a[0], a[1]);
    case bus::FeCommandCode::SetCaptureTiming: return board_.set_capture_timing(a[0], a[1], a[2]);
    case bus::FeCommandCode::StartCapture:
      if (!board_.start_capture(c.arg_u8, a[0], a[1], a[2])) return false;
      first_pass_ = false;  // a capture restarts: the old record's blocks stop
      runs_n_ = 0;
      return true;
    case bus::FeCommandCode::RequestBlocks: return request_blocks(c);
  }
  board_.note_refused();
  return false;
}

// RequestBlocks(record id, first, count): that run of the record's blocks again.  A count
// past the record's end is cut there (65535: "every block from first").
bool FrontEndEmulator::request_blocks(const bus::FeCommand& c) {
  const double first = c.arg[0], count = c.arg[1];
  const bool whole = first >= 0 && count >= 1 && std::floor(first) == first && std::floor(count) == count;
  if (!whole || block_count_ == 0 || c.arg_u8 != transfer_id_ || first >= block_count_ || runs_n_ == kMaxRuns ||
      board_.record_xy().empty()) {
    ++stats_.requests_refused;
    board_.note_refused();
    return false;
  }
  const auto end = static_cast<std::uint16_t>(std::min<double>(block_count_, first + count));
  runs_[(runs_head_ + runs_n_++) % kMaxRuns] = Run{static_cast<std::uint16_t>(first), end};
  // A message still waiting for its flow control is one the runner did not get (its FF
  // was lost): the runner asks only after transfer_gap_s of silence, far shorter than the
  // sender's N_Bs.  Dropped, so the requested blocks go out now.
  if (sender_.busy() && std::isinf(sender_.next_due_s())) sender_.abort();
  return true;
}

void FrontEndEmulator::reject(const bus::Command& c, const std::string& why) {
  ++stats_.commands_rejected;
  event(std::string("command ") + std::string(bus::to_string(c.code)) + " rejected: " + why);
}

// Commands are rare and not on the tick's path: they may log (allocate).
void FrontEndEmulator::handle_command(const bus::Command& c, double wall_s) {
  using bus::CommandCode;
  std::string what;
  switch (c.code) {
    case CommandCode::StartCalibration:
    case CommandCode::Operate:
    case CommandCode::Rearm: ++stats_.commands_for_runner; return;
    case CommandCode::Stop: stop_ = true; what = "stop command"; break;
    case CommandCode::SetRotationProfile: {
      RotationProfile rot;
      if (!rotation_from_command(c, device_time_s(), rot, what)) return reject(c, what);
      board_.set_rotation(rot);
      break;
    }
    case CommandCode::AddPerturbation: {
      if (!board_.add_perturbation(c.arg[0], c.arg[1]))
        return reject(c, "the stiffness would not stay positive definite");
      const DeviceParams& p = board_.plant().params();
      std::ostringstream os;
      os << "perturbation: + " << 100 * c.arg[0] << " % of kn at " << rad2deg(c.arg[1]) << " deg at device t = "
         << device_time_s() << " s (now h2 = " << 100 * p.perturb_h_N_per_m / p.kn_N_per_m << " % at "
         << rad2deg(p.perturb_alpha_rad) << " deg)";
      what = os.str();
      break;
    }
    case CommandCode::InjectFault:
      if (!apply_fault_command(c, wall_s, true, outbox_.faults(), what)) return reject(c, what);
      stats_.faults.commands = ++outbox_.stats().commands;
      break;
    default: return reject(c, "unknown code");
  }
  ++stats_.commands_applied;
  event(what);
}

// --- the record transfer -----------------------------------------------------------------

// Block `index` of the record being transferred into block_; its size.
std::size_t FrontEndEmulator::encode_block(std::uint16_t index) {
  if (index == 0) {
    const auto head = bus::encode_record_header(transfer_header_);
    return bus::encode_block_into(block_, transfer_id_, 0, block_count_, head);
  }
  const std::vector<float>& xy = board_.record_xy();
  const std::size_t total = xy.size() * sizeof(float), per = cfg_.frontend.block_bytes;
  const std::size_t begin = std::min(total, (index - 1u) * per), end = std::min(total, begin + per);
  const auto* bytes = reinterpret_cast<const std::uint8_t*>(xy.data());
  return bus::encode_block_into(block_, transfer_id_, index, block_count_,
                                std::span<const std::uint8_t>(bytes + begin, end - begin));
}

// The next block into the sender: the first pass in order, then the requested runs.
bool FrontEndEmulator::start_next_block() {
  std::uint16_t index = 0;
  bool resend = false;
  if (first_pass_ && next_block_ < block_count_) {
    index = next_block_++;
  } else if (runs_n_ > 0) {
    Run& r = runs_[runs_head_];
    index = r.next++;
    resend = true;
    if (r.next >= r.end) {
      runs_head_ = (runs_head_ + 1) % kMaxRuns;
      --runs_n_;
    }
  } else {
    return false;
  }
  const std::size_t n = encode_block(index);
  if (n == 0 || sender_.start(std::span<const std::uint8_t>(block_.data(), n)) != bus::IsoTpTxStatus::InProgress) {
    ++stats_.block_send_failures;
    return true;  // skipped: the runner will ask for it
  }
  in_message_ = true;
  ++(resend ? stats_.blocks_resent : stats_.blocks_sent);
  return true;
}

void FrontEndEmulator::finish_first_pass() {
  first_pass_ = false;
  board_.record_consumed();
  ++stats_.records;
  event("record " + std::to_string(int(transfer_id_)) + ": every block sent once; back to Hold");
}

// The sender's frames that are due, through the segment faults; the first pass's end
// returns the board to Hold (§5).  Real-time safe.
void FrontEndEmulator::pump(double wall_s) {
  for (int guard = 0; guard < 4096; ++guard) {
    if (!sender_.busy()) {
      if (in_message_) {
        in_message_ = false;
        if (bus::is_failure(sender_.status())) ++stats_.block_send_failures;
      }
      if (first_pass_ && next_block_ >= block_count_) finish_first_pass();
      if (!start_next_block()) break;
      continue;
    }
    bus::CanFrame f;
    if (!sender_.poll(wall_s, f)) break;
    outbox_.send_segment(f, wall_s);
    ++stats_.segments_sent;
  }
  if (!sender_.busy()) outbox_.flush_segments(wall_s);
  stats_.faults = outbox_.stats();
}

}  // namespace gyro::emu
