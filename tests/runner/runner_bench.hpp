// The runner's tests' bench: cycle() stepped with a fake clock against the device model
// in process, over an in-memory bus (node 0 the runner, node 1 the device, node 2 a third
// node that sees the runner's frames and can send its own).  Header-only, test code.
#pragma once

#include <gtest/gtest.h>

#include <memory>
#include <random>
#include <vector>

#include "gyro/bus/lockstep.hpp"
#include "gyro/bus/memory_bus.hpp"
#include "gyro/model/integrator.hpp"
#include "gyro/runner/runner.hpp"

namespace gyro::test {

using bus::RunState;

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
      // The same handshake rule as the emulator's (bus::lockstep), not a copy of it.
      const bus::lockstep::DeviceSeqState st{true, have_drive, seq, last_drive_seq};
      const auto verdict = bus::lockstep::classify_lockstep_drive(st, d.seq, d.answers_seq);
      if (verdict == bus::lockstep::DriveVerdict::Repeat) {
        ++repeats;  // the runner never got the sample: send it again
        if (!silent) transmit();
        continue;
      }
      if (verdict == bus::lockstep::DriveVerdict::Stale) continue;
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

inline bus::CanFrame command_frame(const bus::FrameCodec& codec, bus::CommandCode c, std::uint8_t seq = 0) {
  bus::Command cmd;
  cmd.seq = seq;
  cmd.code = c;
  bus::CanFrame f;
  EXPECT_EQ(codec.encode(cmd, f), bus::CodecStatus::Ok);
  return f;
}
inline std::vector<bus::DriveVoltages> drives_seen(Bench& b) {
  std::vector<bus::DriveVoltages> out;
  bus::CanFrame f;
  bus::DriveVoltages d;
  while (b.mb.node(2).receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok)
    if (b.codec.decode(f, d) == bus::CodecStatus::Ok) out.push_back(d);
  return out;
}

}  // namespace gyro::test
