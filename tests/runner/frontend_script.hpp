// A scripted front end for the front-end runner's protocol tests (docs/frontend.md): it
// speaks the frames, keeps the modes, runs the capture phases by the tick and transfers
// the record over user-space ISO-TP, with faults to order (silence, a block always
// corrupted, a block lost once, StartCapture ignored).  Its record is the free ring-down
// of the device model at the DC voltages it was sent, released from the static deflection
// of the capture's voltage; in Run its telemetry is a pattern of fixed amplitude turning at
// a scripted rate, and its quadrature effort the one a loop would need to cancel the
// residual mismatch of the DC voltages it holds (retrim.hpp's relation).  Test code.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <deque>
#include <vector>

#include "gyro/bus/codec.hpp"
#include "gyro/bus/memory_bus.hpp"
#include "gyro/bus/message_channel.hpp"
#include "gyro/bus/record_transfer.hpp"
#include "gyro/model/integrator.hpp"
#include "gyro/runner/frontend_runner.hpp"

namespace gyro::test {

using bus::CapturePhase;
using bus::FeCommandCode;
using bus::FeMode;
using bus::RunState;

inline bus::IsoTpConfig isotp_config(const bus::FrameCodec& codec, bool runner_side) {
  bus::IsoTpConfig c;
  const auto& ids = codec.config().ids;
  c.tx_id = runner_side ? ids.isotp_fc : ids.isotp_data;
  c.rx_id = runner_side ? ids.isotp_data : ids.isotp_fc;
  return c;
}

struct ScriptedFrontEnd {
  const bus::FrameCodec& codec;
  bus::Transport& node;
  bus::FrameIsoTpChannel iso;
  bus::FrontEndLinkConfig link;
  DeviceParams truth;
  double tick_s;
  // state
  std::uint16_t seq = 0;
  std::uint64_t tick = 0;
  bool answered = false;
  FeMode mode = FeMode::Safe;
  CapturePhase phase = CapturePhase::Idle;
  std::uint8_t record_id = 0;
  long phase_ticks = 0;
  std::array<double, 8> dc{};
  double settle_s = 0.5e-3, ramp_s = 3e-3, hold_s = 0.2e-3;
  double cap_v = 0, cap_axis = 0, cap_record_s = 0;
  std::vector<std::vector<std::uint8_t>> blocks;
  std::deque<std::size_t> to_send;
  // pattern in Run
  // omega_rad_s: before the first DC voltages; then the pattern's own (pattern_omega).
  double rate_rad_s = 0, theta0_rad = 0.3, a_m = 1e-7, omega_rad_s = 2 * kPi * 7500;
  // faults
  bool silent = false, ignore_capture = false;
  int drop_answers = 0;  // AngleRates to lose (the front end never sees them)
  int corrupt_block = -1, drop_block_once = -1;
  // what the runner sent
  std::vector<bus::FeCommand> commands;
  std::vector<bus::DcVoltages> dcs;
  std::vector<bus::AngleRate> answers;
  std::uint64_t telemetry_sent = 0;

  ScriptedFrontEnd(const bus::FrameCodec& c, bus::Transport& n, const DeviceParams& dev,
                   const bus::FrontEndLinkConfig& l = {})
      : codec(c), node(n), iso(n, isotp_config(c, false), false), link(l), truth(dev), tick_s(1.0 / l.loop_rate_Hz) {}

  double t_s() const { return static_cast<double>(tick) * tick_s; }
  double theta(double t) const { return theta0_rad - rate_rad_s * t; }

  void send_telemetry() {
    if (silent) return;
    bus::FeTelemetry t;
    t.seq = seq;
    t.device_time_ns = static_cast<std::uint64_t>(std::llround(t_s() * 1e9));
    t.mode = phase == CapturePhase::Idle ? mode : FeMode::Capture;
    t.capture = phase;
    t.record_id = record_id;
    if (mode == FeMode::Run && phase == CapturePhase::Idle) fill_pattern(t);
    bus::CanFrame f;
    ASSERT_EQ(codec.encode(t, f), bus::CodecStatus::Ok);
    node.send(f);
    ++telemetry_sent;
  }
  // The pattern x = a cos(theta) cos psi, y = a sin(theta) cos psi, as averaged the
  // averages' delay before the frame's time: floor(f_inner / f_ref) inner samples
  // (docs/frontend.md §3).
  void fill_pattern(bus::FeTelemetry& t) const {
    const double w = pattern_omega(theta(t_s()));
    const double delay = std::floor(link.inner_rate_Hz * 2 * kPi / w) / link.inner_rate_Hz;
    const double th = theta(t_s() - delay);
    t.Cx_m = a_m * std::cos(th);
    t.Cy_m = a_m * std::sin(th);
    t.omega_rad_s = static_cast<float>(w);
    t.status = bus::kFePllLocked;
    t.u_Q_V_per_m = steady_effort(th);
  }
  // The DC voltages as the trim they are: A, B and v_q of docs/frontend.md §2.
  DriveVoltages dc_trim() const {
    DriveVoltages v;
    v.v_xx = 0.5 * (dc[0] + dc[1]);
    v.v_yy = 0.5 * (dc[4] + dc[5]);
    v.v_q = 0.5 * (dc[0] - dc[1]);
    return v;
  }
  ElectrodeVoltages dc_electrodes() const {
    ElectrodeVoltages V;
    for (std::size_t k = 0; k < 4; ++k) {
      V.Vx[k] = dc[k];
      V.Vy[k] = dc[4 + k];
    }
    return V;
  }
  // The stiffness a line pattern of amplitude a_m at th sees: the mechanics and the
  // plates' describing function (as the emulated board's device), along and across it.
  OrbitStiffness pattern_stiffness(double th) const {
    const Eigen::Vector2d n_par(std::cos(th), std::sin(th)), n_perp(-std::sin(th), std::cos(th));
    const Eigen::Matrix2d K = truth.K();
    const OrbitStiffness e = orbit_stiffness(truth.el, dc_electrodes(), th, a_m);
    return {n_par.dot(K * n_par) + e.along_N_per_m, n_perp.dot(K * n_par) + e.across_N_per_m};
  }
  // The frequency the pattern rings at once the quadrature is held: sqrt(k_along / m).
  double pattern_omega(double th) const {
    if (dcs.empty()) return omega_rad_s;
    const double k = pattern_stiffness(th).along_N_per_m;
    return k > 0 ? std::sqrt(k / truth.m_kg) : omega_rad_s;
  }
  double steady_effort(double th) const {
    const DriveVoltages v = dc_trim();
    const Eigen::Vector2d n_perp(-std::sin(th), std::cos(th));
    const double G = n_perp.dot(feedback_force_map(truth.el, v) * n_perp);
    return G > 0 ? pattern_stiffness(th).across_N_per_m / G : 0.0;
  }

  // Frames from the runner; an AngleRate answering the newest telemetry moves time on.
  void serve(double wall_s) {
    bus::CanFrame f;
    while (node.receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok) {
      if (iso.on_frame(f, wall_s)) continue;
      bus::Message m;
      if (codec.decode(f, m) != bus::CodecStatus::Ok) continue;
      if (const auto* c = std::get_if<bus::FeCommand>(&m)) on_command(*c);
      if (const auto* d = std::get_if<bus::DcVoltages>(&m)) {
        dcs.push_back(*d);
        dc = d->V;
      }
      if (const auto* a = std::get_if<bus::AngleRate>(&m)) {
        if (drop_answers > 0) {
          --drop_answers;
          continue;
        }
        answers.push_back(*a);
        if (a->answers_seq == seq && !answered) {
          answered = true;
          const int n = phase == CapturePhase::Transfer ? static_cast<int>(link.transfer_telemetry_every) : 1;
          for (int i = 0; i < n; ++i) advance_tick();
          seq = static_cast<std::uint16_t>(seq + n);
          answered = false;
          send_telemetry();
        }
      }
    }
    pump_transfer(wall_s);
  }

  void on_command(const bus::FeCommand& c) {
    commands.push_back(c);
    switch (c.code) {
      case FeCommandCode::SetMode:
        mode = static_cast<FeMode>(c.arg_u8);
        phase = CapturePhase::Idle;
        break;
      case FeCommandCode::SetCaptureTiming:
        settle_s = c.arg[0];
        ramp_s = c.arg[1];
        hold_s = c.arg[2];
        break;
      case FeCommandCode::StartCapture:
        if (ignore_capture) break;
        record_id = c.arg_u8;
        cap_v = c.arg[0];
        cap_axis = c.arg[1];
        cap_record_s = c.arg[2];
        enter(CapturePhase::Settle);
        break;
      case FeCommandCode::RequestBlocks:
        if (c.arg_u8 != record_id || blocks.empty()) break;
        for (std::size_t k = static_cast<std::size_t>(c.arg[0]);
             k < std::min(blocks.size(), static_cast<std::size_t>(c.arg[0] + c.arg[1])); ++k)
          to_send.push_back(k);
        break;
      default: break;
    }
  }

  long ticks_for(double s) const { return std::max(1L, std::lround(std::ceil(s / tick_s - 1e-9))); }
  void enter(CapturePhase p) {
    phase = p;
    switch (p) {
      case CapturePhase::Settle: phase_ticks = ticks_for(settle_s); break;
      case CapturePhase::Ramp: phase_ticks = ticks_for(ramp_s); break;
      case CapturePhase::Hold: phase_ticks = ticks_for(hold_s); break;
      case CapturePhase::Record: phase_ticks = ticks_for(cap_record_s); break;
      case CapturePhase::Transfer: make_record(); break;
      case CapturePhase::Idle: break;
    }
  }
  void advance_tick() {
    ++tick;
    if (phase == CapturePhase::Idle || phase == CapturePhase::Transfer) return;
    if (--phase_ticks > 0) return;
    enter(static_cast<CapturePhase>(static_cast<int>(phase) + 1));
  }

  // The ring-down at the DC voltages from the static deflection of v (cos axis, sin axis).
  void make_record() {
    const DriveVoltages held = dc_trim();
    const ElectrodeVoltages defl = capture_voltages(held, cap_v, cap_axis);  // docs/frontend.md §5
    const Eigen::Matrix2d K = truth.K() + electrostatic_stiffness_at_rest(truth.el, defl);
    const Eigen::Vector2d q0 = K.inverse() * electrostatic_force(truth.el, Eigen::Vector2d::Zero(), defl);
    Plant plant(truth, RotationProfile{});
    ExponentialIntegrator integ;
    State u(q0.x(), q0.y(), 0, 0);
    PlantInput in;
    in.V = electrode_voltages(held);
    const double fs = link.inner_rate_Hz;
    const auto n = static_cast<std::size_t>(std::lround(cap_record_s * fs));
    std::vector<float> xy;
    for (std::size_t k = 0; k < n; ++k) {
      xy.push_back(static_cast<float>(u[0]));
      xy.push_back(static_cast<float>(u[1]));
      integ.advance(plant, u, static_cast<double>(k) / fs, 1.0 / fs, in);
    }
    bus::RecordHeader h;
    h.n_samples = static_cast<std::uint32_t>(n);
    h.fs_Hz = fs;
    h.release_ns = static_cast<std::uint64_t>(std::llround(t_s() * 1e9));
    blocks = bus::encode_record_blocks(record_id, h, xy, link.block_bytes);
    to_send.clear();
    for (std::size_t k = 0; k < blocks.size(); ++k) to_send.push_back(k);
  }
  void pump_transfer(double wall_s) {
    iso.poll(wall_s);
    if (iso.sending()) return;
    if (to_send.empty()) {
      if (phase == CapturePhase::Transfer) {  // every block out once: back to Hold
        phase = CapturePhase::Idle;
        mode = FeMode::Hold;
      }
      return;
    }
    const std::size_t k = to_send.front();
    to_send.pop_front();
    std::vector<std::uint8_t> b = blocks[k];
    if (static_cast<int>(k) == drop_block_once) {
      drop_block_once = -1;
      return;
    }
    if (static_cast<int>(k) == corrupt_block) b[8] ^= 0x01;  // the CRC no longer matches
    iso.send_message(b);
    iso.poll(wall_s);
  }

  std::vector<bus::FeCommand> commands_of(FeCommandCode c) const {
    std::vector<bus::FeCommand> out;
    for (const auto& x : commands)
      if (x.code == c) out.push_back(x);
    return out;
  }
};

// The runner (node 0), the scripted front end (node 1) and a third node (2), stepped with
// a fake wall clock: 0.1 ms a step.
struct FeBench {
  bus::MemoryBus mb{3};
  bus::FrameCodec codec;
  RunnerConfig cfg;
  DeviceParams truth = paper_device(0.10, 10);
  std::unique_ptr<bus::FrameIsoTpChannel> records;
  std::unique_ptr<ScriptedFrontEnd> fe;
  std::unique_ptr<FrontEndRunner> run;
  double wall = 0, wall_step = 1e-4;

  FeBench() {
    cfg.nominal = paper_device();
    cfg.control_rate_Hz = cfg.frontend.loop_rate_Hz;
    build();
  }
  void build() {
    records = std::make_unique<bus::FrameIsoTpChannel>(mb.node(0), isotp_config(codec, true), false);
    fe = std::make_unique<ScriptedFrontEnd>(codec, mb.node(1), truth, cfg.frontend);
    run = std::make_unique<FrontEndRunner>(cfg, codec, mb.node(0), *records);
    fe->send_telemetry();
  }
  void step(int n = 1) {
    for (int i = 0; i < n; ++i) {
      run->cycle(wall);
      fe->serve(wall);
      wall += wall_step;
    }
  }
  void drain_third_node() {
    bus::CanFrame f;
    while (mb.node(2).receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok) {
    }
  }
  bool run_until(RunState s, int max_steps) {
    for (int i = 0; i < max_steps && run->state() != s; ++i) step();
    return run->state() == s;
  }
  // The re-trim's scene: calibrate into OPERATE, 20 ms under 1000 deg/s, then a 1 % mismatch
  // at 30 deg appears (the scripted effort is what a loop would need).  False: no OPERATE.
  bool operate_then_perturb() {
    step(5);
    run->command(bus::CommandCode::StartCalibration);
    if (!run_until(RunState::Operate, 80000)) return false;
    fe->rate_rad_s = deg2rad(1000);
    step(200);
    fe->truth.perturb_h_N_per_m = 0.01 * truth.kn_N_per_m;
    fe->truth.perturb_alpha_rad = deg2rad(30);
    return true;
  }
};

}  // namespace gyro::test
