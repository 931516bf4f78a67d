// The runner's cycle() stepped with a fake clock against the device model in process,
// over an in-memory bus: the whole calibrate -> trim -> operate sequence, commands, bad
// input and the deadline.
#include <gtest/gtest.h>

#include <random>

#include "gyro/bus/memory_bus.hpp"
#include "gyro/model/integrator.hpp"
#include "gyro/runner/runner.hpp"

using namespace gyro;
using bus::RunState;

namespace {

// A minimal device on the bus: answers each drive frame with the next sample.
struct Device {
  Plant plant;
  Integrator integ;
  State u = State::Zero();
  double t = 0, dt;
  std::uint16_t seq = 0;
  double noise_m;
  std::mt19937_64 rng{5};
  bool silent = false;
  int drop_next = 0;             // swallow this many sample transmissions (a lost frame)
  int repeats = 0;               // lockstep retries answered (the emulator's behaviour)
  bool have_drive = false;
  std::uint16_t last_drive_seq = 0;
  bus::CanFrame last_frame{};
  const bus::FrameCodec& codec;
  bus::Transport& node;

  Device(const DeviceParams& p, const RotationProfile& r, double fs, double noise, const bus::FrameCodec& c,
         bus::Transport& n)
      : plant(p, r), dt(1 / fs), noise_m(noise), codec(c), node(n) {}

  void send_sample() {
    if (silent) return;
    std::normal_distribution<double> nd(0, noise_m);
    const Eigen::Vector2d q(u[0] + nd(rng), u[1] + nd(rng));
    const auto C = capacitances(plant.params().el, q);
    bus::CapacitanceSample s;
    s.seq = seq;
    s.device_time_ns = static_cast<std::uint64_t>(std::llround(t * 1e9));
    for (int k = 0; k < 8; ++k) s.C_fF[k] = C[k] * 1e15;
    ASSERT_EQ(codec.encode(s, last_frame), bus::CodecStatus::Ok);
    transmit();
  }
  void transmit() {
    if (drop_next > 0) {
      --drop_next;
      return;
    }
    node.send(last_frame);
  }
  void serve() {
    bus::CanFrame f;
    while (node.receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok) {
      bus::DriveVoltages d;
      if (codec.decode(f, d) != bus::CodecStatus::Ok) continue;
      if (have_drive && d.answers_seq == static_cast<std::uint16_t>(seq - 1) && d.seq == last_drive_seq) {
        ++repeats;  // the runner never got the sample: send it again
        if (!silent) transmit();
        continue;
      }
      if (d.answers_seq != seq) continue;
      have_drive = true;
      last_drive_seq = d.seq;
      PlantInput in;
      if (d.mode != bus::DriveMode::Safe)
        for (int k = 0; k < 4; ++k) {
          in.V.Vx[k] = d.V[k];
          in.V.Vy[k] = d.V[4 + k];
        }
      ASSERT_EQ(integ.advance(plant, u, t, dt, in), StepStatus::Ok);
      t += dt;
      ++seq;
      send_sample();
    }
  }
};

struct Bench {
  bus::MemoryBus mb{3};
  bus::FrameCodec codec;
  RunnerConfig cfg;
  DeviceParams truth = paper_device(0.10, 10);
  double rate = 300.0;
  std::unique_ptr<Device> dev;
  std::unique_ptr<Runner> run;
  double wall = 0;

  explicit Bench(double noise = 1e-9) {
    truth.set_Q(1e4);
    cfg.nominal = paper_device();
    cfg.noise_m = noise;
    dev = std::make_unique<Device>(truth, RotationProfile::constant(rate), cfg.control_rate_Hz, noise, codec, mb.node(1));
    run = std::make_unique<Runner>(cfg, codec, mb.node(0));
    dev->send_sample();
  }
  void step(int n = 1) {
    for (int i = 0; i < n; ++i) {
      run->cycle(wall);
      dev->serve();
      wall += 1e-5;
    }
  }
  bool run_until(RunState s, int max_periods) {
    for (int i = 0; i < max_periods && run->state() != s; ++i) step();
    return run->state() == s;
  }
};

}  // namespace

TEST(Runner, CalibrateTrimOperateOverTheBus) {
  Bench b;
  EXPECT_EQ(b.run->state(), RunState::Idle);
  b.step(10);
  b.run->command(bus::CommandCode::StartCalibration);
  ASSERT_TRUE(b.run_until(RunState::Trim, 20000)) << to_string(b.run->fault());
  const auto& id = b.run->results().id;
  EXPECT_NEAR(100 * id.h_rel(), 10.0, 0.05);
  EXPECT_NEAR(rad2deg(id.alpha_rad), 10.0, 0.05);
  ASSERT_TRUE(b.run_until(RunState::Operate, 20000)) << to_string(b.run->fault());
  EXPECT_TRUE(b.run->results().verified);
  EXPECT_LT(std::abs(b.run->results().verify.h_rel()), 0.0005);
  // run until the pattern is released, then 40 ms of OPERATE with a 1 % perturbation
  // added half way
  for (int i = 0; i < 2000 && b.run->results().operate_start_device_s < 0; ++i) b.step();
  const double t0 = b.run->results().operate_start_device_s;
  ASSERT_GT(t0, 0);
  b.step(4000);
  DeviceParams p = b.truth;
  p.perturb_h_N_per_m = 0.01 * p.kn_N_per_m;
  p.perturb_alpha_rad = deg2rad(30);
  b.dev->plant = Plant(p, b.dev->plant.rotation());
  b.step(4000);
  const double t1 = b.run->device_time_s();
  const double ideal = -b.rate * (t1 - t0);
  const double phi = b.run->results().phi_rad;
  std::printf("identified h/kn %.4f %% alpha %.4f deg; residual after trim %.4f %%; "
              "phi/ideal over %.1f ms of OPERATE = %.5f\n",
              100 * id.h_rel(), rad2deg(id.alpha_rad), 100 * b.run->results().verify.h_rel(), 1e3 * (t1 - t0),
              phi / ideal);
  EXPECT_NEAR(phi / ideal, 1.0, 0.01) << "phi " << phi << " ideal " << ideal;
  EXPECT_EQ(b.run->counters().samples_lost, 0u);
  EXPECT_EQ(b.run->counters().bad_frames, 0u);
  const std::vector<RunState> want{RunState::Idle, RunState::Calibrate, RunState::Trim, RunState::Operate};
  EXPECT_EQ(b.run->results().states, want);
}

TEST(Runner, CommandsOnlyInTheirStates) {
  Bench b;
  b.step(5);
  b.run->command(bus::CommandCode::Operate);  // not trimmed: refused
  EXPECT_EQ(b.run->state(), RunState::Idle);
  EXPECT_EQ(b.run->counters().commands_refused, 1u);
  b.run->command(bus::CommandCode::StartCalibration);
  b.step(5);
  b.run->command(bus::CommandCode::Operate);  // during CALIBRATE: refused and counted
  b.run->command(bus::CommandCode::StartCalibration);
  EXPECT_EQ(b.run->state(), RunState::Calibrate);
  EXPECT_EQ(b.run->counters().commands_refused, 3u);
}

TEST(Runner, SilentDeviceFaultsSafeAndRearms) {
  Bench b;
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  b.step(300);
  ASSERT_EQ(b.run->state(), RunState::Calibrate);
  b.dev->silent = true;
  b.step(2);
  // frames stop; the wall clock runs on past the deadline
  for (int i = 0; i < 10; ++i) {
    b.wall += 0.01;
    b.step();
  }
  EXPECT_EQ(b.run->state(), RunState::Fault);
  EXPECT_EQ(b.run->fault(), FaultCode::SampleDeadline);
  // FAULT is latched: the device coming back does not clear it
  b.dev->silent = false;
  b.dev->send_sample();
  b.step(20);
  EXPECT_EQ(b.run->state(), RunState::Fault);
  // and the output is safe
  bus::CanFrame f;
  bus::DriveVoltages d;
  bool saw = false;
  auto& dn = b.mb.node(2);  // the third node sees the runner's frames
  while (dn.receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok)
    if (b.codec.decode(f, d) == bus::CodecStatus::Ok) saw = true;
  EXPECT_TRUE(saw);
  EXPECT_EQ(d.mode, bus::DriveMode::Safe);
  for (double v : d.V) EXPECT_EQ(v, 0.0);
  b.run->command(bus::CommandCode::Rearm);
  EXPECT_EQ(b.run->state(), RunState::Idle);
}

TEST(Runner, BadFramesAreCountedNotUsed) {
  Bench b;
  b.step(5);
  auto& other = b.mb.node(2);
  bus::CanFrame f;
  bus::CapacitanceSample s;
  s.seq = 999;
  s.C_fF.fill(10.0);
  ASSERT_EQ(b.codec.encode(s, f), bus::CodecStatus::Ok);
  f.data[5] ^= 0xFF;  // bad check
  other.send(f);
  bus::CanFrame unknown;
  unknown.id = 0x7FF;
  unknown.fd = true;
  unknown.len = 8;
  other.send(unknown);
  bus::CanFrame shortf = f;
  shortf.len = 12;  // wrong length
  other.send(shortf);
  b.step(3);
  const auto& n = b.run->counters();
  EXPECT_EQ(n.bad_frames, 3u);
  EXPECT_EQ(n.bad_by_status[static_cast<int>(bus::CodecStatus::BadCheck)], 1u);
  EXPECT_EQ(n.bad_by_status[static_cast<int>(bus::CodecStatus::UnknownId)], 1u);
  EXPECT_EQ(n.bad_by_status[static_cast<int>(bus::CodecStatus::WrongLength)], 1u);
  EXPECT_EQ(b.run->state(), RunState::Idle);
  // A repeated (stale) sample is counted and ignored.
  bus::CapacitanceSample again;
  again.seq = b.dev->seq;
  const auto C = capacitances(b.truth.el, Eigen::Vector2d::Zero());
  for (int k = 0; k < 8; ++k) again.C_fF[k] = C[k] * 1e15;
  ASSERT_EQ(b.codec.encode(again, f), bus::CodecStatus::Ok);
  other.send(f);
  b.run->cycle(b.wall);
  EXPECT_EQ(b.run->counters().stale_samples, 1u);
}

TEST(Runner, RefusedTrimFaults) {
  // The paper's prototype (72 %, 45 deg) cannot be trimmed: FAULT, not a dangerous bias.
  Bench b;
  b.truth = paper_device(0.72, 45);
  b.dev->plant = Plant(b.truth, RotationProfile{});
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  b.run_until(RunState::Fault, 20000);
  EXPECT_EQ(b.run->fault(), FaultCode::TrimRefused);
}

TEST(Runner, CommandedVoltagesNeverExceedTheLimit) {
  // A limit below what the deflect-and-release needs (about 5.4 V): clamped and counted,
  // never sent above the limit, in any state.
  Bench b;
  b.cfg.voltage_limit_V = 3.0;
  b.run = std::make_unique<Runner>(b.cfg, b.codec, b.mb.node(0));
  b.dev->send_sample();
  b.run->command(bus::CommandCode::StartCalibration);
  double vmax = 0;
  auto& mon = b.mb.node(2);
  for (int i = 0; i < 30000 && b.run->state() != RunState::Fault; ++i) {
    b.step();
    bus::CanFrame f;
    bus::DriveVoltages d;
    while (mon.receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok)
      if (b.codec.decode(f, d) == bus::CodecStatus::Ok)
        for (double v : d.V) vmax = std::max(vmax, std::abs(v));
  }
  EXPECT_LE(vmax, 3.0);
  EXPECT_GT(b.run->counters().voltage_clamps, 0u);
  // The trim needs about 12 V on some electrodes: refused, not applied clipped.
  EXPECT_EQ(b.run->state(), RunState::Fault);
  EXPECT_EQ(b.run->fault(), FaultCode::TrimRefused);
  EXPECT_FALSE(b.run->results().trimmed);
}

// ---- safety limits: commands only from the command ID and in their states,
// trim margin, bus-off, lockstep retries and sequence numbers -----------------------------

namespace {
bus::CanFrame command_frame(const bus::FrameCodec& codec, bus::CommandCode c, std::uint8_t seq = 0) {
  bus::Command cmd;
  cmd.seq = seq;
  cmd.code = c;
  bus::CanFrame f;
  EXPECT_EQ(codec.encode(cmd, f), bus::CodecStatus::Ok);
  return f;
}
std::vector<bus::DriveVoltages> drives_seen(Bench& b) {
  std::vector<bus::DriveVoltages> out;
  bus::CanFrame f;
  bus::DriveVoltages d;
  while (b.mb.node(2).receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok)
    if (b.codec.decode(f, d) == bus::CodecStatus::Ok) out.push_back(d);
  return out;
}
}  // namespace

TEST(Runner, CommandsOverTheBusOnlyFromTheCommandIdAndInTheirStates) {
  Bench b;
  auto& other = b.mb.node(2);
  b.step(5);
  other.send(command_frame(b.codec, bus::CommandCode::StartCalibration, 1));
  b.step(50);
  ASSERT_EQ(b.run->state(), RunState::Calibrate);
  // OPERATE from a third node during CALIBRATE: refused and counted, calibration goes on.
  other.send(command_frame(b.codec, bus::CommandCode::Operate, 2));
  b.step(3);
  EXPECT_EQ(b.run->state(), RunState::Calibrate);
  EXPECT_EQ(b.run->counters().commands, 2u);
  EXPECT_EQ(b.run->counters().commands_refused, 1u);
  // The same (valid, sealed) Stop payload on another ID is not a command: never acted on.
  bus::CanFrame wrong = command_frame(b.codec, bus::CommandCode::Stop, 3);
  wrong.id = b.codec.config().ids.command + 1;
  other.send(wrong);
  b.step(3);
  EXPECT_FALSE(b.run->stop_requested());
  EXPECT_EQ(b.run->counters().commands, 2u);
  EXPECT_EQ(b.run->counters().bad_by_status[static_cast<int>(bus::CodecStatus::UnknownId)], 1u);
  // Rearm outside FAULT: refused.
  other.send(command_frame(b.codec, bus::CommandCode::Rearm, 4));
  b.step(3);
  EXPECT_EQ(b.run->state(), RunState::Calibrate);
  EXPECT_EQ(b.run->counters().commands_refused, 2u);
  // In FAULT neither StartCalibration nor Operate is taken: FAULT stays latched until Rearm.
  b.dev->silent = true;
  for (int i = 0; i < 10; ++i) {
    b.wall += 0.01;
    b.step();
  }
  ASSERT_EQ(b.run->state(), RunState::Fault);
  b.dev->silent = false;
  other.send(command_frame(b.codec, bus::CommandCode::StartCalibration, 5));
  other.send(command_frame(b.codec, bus::CommandCode::Operate, 6));
  b.step(3);
  EXPECT_EQ(b.run->state(), RunState::Fault);
  EXPECT_EQ(b.run->counters().commands_refused, 4u);
  other.send(command_frame(b.codec, bus::CommandCode::Rearm, 7));
  b.step(1);
  EXPECT_EQ(b.run->state(), RunState::Idle);
  EXPECT_EQ(b.run->fault(), FaultCode::None);
}

TEST(Runner, TrimMarginIsConfigurableAndEnforced) {
  // The margin must be positive: a zero or negative one would let the trim reach k <= 0.
  for (double bad : {0.0, -0.1, std::nan("")}) {
    Bench b;
    b.cfg.trim_margin_N_per_m = bad;
    EXPECT_THROW(Runner(b.cfg, b.codec, b.mb.node(0)), std::invalid_argument) << bad;
  }
  // At the default margin the demo device trims (k_tuned about 0.92 N/m, above it) ...
  {
    Bench b;
    b.step(5);
    b.run->command(bus::CommandCode::StartCalibration);
    ASSERT_TRUE(b.run_until(RunState::Operate, 20000)) << to_string(b.run->fault());
    EXPECT_GT(b.run->results().trim.k_tuned_N_per_m, b.cfg.trim_margin_N_per_m);
  }
  // ... and a margin above what the optimum leaves refuses it: FAULT, nothing applied.
  Bench b;
  b.cfg.trim_margin_N_per_m = 1.0;
  b.run = std::make_unique<Runner>(b.cfg, b.codec, b.mb.node(0));
  b.dev->send_sample();
  b.run->command(bus::CommandCode::StartCalibration);
  b.run_until(RunState::Fault, 20000);
  EXPECT_EQ(b.run->fault(), FaultCode::TrimRefused);
  EXPECT_FALSE(b.run->results().trimmed);
  b.step(5);
  const auto d = drives_seen(b);
  ASSERT_FALSE(d.empty());
  EXPECT_EQ(d.back().mode, bus::DriveMode::Safe);
  for (const auto& x : d) EXPECT_NE(x.mode, bus::DriveMode::Operate);
}

TEST(Runner, ErrorFramesAreCountedAndBusOffFaultsSafe) {
  Bench b;
  auto& other = b.mb.node(2);
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  b.step(100);
  bus::CanFrame e;
  e.error = true;
  e.id = 0x008;  // CAN_ERR_PROT: a protocol violation somewhere on the bus
  e.len = 8;
  other.send(e);
  b.step(2);
  EXPECT_EQ(b.run->counters().error_frames, 1u);
  EXPECT_EQ(b.run->counters().bad_by_status[static_cast<int>(bus::CodecStatus::ErrorFrame)], 1u);
  EXPECT_EQ(b.run->state(), RunState::Calibrate);
  e.id = 0x040;  // CAN_ERR_BUSOFF
  other.send(e);
  drives_seen(b);
  b.step(3);
  EXPECT_EQ(b.run->state(), RunState::Fault);
  EXPECT_EQ(b.run->fault(), FaultCode::BusOff);
  EXPECT_EQ(b.run->counters().bus_off, 1u);
  const auto d = drives_seen(b);
  ASSERT_FALSE(d.empty());
  for (const auto& x : d) {
    EXPECT_EQ(x.mode, bus::DriveMode::Safe);
    for (double v : x.V) EXPECT_EQ(v, 0.0);
  }
  b.step(20);
  EXPECT_EQ(b.run->state(), RunState::Fault);  // latched
  b.run->command(bus::CommandCode::Rearm);
  EXPECT_EQ(b.run->state(), RunState::Idle);
}

TEST(Runner, LockstepRetryRecoversALostSample) {
  Bench b;
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  b.step(50);
  b.dev->drop_next = 3;  // the next sample and two retries of it are lost
  b.step();              // (the one already queued is used and answered)
  const auto samples = b.run->counters().samples;
  // 5 ms of wall per retry; the runner waits, repeats its drive, the device re-sends.
  for (int i = 0; i < 4000 && b.run->counters().samples == samples; ++i) b.step();
  EXPECT_EQ(b.run->counters().samples, samples + 1);
  EXPECT_EQ(b.run->counters().drive_resends, 3u);
  EXPECT_EQ(b.dev->repeats, 3);
  EXPECT_EQ(b.run->counters().samples_lost, 0u);
  EXPECT_EQ(b.run->state(), RunState::Calibrate);
  ASSERT_TRUE(b.run_until(RunState::Operate, 20000)) << to_string(b.run->fault());
  // A lost drive: the device never got it; the repeat is the drive itself.
  b.step(10);
  b.run->cycle(b.wall);  // uses a sample and answers it ...
  bus::CanFrame lost;    // ... but nothing it sent reaches the device
  while (b.mb.node(1).receive(lost, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok) {
  }
  b.wall += 1e-5;
  const auto s2 = b.run->counters().samples;
  for (int i = 0; i < 4000 && b.run->counters().samples == s2; ++i) b.step();
  EXPECT_EQ(b.run->counters().samples, s2 + 1);
  EXPECT_EQ(b.run->counters().drive_resends, 4u);
  EXPECT_EQ(b.run->state(), RunState::Operate);
}

TEST(Runner, LockstepSampleAheadOrRepeatedIsNeverUsed) {
  Bench b;
  b.step(20);
  auto& other = b.mb.node(2);
  // A valid, sealed sample from a third node, numbered ahead of the device.
  bus::CapacitanceSample s;
  s.seq = static_cast<std::uint16_t>(b.dev->seq + 5);
  const auto C = capacitances(b.truth.el, Eigen::Vector2d(0.5e-6, 0));
  for (int k = 0; k < 8; ++k) s.C_fF[k] = C[k] * 1e15;
  bus::CanFrame f;
  ASSERT_EQ(b.codec.encode(s, f), bus::CodecStatus::Ok);
  other.send(f);
  // An out-of-range one (deflection beyond the gap) with the number the device sends next.
  bus::CapacitanceSample o = s;
  o.seq = static_cast<std::uint16_t>(b.dev->seq + 1);
  o.C_fF.fill(0.0);
  o.C_fF[0] = 2000.0;
  ASSERT_EQ(b.codec.encode(o, f), bus::CodecStatus::Ok);
  other.send(f);
  const auto n0 = b.run->counters().samples;
  b.step(20);
  EXPECT_EQ(b.run->counters().sequence_errors, 1u);
  EXPECT_EQ(b.run->counters().bad_by_status[static_cast<int>(bus::CodecStatus::OutOfRange)], 1u);
  // the device's own samples are still in order and used, one per period
  EXPECT_EQ(b.run->counters().samples, n0 + 20);
  EXPECT_EQ(b.run->counters().stale_samples, 0u);
  EXPECT_EQ(b.run->counters().samples_lost, 0u);
}
