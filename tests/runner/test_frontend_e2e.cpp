// Front-end mode end to end, in process: FrontEndRunner (node 0) against FrontEndEmulator,
// the board on the bus (node 1), over the memory bus in lockstep, with a third node (2) for
// the emulator's commands.  The paper's device (h/kn = 10 %, alpha = 10 deg, Q = 1e4,
// 1 nm of read-out noise) under 1000 deg/s plus a 10 Hz, 200 deg/s sine: calibrate -> trim
// -> operate, Fig. 11's 1 % perturbation at 30 deg half a second into OPERATE, the angle
// against -int Omega dt and every AngleRate against the board's true pattern angle; and a
// slow drift of the mismatch taken out by the re-trim.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "gyro/bus/memory_bus.hpp"
#include "gyro/bus/message_channel.hpp"
#include "gyro/emulator/frontend_emulator.hpp"
#include "gyro/runner/frontend_runner.hpp"

using namespace gyro;
using bus::RunState;

namespace {

RotationProfile rotation() {
  RotationProfile r = RotationProfile::constant(deg2rad(1000));
  RotationTerm s;
  s.kind = RotationTerm::Kind::Sine;
  s.a = deg2rad(200);
  s.f = 10;
  r.add(s);
  return r;
}

struct E2e {
  bus::MemoryBus mb{3};
  emu::EmulatorConfig ecfg;
  RunnerConfig rcfg;
  std::unique_ptr<bus::FrameCodec> codec;
  std::unique_ptr<emu::FrontEndEmulator> emu;
  std::unique_ptr<bus::FrameIsoTpChannel> records;
  std::unique_ptr<FrontEndRunner> run;
  double wall = 0;
  static constexpr double kWallStep = 1e-4;

  explicit E2e(bool retrim = true) {
    ecfg.model.device = paper_device(0.10, 10);
    ecfg.model.device.set_Q(1e4);
    ecfg.model.rotation = rotation();
    ecfg.emulator.frontend = true;
    ecfg.emulator.noise_m = 1e-9;
    ecfg.emulator.truth_every = 20;  // 100 Hz, as the bus budget counts it
    if (const char* v = std::getenv("RRATE")) ecfg.frontend.retrim_rate_Hz = std::atof(v);
    if (const char* v = std::getenv("SEED")) ecfg.emulator.seed = std::atoi(v);
    rcfg.nominal = paper_device();
    if (const char* v = std::getenv("ZR")) rcfg.fe_loop_zero_ratio = std::atof(v);
    if (const char* v = std::getenv("FQ")) rcfg.fe_quad_crossover_Hz = std::atof(v);
    if (const char* v = std::getenv("RTAU")) rcfg.retrim_tau_s = std::atof(v);
    if (const char* v = std::getenv("RHOLD")) rcfg.retrim_hold_s = std::atof(v);
    rcfg.frontend = ecfg.frontend;
    rcfg.retrim = retrim;
    codec = std::make_unique<bus::FrameCodec>(ecfg.bus);
    emu = std::make_unique<emu::FrontEndEmulator>(ecfg);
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
  // One cycle of the runner, then the emulator takes what it sent (and answers).  The
  // board's truth is read before: at the time of the telemetry the runner just answered.
  double truth_rad = 0, ideal_rad = 0;
  void step() {
    run->cycle(wall);
    truth_rad = emu->board().true_pattern_angle_rad();
    ideal_rad = emu->board().ideal_angle_rad();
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
  // The board's tick count: one a telemetry in OPERATE.
  std::uint64_t ticks() const { return emu->periods(); }
};

// Calibrate and trim, then run `seconds` of OPERATE from the angle's reference, calling
// `each(tick_in_operate, e2e)` after every tick.
template <class Each>
void operate(E2e& e, double seconds, Each&& each) {
  e.run->command(bus::CommandCode::StartCalibration);
  const bool ok = e.run_until(RunState::Operate, 400000);
  {
    const auto& r = e.run->results();
    std::printf("states:");
    for (auto s : r.states) std::printf(" %s", std::string(bus::to_string(s)).c_str());
    std::printf("; identified h/kn %.4f %% alpha %.3f deg kn %.4f Q %.0f rate %.3f; trim V_DC %.3f k %.4f; verify h/kn %.4f %%\n",
                100 * r.id.h_rel(), rad2deg(r.id.alpha_rad), r.id.kn_N_per_m, r.id.Q, r.id.omega_rad_per_s,
                r.trim.v.V_DC, r.trim.k_tuned_N_per_m, 100 * r.verify.h_rel());
  }
  {
    const auto& r = e.run->results();
    double mx = 0, my = 0;
    for (std::size_t i = 0; i < r.record_x_m.size(); ++i) { mx = std::max(mx, std::abs(r.record_x_m[i])); my = std::max(my, std::abs(r.record_y_m[i])); }
    std::printf("record %zu samples at %.0f Hz, max |x| %.3g |y| %.3g; x[0..3] %.3g %.3g %.3g %.3g; capture %.4f V\n", r.record_x_m.size(), r.record_fs_Hz, mx, my,
                r.record_x_m.size() > 3 ? r.record_x_m[0] : 0., r.record_x_m.size() > 3 ? r.record_x_m[1] : 0., r.record_x_m.size() > 3 ? r.record_x_m[2] : 0., r.record_x_m.size() > 3 ? r.record_x_m[3] : 0., e.run->frontend().capture_V);
  }
  ASSERT_TRUE(ok) << e.run->results().fault_reason;
  // The reference: the first telemetry with half the operating amplitude.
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
    // The runner's angle of the telemetry it just answered, and the truth at that time.
    const double phi = x.run->results().phi_rad;
    if (first) {
      ideal0 = x.ideal_rad - phi;  // the reference was a tick or more before
      truth0 = x.truth_rad - phi;
      first = false;
    }
    static const long kp = std::getenv("PK") ? std::atol(std::getenv("PK")) : 1000;
    if (static_cast<long>(k) == kp) x.command(bus::CommandCode::AddPerturbation, 0.01, deg2rad(30));
    if (k >= 20) {  // after 10 ms
      const double d = rad2deg(phi - (x.truth_rad - truth0));
      max_dev = std::max(max_dev, std::abs(d));
      sum += d;
      sum2 += d * d;
      ++n;
    }
    phi_end = phi;
    ideal_end = x.ideal_rad - ideal0;
    if (k % 100 == 0 || (k > 1160 && k < 1200))
      std::printf("trim %.4f %.4f %.4f %.4f k %.4f w %.1f weff %.1f k %llu phi %.3f ideal %.3f err %.3f truth-dev %.3f a %.3g uQ %.3g status %04x retrims %llu c %.5f s %.5f\n",
                  x.run->frontend().trim_now.v.V_DC, x.run->frontend().trim_now.v.v_xx, x.run->frontend().trim_now.v.v_yy, x.run->frontend().trim_now.v.v_q, x.run->frontend().trim_now.k_tuned_N_per_m, x.emu->board().demodulator().omega_rad_s(), x.emu->board().omega_eff_rad_s(), static_cast<unsigned long long>(k), rad2deg(phi), rad2deg(ideal_end), rad2deg(phi - ideal_end),
                  rad2deg(phi - (x.truth_rad - truth0)), x.run->frontend().a_m, x.run->frontend().u_Q_V_per_m,
                  x.run->frontend().status, static_cast<unsigned long long>(x.run->frontend().retrims),
                  x.run->frontend().retrim_c_N_per_m, x.run->frontend().retrim_s_N_per_m);
  });
  ASSERT_EQ(e.run->state(), RunState::Operate) << e.run->results().fault_reason;
  const auto& r = e.run->results();
  const double err_pct = 100 * (phi_end - ideal_end) / ideal_end;
  const double mean = sum / n, sd = std::sqrt(std::max(0.0, sum2 / n - mean * mean));
  std::printf("identified h/kn %.4f %% alpha %.4f deg; verified residual %.4f %%; %llu re-trims\n",
              100 * r.id.h_rel(), rad2deg(r.id.alpha_rad), 100 * r.verify.h_rel(),
              static_cast<unsigned long long>(e.run->frontend().retrims));
  std::printf("after 1 s of OPERATE: phi %.3f deg, -int Omega dt %.3f deg, error %.3f deg (%.4f %% of the angle)\n",
              rad2deg(phi_end), rad2deg(ideal_end), rad2deg(phi_end - ideal_end), err_pct);
  std::printf("AngleRate vs the true pattern angle after 10 ms: max %.3f deg, mean %.3f, sd %.3f deg\n", max_dev, mean,
              sd);
  EXPECT_NEAR(100 * r.id.h_rel(), 10.0, 0.05);
  EXPECT_NEAR(rad2deg(r.id.alpha_rad), 10.0, 0.05);
  EXPECT_TRUE(r.verified);
  EXPECT_GT(e.run->frontend().retrims, 0u);
  EXPECT_LT(std::abs(err_pct), 0.1);
  EXPECT_LT(max_dev, 0.2);
}
