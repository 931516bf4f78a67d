// rt/runner/src/operate.cpp against the emulator's truth: calibrate -> trim -> operate in
// process (the runner's cycle() and gyro::emu::Emulator in lockstep over a memory bus) on
// the paper's device (h/kn 10 %, alpha 10 deg, Q 1e4, 1 nm of read-out noise), with the
// paper's further 1 % at 30 deg added half way through 100 ms of OPERATE.  Every
// AngleOutput frame after 10 ms of OPERATE must be within 0.2 deg of the device's true
// pattern angle (Emulator::true_pattern_angle_rad at the frame's device time), and the
// device's angle and the runner's must follow -int Omega dt.  Only the bus frames are
// used, so the test runs on any runner that speaks the protocol.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <vector>

#include "gyro/bus/memory_bus.hpp"
#include "gyro/emulator/emulator.hpp"
#include "gyro/runner/runner.hpp"

using namespace gyro;

namespace {

struct AngleFrame {
  double t_s, phi_rad;
  std::uint64_t device_time_ns;
};

// The runner on node 0, the emulator behind node 1, node 2 listens (angle frames).
struct Loop {
  bus::MemoryBus mb{3};
  bus::FrameCodec codec;
  emu::EmulatorConfig ecfg;
  RunnerConfig rcfg;
  std::unique_ptr<emu::Emulator> emu;
  std::unique_ptr<Runner> run;
  double wall = 0;
  std::vector<double> truth_rad;  // by device period (the truth refers to truth_delay_periods() back)
  std::vector<double> ideal_rad;  // -int Omega dt by device period
  std::vector<AngleFrame> frames;
  std::map<std::uint64_t, bus::DeviceTruth> truth_frames;  // the emulator's, by device_time_ns
  std::uint64_t angle_frames_without_truth = 0;            // after the first truth frame

  explicit Loop(const RotationProfile& rot) {
    ecfg.model.device = paper_device(0.10, 10);
    ecfg.model.device.set_Q(1e4);
    ecfg.model.rotation = rot;
    ecfg.emulator.noise_m = 1e-9;
    rcfg.nominal = paper_device();
    rcfg.noise_m = 1e-9;
    rcfg.sample_deadline_s = 2.0;
    rcfg.control_rate_Hz = ecfg.emulator.control_rate_Hz;
    emu = std::make_unique<emu::Emulator>(ecfg);
    run = std::make_unique<Runner>(rcfg, codec, mb.node(0));
    truth_rad.reserve(40000);
    ideal_rad.reserve(40000);
    emu->start(wall);
    record_truth();
    forward();
  }
  void record_truth() {
    while (ideal_rad.size() <= emu->periods()) {
      ideal_rad.push_back(emu->ideal_angle_rad());
      if (emu->periods() >= emu->truth_delay_periods()) truth_rad.push_back(emu->true_pattern_angle_rad());
    }
  }
  void forward() {
    bus::CanFrame f;
    while (emu->pop_output(wall, f)) mb.node(1).send(f);
  }
  // What a third node sees: the runner's angle frames and the emulator's truth frames.
  void listen() {
    bus::CanFrame f;
    bus::AngleOutput a;
    bus::DeviceTruth t;
    while (mb.node(2).receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok) {
      if (codec.kind(f) == bus::FrameKind::Angle && codec.decode(f, a) == bus::CodecStatus::Ok)
        frames.push_back({1e-9 * static_cast<double>(a.device_time_ns), a.phi_rad, a.device_time_ns});
      else if (codec.kind(f) == bus::FrameKind::Truth && codec.decode(f, t) == bus::CodecStatus::Ok)
        truth_frames[t.device_time_ns] = t;
    }
  }
  void step(int n = 1) {
    for (int i = 0; i < n; ++i) {
      run->cycle(wall);
      bus::CanFrame f;
      while (mb.node(1).receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok) emu->on_frame(f, wall);
      emu->poll(wall);
      record_truth();
      forward();
      listen();
      wall += 1e-5;
    }
  }
  bool run_until(bus::RunState s, int max_periods) {
    for (int i = 0; i < max_periods && run->state() != s; ++i) step();
    return run->state() == s;
  }
  std::size_t period(double t_s) const {
    return static_cast<std::size_t>(std::llround(t_s * ecfg.emulator.control_rate_Hz));
  }
};

struct AngleRun {
  std::size_t frames_after_10ms = 0;
  double max_err_deg = 0, max_err_at_ms = 0;  // |phi - truth| over those frames
  double truth0_deg = 0;                       // the truth at the release (0 mod 180)
  double device_drag_deg = 0;  // the device's angle - (-int Omega dt) at the perturbation
  double end_ms = 0, end_ideal_deg = 0, end_err_deg = 0;  // the last frame against -int Omega dt
  std::size_t with_truth_frame = 0;   // of those frames, with a DeviceTruth at the same time ...
  double truth_frame_vs_truth_deg = 0;  // ... which carries the truth (float32 on the wire)
  double wall_s = 0;
};

// Calibrate, trim, operate for operate_s with the 1 % added at half time; the angle
// frames against the truth.  Wall time is printed: lockstep at 200 kHz is the cost.
AngleRun run_angle_case(const RotationProfile& rot, double operate_s = 0.1) {
  const auto t_start = std::chrono::steady_clock::now();
  AngleRun r;
  Loop L(rot);
  L.step(10);
  L.run->command(bus::CommandCode::StartCalibration);
  EXPECT_TRUE(L.run_until(bus::RunState::Operate, 60000)) << to_string(L.run->fault());
  for (int i = 0; i < 4000 && L.run->results().operate_start_device_s < 0; ++i) L.step();
  const double t0 = L.run->results().operate_start_device_s;
  EXPECT_GT(t0, 0);
  if (!(t0 > 0)) return r;
  const int half = static_cast<int>(std::lround(0.5 * operate_s * L.ecfg.emulator.control_rate_Hz));
  L.step(half);
  EXPECT_TRUE(L.emu->add_perturbation(0.01, deg2rad(30)));
  const std::size_t kp = L.emu->periods();
  L.step(half);
  EXPECT_EQ(L.run->state(), bus::RunState::Operate) << to_string(L.run->fault());
  L.step(static_cast<int>(L.emu->truth_delay_periods()) + 1);  // the truth of the last frame
  // Both angles count from x, where the pattern is released (the runner's phi from 0, the
  // truth from its principal value, which it restarted at rest): the truth's branch at
  // the release is the only offset.  (The truth there is not exactly 0: its one-period
  // window straddles the release of a pattern that turns.)
  const std::size_t k0 = L.period(t0);
  const double ideal0 = L.ideal_rad.at(k0);
  r.truth0_deg = rad2deg(L.truth_rad.at(k0));
  const double truth0 = kPi * std::round(L.truth_rad.at(k0) / kPi);
  r.device_drag_deg = rad2deg((L.truth_rad.at(kp) - truth0) - (L.ideal_rad.at(kp) - ideal0));
  for (const AngleFrame& a : L.frames) {
    if (a.t_s - t0 < 10e-3 || a.t_s > static_cast<double>(L.truth_rad.size() - 1) / L.ecfg.emulator.control_rate_Hz)
      continue;
    ++r.frames_after_10ms;
    const double truth = L.truth_rad.at(L.period(a.t_s));
    const double err = std::abs(a.phi_rad - (truth - truth0));
    if (const auto it = L.truth_frames.find(a.device_time_ns); it != L.truth_frames.end()) {
      ++r.with_truth_frame;
      r.truth_frame_vs_truth_deg = std::max(r.truth_frame_vs_truth_deg, rad2deg(std::abs(it->second.theta_true_rad - truth)));
    }
    if (err > r.max_err_deg * kPi / 180) {
      r.max_err_deg = rad2deg(err);
      r.max_err_at_ms = 1e3 * (a.t_s - t0);
    }
  }
  if (!L.frames.empty()) {
    const AngleFrame& last = L.frames.back();
    const double ideal = L.ideal_rad.at(L.period(last.t_s)) - ideal0;
    r.end_ms = 1e3 * (last.t_s - t0);
    r.end_ideal_deg = rad2deg(ideal);
    r.end_err_deg = rad2deg(last.phi_rad - ideal);
  }
  r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  std::printf("%zu angle frames after 10 ms of OPERATE: max |phi - truth| = %.4f deg (at %.1f ms); the device's "
              "own angle - (-int Omega dt) at the perturbation: %.4f deg; the last frame at %.1f ms: "
              "-int Omega dt = %.3f deg, phi - that = %.4f deg (%.3f %%); %zu with a DeviceTruth frame; %.2f s wall\n",
              r.frames_after_10ms, r.max_err_deg, r.max_err_at_ms, r.device_drag_deg, r.end_ms, r.end_ideal_deg,
              r.end_err_deg, 100 * r.end_err_deg / r.end_ideal_deg, r.with_truth_frame, r.wall_s);
  return r;
}

}  // namespace

// The realistic profile: the wobble of the angle frames (estimator noise read out sample
// by sample) and the drag of the pattern by the quadrature loop's late skew force are
// what this catches.
TEST(OperateAngle, EveryFrameFollowsTheDeviceUnderARealisticRateAndThePerturbation) {
  const AngleRun r = run_angle_case(RotationProfile::realistic());
  EXPECT_NEAR(r.truth0_deg, 0.0, 0.5) << "the truth restarts from the principal value at rest";
  EXPECT_GE(r.frames_after_10ms, 85u);
  EXPECT_EQ(r.with_truth_frame, r.frames_after_10ms) << "angle and truth frames share device times";
  EXPECT_LT(r.truth_frame_vs_truth_deg, 1e-4);
  EXPECT_LT(r.max_err_deg, 0.2);
  EXPECT_LT(std::abs(r.device_drag_deg), 0.5);  // -44 deg by then
  // After the 1 % the integral cancels the split's quadrature as the pattern turns; what
  // is left drags about 1 % (no re-trim in the sample mode).
  EXPECT_LT(std::abs(r.end_err_deg), 0.02 * std::abs(r.end_ideal_deg));
}

// The configuration file's 300 rad/s: the pattern turns -1700 deg in 100 ms.  The drag
// at the perturbation is the plates' stiffening at the pattern's amplitude
// (a mismatch with a period of 90 deg that no trim takes out, retrim.hpp), turning it as
// Omega times its square: 0.18 deg at 0.1 um, 0.32 at 0.12 um, 0.79 at 0.15 um (the
// default).  The late skew force this test was written for dragged it by -44 deg.
TEST(OperateAngle, EveryFrameFollowsTheDeviceAt300RadPerS) {
  const AngleRun r = run_angle_case(RotationProfile::constant(300.0));
  EXPECT_GE(r.frames_after_10ms, 85u);
  EXPECT_LT(r.max_err_deg, 0.2);
  EXPECT_LT(std::abs(r.device_drag_deg), 1.2);
  EXPECT_LT(std::abs(r.end_err_deg), 0.005 * std::abs(r.end_ideal_deg));
}
