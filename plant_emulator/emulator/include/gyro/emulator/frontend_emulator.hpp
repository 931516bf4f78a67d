// The front-end board on the bus (docs/frontend.md §4-§7): gyro-emulator with
// loop.link = "frontend".  It maps frames to the pure FrontEndBoard (gyro_frontend) and
// back.  Like Emulator it owns no clock and no socket: the caller feeds it frames and
// wall-clock readings and sends what it queues, so tests step it in process.
//
// Protocol:
//  - telemetry: one FeTelemetry a tick, seq = the tick count's low 16 bits; while a
//    record is being sent (blocks queued or going out), one every
//    frontend.transfer_telemetry_every ticks.
//  - lockstep (loop.mode): start() queues the telemetry of tick 0.  An AngleRate that
//    answers the newest telemetry (answers_seq == its seq) advances the board one tick,
//    or transfer_telemetry_every ticks while a record is sent, and queues the next
//    telemetry.  Any other AngleRate is stale (counted).  The newest telemetry is sent
//    again every emulator.resend_s of wall time until its answer arrives.
//  - realtime: the caller calls tick() on absolute deadlines (period_wall_s(): one tick
//    of frontend.loop_rate_Hz over time_scale).  AngleRates are the runner's heartbeat;
//    one answering an older telemetry than the newest counts as late.
//  - deadline: no valid runner frame (AngleRate, FeCommand, DcVoltages, ISO-TP flow
//    control) for emulator.deadline_s of wall time (lockstep, in poll()) or for as many
//    ticks (realtime) puts every electrode at 0 V and sets status bit 0x0004 until one
//    arrives.  Armed by the first valid runner frame.
//  - FeCommand and DcVoltages go to the board's settings; a refused one (the codec's
//    unknown code or non-finite argument, or the board's range) sets status bit 0x0080
//    for one tick and is counted.  RequestBlocks queues blocks of the last record again.
//  - the record: when a capture's record is ready, its blocks (gyro/bus/record_transfer.hpp)
//    go out once, in order, as ISO-TP messages through the user-space IsoTpSender (its
//    frames paced by the runner's flow control), then the board returns to Hold.
//  - DeviceTruth every emulator.truth_every ticks (0: never).
//  - Command frames: SetRotationProfile, AddPerturbation, InjectFault (kinds 1..5 on the
//    telemetry, 6..9 on the record's segments: link_faults.hpp), Stop.
//    StartCalibration, Operate and Rearm are the runner's and are counted.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "gyro/bus/codec.hpp"
#include "gyro/bus/isotp.hpp"
#include "gyro/bus/record_transfer.hpp"
#include "gyro/emulator/emulator_config.hpp"
#include "gyro/emulator/link_faults.hpp"
#include "gyro/frontend/board.hpp"

namespace gyro::emu {

struct FrontEndEmulatorStats {
  std::uint64_t frames_received = 0;
  std::uint64_t ticks = 0;               // board ticks run
  std::uint64_t telemetry_produced = 0;  // new telemetry frames (incl. tick 0)
  std::uint64_t telemetry_queued = 0;    // handed to the outbox (incl. re-sends, corrupted)
  std::uint64_t resends = 0;             // lockstep re-sends of the newest telemetry
  std::uint64_t answers_accepted = 0;    // AngleRates answering the newest telemetry
  std::uint64_t stale_answers = 0;       // lockstep: answering another telemetry
  std::uint64_t late_answers = 0;        // realtime: answering an older telemetry
  std::uint64_t max_answer_lag = 0;      // realtime: largest (newest seq - answers_seq)
  std::array<std::uint64_t, 7> bad_frames{};  // by CodecStatus (index 0, Ok, stays 0)
  std::uint64_t ignored_frames = 0;      // other nodes' traffic
  std::uint64_t fe_commands_applied = 0, fe_commands_refused = 0;
  std::uint64_t dc_applied = 0, dc_refused = 0;
  std::uint64_t commands_applied = 0, commands_rejected = 0, commands_for_runner = 0;
  std::uint64_t deadline_trips = 0, deadline_recoveries = 0;
  std::uint64_t truth_sent = 0;
  std::uint64_t records = 0;             // records whose first pass went out
  std::uint64_t blocks_sent = 0;         // first pass
  std::uint64_t blocks_resent = 0;       // after RequestBlocks
  std::uint64_t requests_refused = 0;    // RequestBlocks for no such record or block
  std::uint64_t segments_sent = 0;       // ISO-TP frames yielded by the sender
  std::uint64_t flow_controls = 0;       // ISO-TP flow-control frames taken
  std::uint64_t block_send_failures = 0; // a block's message failed (no flow control ...)
  std::uint64_t outbox_overflow = 0;
  FaultStats faults;

  std::uint64_t bad_frames_total() const {
    std::uint64_t s = 0;
    for (auto v : bad_frames) s += v;
    return s;
  }
};

// The board's configuration from the emulator's file: [device], [rotation], [frontend]'s
// rates, [emulator]'s read-out and limits (x0_m: the initial deflection).
fe::FrontEndBoardConfig board_config(const EmulatorConfig& cfg);

class FrontEndEmulator {
 public:
  // Throws std::invalid_argument for a configuration that cannot run.
  explicit FrontEndEmulator(const EmulatorConfig& cfg);

  void start(double wall_s);
  bool started() const { return started_; }
  // One received frame.  Never throws.
  void on_frame(const bus::CanFrame& f, double wall_s);
  // Timers (deadline, re-sends, the end of a silence) and the record's segments.
  void poll(double wall_s);
  // Realtime: one tick.
  void tick(double wall_s);
  bool pop_output(double wall_s, bus::CanFrame& out) { return outbox_.pop(wall_s, out); }
  double next_event_wall_s() const;
  bool stop_requested() const { return stop_; }
  void set_event_sink(std::function<void(const std::string&)> sink) { log_ = std::move(sink); }

  // --- inspection ------------------------------------------------------------------
  const EmulatorConfig& config() const { return cfg_; }
  const bus::FrameCodec& codec() const { return codec_; }
  const fe::FrontEndBoard& board() const { return board_; }
  fe::FrontEndBoard& board() { return board_; }  // tests and tools
  std::uint64_t periods() const { return board_.stats().ticks; }  // ticks
  double device_time_s() const { return board_.device_time_s(); }
  double period_wall_s() const;
  std::uint16_t last_seq() const { return last_seq_; }
  bool deadline_tripped() const { return tripped_; }
  bool sending_record() const;
  const Faults& faults() const { return outbox_.faults(); }
  const FrontEndEmulatorStats& stats() const { return stats_; }
  std::size_t outbox_size() const { return outbox_.size(); }
  std::uint64_t deadline_periods() const { return deadline_periods_; }

 private:
  void handle_answer(const bus::AngleRate& a, double wall_s);
  void handle_fe_command(const bus::FeCommand& c, double wall_s);
  bool apply_fe_command(const bus::FeCommand& c);
  bool request_blocks(const bus::FeCommand& c);
  void handle_dc(const bus::DcVoltages& d, double wall_s);
  void handle_command(const bus::Command& c, double wall_s);
  void handle_codec_frame(const bus::CanFrame& f, double wall_s);
  void reject(const bus::Command& c, const std::string& why);
  void runner_frame(double wall_s);
  void advance(int ticks, double wall_s);
  void one_tick(double wall_s);
  void emit(double wall_s, bool resend);
  void send_truth(double wall_s);
  void trip(double wall_s);
  void pump(double wall_s);
  bool start_next_block();
  void finish_first_pass();
  std::size_t encode_block(std::uint16_t index);
  void event(const std::string& s);

  EmulatorConfig cfg_;
  bus::FrameCodec codec_;
  fe::FrontEndBoard board_;
  FaultyOutbox outbox_;
  bus::IsoTpSender sender_;
  std::vector<std::uint8_t> block_;  // one encoded block (allocated once)
  std::uint64_t deadline_periods_ = 1;
  std::uint32_t telemetry_every_ = 1;  // during a transfer

  bool started_ = false, stop_ = false, tripped_ = false, any_runner_ = false, suppressed_ = false;
  double last_runner_wall_s_ = 0, last_emit_wall_s_ = 0;
  std::uint64_t ticks_since_runner_ = 0;
  std::uint16_t last_seq_ = 0;
  bus::FeTelemetry last_tm_{};
  std::uint8_t truth_seq_ = 0;

  // The record transfer: the first pass, then the runs RequestBlocks asked for.
  bool first_pass_ = false;
  std::uint16_t next_block_ = 0, block_count_ = 0;
  bool in_message_ = false;  // a block's message was handed to the sender
  struct Run {
    std::uint16_t next, end;
  };
  static constexpr std::size_t kMaxRuns = 32;
  std::array<Run, kMaxRuns> runs_{};
  std::size_t runs_head_ = 0, runs_n_ = 0;
  std::uint8_t transfer_id_ = 0;
  bus::RecordHeader transfer_header_{};

  FrontEndEmulatorStats stats_;
  std::function<void(const std::string&)> log_;
};

}  // namespace gyro::emu
