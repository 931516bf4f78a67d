// The real-time paths do not allocate in steady state (ros2_control's rule; README
// "Reliability"): the runner's cycle() in OPERATE and the emulator's lockstep period
// (on_frame -> advance -> queue -> pop_output), stepped together over an in-process bus.
// The front-end board's tick() (plant, read-out, PLL, loops, capture) and its settings.
// This binary replaces the global operator new to count every heap allocation made while
// the count is on.  (The identification in CALIBRATE allocates by design, off the loop,
// and is not counted.)
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "gyro/bus/memory_bus.hpp"
#include "gyro/bus/message_channel.hpp"
#include "gyro/bus/record_transfer.hpp"
#include "gyro/emulator/emulator.hpp"
#include "gyro/emulator/frontend_emulator.hpp"
#include "gyro/frontend/board.hpp"
#include "gyro/runner/runner.hpp"
#include "runner/frontend_script.hpp"

namespace {
std::atomic<bool> g_counting{false};
std::atomic<std::uint64_t> g_allocations{0};

void* counted_alloc(std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
}  // namespace

void* operator new(std::size_t n) { return counted_alloc(n); }
void* operator new[](std::size_t n) { return counted_alloc(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

using namespace gyro;

namespace {

struct CountAllocations {
  CountAllocations() {
    g_allocations = 0;
    g_counting = true;
  }
  ~CountAllocations() { g_counting = false; }
  std::uint64_t count() const { return g_allocations.load(); }
};

// The runner on node 0, the emulator behind node 1, one period per step (lockstep).
struct Loop {
  bus::MemoryBus mb{2};
  bus::FrameCodec codec;
  emu::EmulatorConfig ecfg;
  RunnerConfig rcfg;
  std::unique_ptr<emu::Emulator> emu;
  std::unique_ptr<Runner> run;
  double wall = 0;
  static constexpr double kWallStep = 1e-5;

  Loop() {
    ecfg.model.device = paper_device(0.10, 10);
    ecfg.model.device.set_Q(1e4);
    ecfg.model.rotation = RotationProfile::constant(300.0);
    ecfg.emulator.noise_m = 1e-9;
    rcfg.nominal = paper_device();
    rcfg.noise_m = 1e-9;
    rcfg.control_rate_Hz = ecfg.emulator.control_rate_Hz;
    emu = std::make_unique<emu::Emulator>(ecfg);
    run = std::make_unique<Runner>(rcfg, codec, mb.node(0));
    emu->start(wall);
    forward();
  }
  void forward() {
    bus::CanFrame f;
    while (emu->pop_output(wall, f)) mb.node(1).send(f);
  }
  void step(int n = 1) {
    for (int i = 0; i < n; ++i) {
      run->cycle(wall);
      bus::CanFrame f;
      while (mb.node(1).receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok) emu->on_frame(f, wall);
      emu->poll(wall);
      forward();
      wall += kWallStep;
    }
  }
  bool run_until(bus::RunState s, int max_periods) {
    for (int i = 0; i < max_periods && run->state() != s; ++i) step();
    return run->state() == s;
  }
};

}  // namespace

TEST(RealTime, TheCountingHookSeesAnAllocation) {
  // The check below must be able to fail: an allocation in the window is counted.
  CountAllocations c;
  auto* p = new std::vector<double>(100);
  delete p;
  EXPECT_GE(c.count(), 2u);
}

TEST(RealTime, OperateCycleAndEmulatorPeriodDoNotAllocate) {
  Loop l;
  l.step(10);
  l.run->command(bus::CommandCode::StartCalibration);
  ASSERT_TRUE(l.run_until(bus::RunState::Operate, 40000)) << to_string(l.run->fault());
  l.step(2000);  // past the quiet phase and the pattern's excitation into steady OPERATE
  const auto periods0 = l.run->counters().periods;
  const auto samples0 = l.run->counters().samples;
  std::uint64_t allocations = 0;
  {
    CountAllocations c;
    l.step(20000);  // 0.1 s of device time: status and angle frames included
    allocations = c.count();
  }
  EXPECT_EQ(l.run->state(), bus::RunState::Operate);
  EXPECT_EQ(l.run->counters().periods - periods0, 20000u);
  EXPECT_EQ(l.run->counters().samples - samples0, 20000u);
  EXPECT_EQ(allocations, 0u) << "heap allocations in 20000 OPERATE periods (runner + emulator)";
}

// Front-end mode: the runner's OPERATE ticks (telemetry in, angle and rate, the re-trim
// fit and its folds into the trim, AngleRate, DcVoltages and Status out) allocate nothing.
// Only the runner's cycle() is counted; the scripted front end is test code.
TEST(RealTime, FrontEndOperateTicksDoNotAllocate) {
  gyro::test::FeBench b;
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  ASSERT_TRUE(b.run_until(bus::RunState::Operate, 80000)) << b.run->results().fault_reason;
  b.fe->rate_rad_s = deg2rad(1000);
  b.fe->truth.perturb_h_N_per_m = 0.005 * b.truth.kn_N_per_m;  // something to re-trim
  b.step(100);
  std::uint64_t allocations = 0;
  const auto retrims0 = b.run->counters().retrims;
  for (int k = 0; k < 4000; ++k) {  // 2 s of ticks
    {
      CountAllocations c;
      b.run->cycle(b.wall);
      allocations += c.count();
    }
    b.fe->serve(b.wall);
    b.drain_third_node();  // its queue would grow (an allocation of the test's bus, not the runner's)
    b.wall += b.wall_step;
  }
  EXPECT_EQ(b.run->state(), bus::RunState::Operate);
  EXPECT_GT(b.run->counters().retrims, retrims0);
  EXPECT_EQ(allocations, 0u) << "heap allocations in 4000 front-end OPERATE ticks";
}

// The front-end board: ticks in Run with both loops, its settings, and a whole capture
// (settle .. record into the reserved record, record_consumed) allocate nothing.
TEST(RealTime, FrontEndBoardTickDoesNotAllocate) {
  fe::FrontEndBoardConfig c;
  c.device = paper_device(0.001, 30);
  c.device.set_Q(1e4);
  c.rotation = RotationProfile::constant(300);
  fe::FrontEndBoard b(c);
  ASSERT_TRUE(b.set_dc_voltages({3, 3, 3, 3, 3, 3, 3, 3}));
  ASSERT_TRUE(b.set_mode(fe::Mode::Run));
  b.tick();
  std::uint64_t allocations = 0;
  {
    CountAllocations n;
    b.set_pll(b.omega_eff_rad_s() / (2 * kPi), 200);
    b.set_energy_loop(1e-7, 3e6, 2e8);
    b.set_quad_loop(true, 1e6, 1e8);
    b.set_mode(fe::Mode::Run);
    for (int i = 0; i < 200; ++i) b.tick();
    b.set_mode(fe::Mode::Hold);
    b.set_dc_voltages({0, 0, 0, 0, 0, 0, 0, 0});
    b.set_capture_timing(0.5e-3, 1e-3, 0.5e-3);
    b.start_capture(1, 5, 0, 0.05);
    for (int i = 0; i < 200 && !b.record_ready(); ++i) b.tick();
    b.record_consumed();
    b.set_energy_loop(std::nan(""), 0, 0);  // refused
    b.tick();
    allocations = n.count();
  }
  EXPECT_EQ(b.stats().records, 1u);
  EXPECT_EQ(b.stats().refused, 1u);
  EXPECT_EQ(allocations, 0u) << "heap allocations in the front-end board's ticks and settings";
}

// The front end's record transfer in user space (FrameIsoTpChannel: IsoTpSender and
// IsoTpReceiver over a transport) allocates only at construction: a block encoded into a
// fixed buffer, sent, received and popped into another, with none counted.
TEST(RealTime, IsoTpChannelsDoNotAllocateAfterConstruction) {
  bus::MemoryBus mb{2};
  bus::IsoTpConfig fe_cfg, runner_cfg;
  fe_cfg.tx_id = runner_cfg.rx_id = 0x700;
  fe_cfg.rx_id = runner_cfg.tx_id = 0x701;
  bus::FrameIsoTpChannel fe(mb.node(0), fe_cfg), runner(mb.node(1), runner_cfg);
  std::vector<std::uint8_t> payload(2048, 0x5A), block(4096), got(65535);
  auto transfer = [&](double t0) {
    const std::size_t n = bus::encode_block_into(block, 3, 1, 17, payload);
    if (n == 0 || fe.send_message(std::span(block).first(n)) != bus::MsgStatus::Ok) return false;
    for (double t = t0; t < t0 + 1.0; t += 50e-6) {
      fe.poll(t);
      runner.poll(t);
      if (runner.receive_message_into(got) == n) return true;
    }
    return false;
  };
  ASSERT_TRUE(transfer(0.0));  // warms the memory bus's queues up
  std::uint64_t allocations = 0;
  {
    CountAllocations c;
    for (int i = 1; i <= 3; ++i) ASSERT_TRUE(transfer(i * 2.0));
    allocations = c.count();
  }
  EXPECT_EQ(allocations, 0u) << "heap allocations in three 2060-byte ISO-TP messages";
  EXPECT_EQ(runner.stats().messages_received, 4u);
}

// The front-end emulator's lockstep tick: the AngleRate decoded, the board's tick, the
// telemetry encoded and queued, DeviceTruth, popped: nothing allocated.
TEST(RealTime, FrontEndEmulatorTickDoesNotAllocate) {
  emu::EmulatorConfig c;
  c.model.device = paper_device(0.001, 30);
  c.emulator.frontend = true;
  c.emulator.x0_m = 1e-7;
  emu::FrontEndEmulator e(c);
  bus::FrameCodec codec(c.bus);
  double wall = 0;
  bus::CanFrame f;
  std::uint16_t newest = 0;
  auto drain = [&] {
    while (e.pop_output(wall, f)) {
      bus::FeTelemetry t;
      if (codec.decode(f, t) == bus::CodecStatus::Ok) newest = t.seq;
    }
  };
  auto answer = [&](std::uint8_t seq) {
    bus::AngleRate a;
    a.seq = seq;
    a.answers_seq = newest;
    codec.encode(a, f);
    e.on_frame(f, wall);
    wall += 1e-4;
    e.poll(wall);
    drain();
  };
  e.start(wall);
  drain();
  bus::DcVoltages dc;
  dc.V.fill(3.0);
  codec.encode(dc, f);
  e.on_frame(f, wall);
  for (int i = 0; i < 20; ++i) answer(static_cast<std::uint8_t>(i));
  std::uint64_t allocations = 0;
  {
    CountAllocations n;
    for (int i = 0; i < 400; ++i) answer(static_cast<std::uint8_t>(i));
    allocations = n.count();
  }
  EXPECT_EQ(e.periods(), 420u);
  EXPECT_GT(e.stats().truth_sent, 0u);
  EXPECT_EQ(allocations, 0u) << "heap allocations in 400 front-end emulator ticks";
}
