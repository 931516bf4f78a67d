// Front-end mode end to end, in process: FrontEndRunner (node 0) against FrontEndEmulator,
// the board on the bus (node 1), over the memory bus in lockstep, with a third node (2) for
// the emulator's commands.  The paper's device (h/kn = 10 %, alpha = 10 deg, Q = 1e4,
// 1 nm of read-out noise) under 1000 deg/s plus a 10 Hz, 200 deg/s sine: calibrate -> trim
// -> operate; Fig. 11's 1 % perturbation at 30 deg half a second into OPERATE, the angle
// against -int Omega dt and every AngleRate against the board's true pattern angle; and a
// slow drift of the mismatch (1 % of k_n over 10 s) taken out by the re-trim.
// The re-trim runs at frontend.retrim_rate_Hz = 50 here (the default 10 leaves 0.2-0.4 %
// of the angle after the perturbation, docs/results.md); the bus budget counts it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "gyro/bus/memory_bus.hpp"
#include "gyro/bus/message_channel.hpp"
#include "gyro/emulator/frontend_emulator.hpp"
#include "gyro/runner/frontend_runner.hpp"

using namespace gyro;
using bus::RunState;

namespace {

struct E2e {
  bus::MemoryBus mb{3};
  emu::EmulatorConfig ecfg;
  RunnerConfig rcfg;
  std::unique_ptr<bus::FrameCodec> codec;
  std::unique_ptr<emu::FrontEndEmulator> emu;
  std::unique_ptr<bus::FrameIsoTpChannel> records;
  std::unique_ptr<FrontEndRunner> run;
  double wall = 0;
  // The runner's phi after its cycle, and the board's truth and -int Omega dt at the
  // instant phi refers to (AngleRate's age before the telemetry's tick end: the board's
  // per-sample truth history holds it).  have_phi: both known this step.
  double phi_rad = 0, truth_rad = 0, ideal_rad = 0;
  bool have_phi = false;
  static constexpr double kWallStep = 1e-4;

  E2e() {
    ecfg.model.device = paper_device(0.10, 10);
    ecfg.model.device.set_Q(1e4);
    ecfg.model.rotation = RotationProfile::realistic();
    ecfg.emulator.frontend = true;
    ecfg.emulator.noise_m = 1e-9;
    ecfg.emulator.truth_every = 20;  // 100 Hz, as the bus budget counts it
    ecfg.frontend.retrim_rate_Hz = 50;
    rcfg.nominal = paper_device();
    rcfg.frontend = ecfg.frontend;
    codec = std::make_unique<bus::FrameCodec>(ecfg.bus);
    emu = std::make_unique<emu::FrontEndEmulator>(ecfg);
    emu->board().enable_truth_history(20000);  // 0.1 s at 200 kHz
    bus::IsoTpConfig iso;
    iso.tx_id = ecfg.bus.ids.isotp_fc;
    iso.rx_id = ecfg.bus.ids.isotp_data;
    iso.st_min_s = rcfg.frontend.st_min_us * 1e-6;
    iso.max_message = rcfg.frontend.block_bytes + bus::kBlockOverheadBytes;
    records = std::make_unique<bus::FrameIsoTpChannel>(mb.node(0), iso, false);
    run = std::make_unique<FrontEndRunner>(rcfg, *codec, mb.node(0), *records);
    emu->start(wall);
    forward();
  }
  void forward() {
    bus::CanFrame f;
    while (emu->pop_output(wall, f)) mb.node(1).send(f);
  }
  // One cycle of the runner, then the emulator takes what it sent (and, in lockstep,
  // moves on when that was the answer to its newest telemetry).
  void step() {
    run->cycle(wall);
    const RunnerResults& r = run->results();
    have_phi = false;
    if (run->state() == RunState::Operate && r.operate_start_device_s >= 0 && r.phi_device_s >= 0) {
      phi_rad = r.phi_rad;
      truth_rad = emu->board().true_pattern_angle_at_rad(r.phi_device_s);
      ideal_rad = emu->board().ideal_angle_at_rad(r.phi_device_s);
      have_phi = std::isfinite(truth_rad);
    }
    bus::CanFrame f;
    while (mb.node(1).receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok) emu->on_frame(f, wall);
    wall += kWallStep;
    emu->poll(wall);
    forward();
    while (mb.node(2).receive(f, std::chrono::nanoseconds(0)) == bus::IoStatus::Ok) {
    }
  }
  bool run_until(RunState s, long max_steps) {
    for (long i = 0; i < max_steps && run->state() != s && run->state() != RunState::Fault; ++i) step();
    return run->state() == s;
  }
  void command(bus::CommandCode c, double a0 = 0, double a1 = 0) {
    bus::Command cmd;
    cmd.code = c;
    cmd.arg = {a0, a1, 0};
    bus::CanFrame f;
    ASSERT_EQ(codec->encode(cmd, f), bus::CodecStatus::Ok);
    mb.node(2).send(f);  // the runner sees it too (and counts it as the emulator's)
  }
  std::uint64_t ticks() const { return emu->periods(); }
};

// Calibrate and trim, then `seconds` of OPERATE from phi's reference, calling
// `each(ticks since the reference, e2e)` after every tick.
template <class Each>
void operate(E2e& e, double seconds, Each&& each) {
  e.run->command(bus::CommandCode::StartCalibration);
  ASSERT_TRUE(e.run_until(RunState::Operate, 400000)) << e.run->results().fault_reason;
  for (long i = 0; i < 20000 && e.run->results().operate_start_device_s < 0; ++i) e.step();
  ASSERT_GE(e.run->results().operate_start_device_s, 0);
  const std::uint64_t t0 = e.ticks();
  const auto n = static_cast<std::uint64_t>(std::llround(seconds * e.rcfg.frontend.loop_rate_Hz));
  while (e.ticks() - t0 < n && e.run->state() == RunState::Operate) {
    const std::uint64_t before = e.ticks();
    e.step();
    if (e.ticks() != before) each(e.ticks() - t0, e);
  }
}

}  // namespace

TEST(FrontEndE2e, PaperDeviceUnderFastRotationWithTheOnePercentPerturbation) {
  E2e e;
  double ideal0 = 0, truth0 = 0, phi_end = 0, ideal_end = 0, max_dev = 0, sum = 0, sum2 = 0;
  long n = 0;
  bool first = true;
  operate(e, 1.0, [&](std::uint64_t k, E2e& x) {
    if (k == 1000) x.command(bus::CommandCode::AddPerturbation, 0.01, deg2rad(30));
    if (!x.have_phi) return;
    const double phi = x.phi_rad;  // at its instant, with the truth there
    if (first) {  // phi's reference (a tick or so before): the truth and ideal there
      ideal0 = x.ideal_rad - phi;
      truth0 = x.truth_rad - phi;
      first = false;
    }
    if (k >= 20) {  // after 10 ms
      const double d = rad2deg(phi - (x.truth_rad - truth0));
      max_dev = std::max(max_dev, std::abs(d));
      sum += d;
      sum2 += d * d;
      ++n;
    }
    phi_end = phi;
    ideal_end = x.ideal_rad - ideal0;
  });
  ASSERT_EQ(e.run->state(), RunState::Operate) << e.run->results().fault_reason;
  const auto& r = e.run->results();
  const double err_pct = 100 * (phi_end - ideal_end) / ideal_end;
  const double mean = sum / n, sd = std::sqrt(std::max(0.0, sum2 / n - mean * mean));
  std::printf("identified h/kn %.4f %% alpha %.4f deg kn %.5f N/m; verified residual %.4f %%; %llu re-trims\n",
              100 * r.id.h_rel(), rad2deg(r.id.alpha_rad), r.id.kn_N_per_m, 100 * r.verify.h_rel(),
              static_cast<unsigned long long>(e.run->frontend().retrims));
  std::printf("after 1 s of OPERATE: phi %.3f deg, -int Omega dt %.3f deg, error %.3f deg (%.4f %% of the angle)\n",
              rad2deg(phi_end), rad2deg(ideal_end), rad2deg(phi_end - ideal_end), err_pct);
  std::printf("AngleRate vs the true pattern angle after 10 ms: max %.3f deg, mean %.3f, sd %.3f deg\n", max_dev, mean,
              sd);
  EXPECT_NEAR(100 * r.id.h_rel(), 10.0, 0.05);
  EXPECT_NEAR(rad2deg(r.id.alpha_rad), 10.0, 0.05);
  EXPECT_TRUE(r.verified);
  EXPECT_GT(e.run->frontend().retrims, 0u);
  // The targets, 0.1 % and 0.2 deg (measured 0.024 % and 0.113 deg, sd 0.033 deg,
  // with phi stamped at its telemetry's instant and compared with the truth there).
  EXPECT_LT(std::abs(err_pct), 0.1);
  EXPECT_LT(max_dev, 0.2);
  EXPECT_LT(sd, 0.06);
}

TEST(FrontEndE2e, ASlowDriftIsTakenOutByTheRetrim) {
  // h grows by 1 % of k_n over 10 s at 30 deg (a temperature drift, say): in steps of
  // 5e-6 k_n every 5 ms through the board's in-run perturbation.
  E2e e;
  constexpr double kSeconds = 10.0, kDrift = 0.01, kStepTicks = 10;
  const double G = 0.5 * feedback_force_map(e.ecfg.model.device.el, DriveVoltages{4.18, 0, 0, 0, 0, 0}).trace();
  double sum_end = 0, sum_start = 0;
  long n_end = 0, n_start = 0;
  operate(e, kSeconds, [&](std::uint64_t k, E2e& x) {
    if (k % static_cast<std::uint64_t>(kStepTicks) == 0)
      x.emu->board().add_perturbation(kDrift * kStepTicks / (kSeconds * x.rcfg.frontend.loop_rate_Hz), deg2rad(30));
    const double u = x.run->frontend().u_Q_V_per_m;
    if (k >= 1000 && k < 3000) sum_start += u * u, ++n_start;                 // 0.5 .. 1.5 s
    if (k >= static_cast<std::uint64_t>(kSeconds * 2000) - 2000) sum_end += u * u, ++n_end;  // the last second
  });
  ASSERT_EQ(e.run->state(), RunState::Operate) << e.run->results().fault_reason;
  const double rms_start = std::sqrt(sum_start / n_start), rms_end = std::sqrt(sum_end / n_end);
  // Without the re-trim the loop would hold the whole drift: u_Q G_perp = -h sin 2(theta - alpha),
  // rms h / (sqrt 2 G) at the end.
  const double open = kDrift * e.ecfg.model.device.kn_N_per_m / (std::sqrt(2.0) * G);
  const auto& f = e.run->frontend();
  std::printf("drift 1 %% over 10 s: rms u_Q %.4g V/m at 0.5-1.5 s, %.4g V/m in the last second; %.4g V/m without "
              "the re-trim; %llu re-trims moved h %.5f N/m (drift %.5f N/m)\n",
              rms_start, rms_end, open, static_cast<unsigned long long>(f.retrims),
              std::hypot(f.retrim_c_N_per_m, f.retrim_s_N_per_m), kDrift * e.ecfg.model.device.kn_N_per_m);
  EXPECT_LT(rms_end, 0.2 * open);
  EXPECT_NEAR(std::hypot(f.retrim_c_N_per_m, f.retrim_s_N_per_m), kDrift * e.ecfg.model.device.kn_N_per_m,
              0.3 * kDrift * e.ecfg.model.device.kn_N_per_m);
}
