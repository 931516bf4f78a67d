// The device on the bus: the core of gyro-emulator (docs/design.md §2, §4, §6).
//
// An Emulator owns the plant state and device time.  It is fed CAN frames and wall-clock
// readings by its caller and queues the frames it wants to send; it never reads a clock,
// sleeps or touches a socket, so tests step it in process with fake time and the process
// (plant_emulator/gyro-emulator/main.cpp) is a thin loop around it.
//
// Protocol (the runner, rt/, speaks the other side; which drive answers which sample,
// re-sends and stale/ahead are bus::lockstep's rules, gyro/bus/lockstep.hpp, shared by both):
//  - lockstep (default): start() queues CapacitanceSample seq 0 at device time 0.  Each
//    valid DriveVoltages (decodes Ok and answers_seq == seq of the last sample produced)
//    applies its 8 voltages (clamped to +-voltage_limit_V; DriveMode::Safe = all 0 V),
//    advances the plant by dt = 1/control_rate_Hz and queues the next sample (seq + 1).
//    A repeat of the drive that answered the previous sample (same seq; the runner's
//    lockstep retry: the sample it answers never arrived) re-sends the last sample.
//    Any other drive is stale: ignored and counted.  The last sample is re-sent every
//    resend_s of wall time while no valid drive has arrived yet, or while the deadline
//    is tripped (so that a lost sample cannot dead-lock the pair for good), and once at
//    the end of a silence fault that swallowed it.
//  - realtime: the caller paces tick() on absolute deadlines (period_wall_s()); each tick
//    advances one period with the latest voltages received and queues a sample.  A drive
//    is valid if it answers a sample already produced and its own seq moves forward;
//    answering an older sample than the newest is allowed (counted as late).
//  - deadline (both): no valid drive for deadline_s of wall time (lockstep; checked in
//    poll()) or for deadline_periods() ticks (realtime; deadline_s of wall time at the
//    nominal tick rate) puts all electrodes to 0 V and sets kSampleDriveDeadline in the
//    samples until a valid drive arrives.  The watchdog is armed by the first valid
//    drive: before it the electrodes are at 0 V anyway, and a runner started later than
//    deadline_s after the emulator must not find the deadline bit in its first sample.
//  - commands (Command frames): SetRotationProfile, AddPerturbation, InjectFault, Stop
//    (see on_frame); StartCalibration/Operate/Rearm are the runner's and are ignored.
//  - truth (both): a DeviceTruth frame (docs/frontend.md §4) for every device period that
//    is a multiple of emulator.truth_every, once the truth for it is known (the truth's
//    window centre, truth_delay_periods() later): the true pattern angle, -int Omega dt
//    and Omega at that period.  The sample faults do not touch it.
//  - status, params and angle frames (other nodes' traffic) are ignored; frames that do
//    not decode are counted by CodecStatus, never acted on.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "gyro/bus/codec.hpp"
#include "gyro/bus/sequence.hpp"
#include "gyro/emulator/emulator_config.hpp"
#include "gyro/emulator/link_faults.hpp"
#include "gyro/model/integrator.hpp"
#include "gyro/model/plant.hpp"
#include "gyro/model/readout.hpp"

namespace gyro::emu {

// Emulator-specific CapacitanceSample::status bits (the codec defines 0x0001 overrange,
// 0x0002 stale, 0x8000 fault injected; the emulator sets 0x0001 and 0x8000 too).
inline constexpr std::uint16_t kSampleDriveDeadline = 0x0004;  // no valid drive: 0 V applied
inline constexpr std::uint16_t kSamplePullIn = 0x0008;         // mass hit the electrode stop

struct EmulatorStats {
  std::uint64_t frames_received = 0;   // every frame given to on_frame()
  std::uint64_t samples_produced = 0;  // new samples (one per period, plus seq 0)
  std::uint64_t samples_queued = 0;    // handed to the outbox (incl. re-sends, corrupted)
  std::uint64_t resends = 0;           // lockstep re-sends of the last sample
  std::uint64_t drives_accepted = 0;
  std::uint64_t stale_drives = 0;      // decoded fine but answering the wrong sample
  std::uint64_t late_drives = 0;       // realtime: accepted, answering an older sample
  std::uint64_t max_drive_lag = 0;     // realtime: largest (newest seq - answers_seq)
  std::uint64_t drives_lost = 0;       // gaps in the accepted drives' own counter
  std::array<std::uint64_t, 7> bad_frames{};  // by CodecStatus (index 0, Ok, stays 0)
  std::uint64_t ignored_frames = 0;    // status/params/angle/sample traffic of other nodes
  std::uint64_t commands_applied = 0;
  std::uint64_t commands_rejected = 0; // bad arguments (e.g. |h| >= kn, probability > 1)
  std::uint64_t commands_for_runner = 0;  // StartCalibration, Operate, Rearm
  std::uint64_t deadline_trips = 0;
  std::uint64_t deadline_recoveries = 0;
  std::uint64_t safe_drives = 0;       // accepted drives in DriveMode::Safe
  std::uint64_t voltages_clamped = 0;  // electrode values clamped to voltage_limit_V
  std::uint64_t overrange_samples = 0; // a channel clipped to the wire range
  std::uint64_t pull_ins = 0;          // the mass reached the gap (held at the stop)
  std::uint64_t integrator_errors = 0; // non-finite state (reset to rest)
  std::uint64_t outbox_overflow = 0;   // queued frames dropped because the outbox was full
  std::uint64_t truth_frames = 0;      // DeviceTruth frames queued
  FaultStats faults;

  std::uint64_t bad_frames_total() const {
    std::uint64_t s = 0;
    for (auto v : bad_frames) s += v;
    return s;
  }
};

class Emulator {
 public:
  // Throws std::invalid_argument for options that cannot run (rate <= 0 ...); configs
  // from parse_emulator_config are always accepted.
  explicit Emulator(const EmulatorConfig& cfg);

  // Lockstep and realtime: produces and queues sample seq 0 at device time 0.
  void start(double wall_s);
  bool started() const { return started_; }

  // One received frame at wall time `wall_s` (see the protocol above).  Never throws.
  void on_frame(const bus::CanFrame& f, double wall_s);

  // Timers: deadline (lockstep), lockstep re-sends, the end of a silence.  Cheap; call
  // after every receive or receive timeout.
  void poll(double wall_s);

  // Realtime: one period with the latest voltages; queues the next sample.
  void tick(double wall_s);

  // The next queued frame whose send time has come (false: none due).
  bool pop_output(double wall_s, bus::CanFrame& out);
  // Wall time of the next thing poll()/pop_output() would do (+inf: nothing pending).
  double next_event_wall_s() const;

  bool stop_requested() const { return stop_; }

  // Event log lines for the operator (commands, deadline trips); optional.
  void set_event_sink(std::function<void(const std::string&)> sink) { log_ = std::move(sink); }

  // --- inspection ------------------------------------------------------------------
  const EmulatorConfig& config() const { return cfg_; }
  const bus::FrameCodec& codec() const { return codec_; }
  const Plant& plant() const { return *plant_; }
  const State& state() const { return u_; }
  std::uint64_t periods() const { return periods_; }
  double device_time_s() const { return static_cast<double>(periods_) * dt_; }
  std::uint64_t device_time_ns() const;
  double dt_s() const { return dt_; }
  std::uint16_t last_sample_seq() const { return last_seq_; }
  const bus::CapacitanceSample& last_sample() const { return last_sample_; }
  const ElectrodeVoltages& applied_voltages() const { return applied_; }
  bool deadline_tripped() const { return tripped_; }
  const Faults& faults() const { return outbox_.faults(); }
  const EmulatorStats& stats() const { return stats_; }
  std::size_t outbox_size() const { return outbox_.size(); }  // frames waiting
  std::uint64_t deadline_periods() const { return deadline_periods_; }
  // -integral of Omega dt over the run, across SetRotationProfile changes (eq. 8).
  double ideal_angle_rad() const;
  // The device's true pattern angle, unwrapped: the plant's own orbit averaged over one
  // carrier period (gyro::AveragedPattern, with the inertial velocity and the frequency of
  // the plant's stiffness plus the electrodes' at the applied voltages), so it has neither
  // the read-out noise nor a twice-per-cycle ripple.  It refers to the centre of that
  // window, true_pattern_device_time_s(), truth_delay_periods() before device_time_s().
  // While the orbit is smaller than kTruthMinAmplitude_m the angle is undefined and the
  // unwrap restarts from the principal value in (-pi/2, pi/2]: a pattern excited from
  // rest along x starts at 0, like the runner's phi.
  double true_pattern_angle_rad() const { return truth_angle_.value(); }
  double true_pattern_device_time_s() const;
  std::uint64_t truth_delay_periods() const { return truth_.delay_samples(); }
  const AveragedPattern& true_pattern() const { return truth_; }  // a, b; phi mod pi
  static constexpr double kTruthMinAmplitude_m = 1e-9;

  // Direct controls for tests and tools (the same paths as the bus commands).
  bool set_rotation(const RotationProfile& rot);
  bool add_perturbation(double delta_h_rel, double delta_alpha_rad);

 private:
  void handle_drive(const bus::CanFrame& f, double wall_s);
  void accept_drive(const bus::DriveVoltages& d, double wall_s);
  void handle_command(const bus::Command& c, double wall_s);
  void command_rotation(const bus::Command& c);
  void command_inject_fault(const bus::Command& c, double wall_s);
  void reject(const bus::Command& c, const std::string& why);
  void set_voltages(const bus::DriveVoltages& d);
  void advance_one_period();
  void produce_sample();
  void emit(double wall_s, bool resend);
  void send_truth_if_due(double wall_s);
  void trip(double wall_s);
  void rebuild_plant();
  void update_truth();
  void event(const std::string& s);
  std::uint16_t status_bits(double wall_s) const;

  EmulatorConfig cfg_;
  bus::FrameCodec codec_;
  double dt_;
  std::uint64_t deadline_periods_;
  DeviceParams dev_;
  RotationHistory rot_;  // the profile, across SetRotationProfile changes
  std::optional<Plant> plant_;
  Integrator integ_;
  State u_ = State::Zero();
  std::uint64_t periods_ = 0;
  AveragedPattern truth_;           // the plant's averaged orbit (update_truth)
  PatternAngleTracker truth_angle_; // its angle, unwrapped
  // -int Omega dt and Omega for the last delay + 1 periods: the truth frame's values at
  // the truth's own (past) time.  Allocated at construction.
  std::vector<std::array<double, 2>> truth_ideal_;
  std::uint8_t truth_seq_ = 0;

  ElectrodeVoltages commanded_{};  // last valid drive (clamped; zeros for Safe)
  ElectrodeVoltages applied_{};    // what acts on the plant (zeros while tripped)
  bool tripped_ = false;
  bool at_stop_ = false;
  bool started_ = false;
  bool any_drive_ = false;
  bool stop_ = false;
  double last_drive_wall_s_ = 0;
  double last_emit_wall_s_ = 0;
  std::uint64_t ticks_since_drive_ = 0;
  bool suppressed_ = false;  // the last sample was swallowed by a silence
  std::uint16_t last_drive_seq_ = 0;
  bus::SequenceTracker drive_seq_{16};

  std::uint16_t last_seq_ = 0;
  bus::CapacitanceSample last_sample_{};
  std::uint16_t sample_bits_ = 0;  // overrange/pull-in bits of last_sample_

  std::mt19937_64 noise_rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};

  // Frames waiting for their due time, with the injected faults (link_faults.hpp; a ring:
  // a std::deque here allocated and freed a block every few frames).
  FaultyOutbox outbox_;
  ReadoutChain readout_;  // the read-out chain's offsets and pick-off (emulator options)
  EmulatorStats stats_;
  std::function<void(const std::string&)> log_;
};

}  // namespace gyro::emu
