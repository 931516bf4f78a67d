// The runner's cycle() stepped with a fake clock against the device model in process,
// over an in-memory bus: the whole calibrate -> trim -> operate sequence, commands, bad
// input and the deadline.
#include <gtest/gtest.h>

#include <random>

#include "gyro/bus/memory_bus.hpp"
#include "gyro/integrator.hpp"
#include "gyro/runner.hpp"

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
    bus::CanFrame f;
    ASSERT_EQ(codec.encode(s, f), bus::CodecStatus::Ok);
    node.send(f);
  }
  void serve() {
    bus::CanFrame f;
    while (node.receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok) {
      bus::DriveVoltages d;
      if (codec.decode(f, d) != bus::CodecStatus::Ok || d.answers_seq != seq) continue;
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
