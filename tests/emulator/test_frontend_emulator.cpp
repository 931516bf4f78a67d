// plant_emulator/emulator/src/frontend_emulator.cpp: the front-end board on the bus
// (docs/frontend.md §4-§7) against a fake runner in process: lockstep and realtime
// telemetry, re-sends, FeCommands and DcVoltages with refusals, the deadline, the record
// transfer over ISO-TP (identified afterwards), segment faults recovered by
// RequestBlocks, DeviceTruth, the Command frames.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "frontend_harness.hpp"
#include "gyro/identification/identification.hpp"

using namespace gyro;
using namespace gyro::emu;
using namespace gyro::emu::test;
using bus::FeCommandCode;

TEST(FrontEndLockstep, StartSendsTickZeroAndEachAnswerAdvancesOneTick) {
  FeHarness h(fe_config());
  h.emu.start(0);
  auto t = h.take();
  ASSERT_EQ(t.size(), 1u);
  EXPECT_EQ(t[0].seq, 0);
  EXPECT_EQ(t[0].device_time_ns, 0u);
  EXPECT_EQ(t[0].mode, bus::FeMode::Safe);
  h.answer(0);
  t = h.take();
  ASSERT_EQ(t.size(), 1u);
  EXPECT_EQ(t[0].seq, 1);
  EXPECT_EQ(t[0].device_time_ns, 500000u);  // one 2 kHz tick
  h.answer(0);  // stale: the device does not move
  EXPECT_TRUE(h.take().empty());
  EXPECT_EQ(h.emu.stats().stale_answers, 1u);
  EXPECT_EQ(h.emu.periods(), 1u);
  // No answer: the newest telemetry again every resend_s.
  h.wall = 0.05;
  h.emu.poll(h.wall);
  EXPECT_TRUE(h.take().empty());
  h.wall = 0.1;
  h.emu.poll(h.wall);
  t = h.take();
  ASSERT_EQ(t.size(), 1u);
  EXPECT_EQ(t[0].seq, 1);
  EXPECT_EQ(h.emu.stats().resends, 1u);
  h.answer(1);
  EXPECT_EQ(h.take().at(0).seq, 2);
}

TEST(FrontEndRealtime, TicksOnTheCallersClockAndCountsLateAnswers) {
  EmulatorConfig c = fe_config();
  c.emulator.mode = Mode::Realtime;
  FeHarness h(c);
  EXPECT_DOUBLE_EQ(h.emu.period_wall_s(), 0.5e-3);
  h.emu.start(0);
  for (int i = 1; i <= 5; ++i) h.emu.tick(i * 0.5e-3);
  h.wall = 1;
  auto t = h.take();
  ASSERT_EQ(t.size(), 6u);
  EXPECT_EQ(t.back().seq, 5);
  EXPECT_EQ(t.back().device_time_ns, 2500000u);
  h.answer(5);
  h.answer(3);  // late, still a heartbeat
  h.answer(9);  // ahead: not ours
  EXPECT_EQ(h.emu.stats().answers_accepted, 2u);
  EXPECT_EQ(h.emu.stats().late_answers, 1u);
  EXPECT_EQ(h.emu.stats().max_answer_lag, 2u);
  EXPECT_EQ(h.emu.stats().stale_answers, 1u);
}

TEST(FrontEndCommands, SettingsReachTheBoardAndRefusalsShowForOneTick) {
  EmulatorConfig cfg = fe_config();
  cfg.emulator.noise_m = 1e-9;  // at exactly 0 the energy loop has no direction to drive
  FeHarness h(cfg);
  h.emu.start(0);
  h.take();
  h.dc(bias(3));
  h.fe(FeCommandCode::SetPll, 0, 9500, 200);
  h.fe(FeCommandCode::SetEnergyLoop, 0, 1e-7, 1e6, 3e8);
  h.fe(FeCommandCode::SetQuadLoop, 1, 0, 5e5, 1e8);
  h.fe(FeCommandCode::SetMode, 2);
  EXPECT_EQ(h.emu.stats().fe_commands_applied, 4u);
  EXPECT_EQ(h.emu.stats().dc_applied, 1u);
  EXPECT_EQ(h.emu.board().dc_voltages(), bias(3));
  EXPECT_EQ(h.emu.board().demodulator().centre_Hz(), 9500);
  h.run(3);
  EXPECT_EQ(h.telemetry.back().mode, bus::FeMode::Run);
  EXPECT_FALSE(h.telemetry.back().status & bus::kFeCommandRefused);
  EXPECT_NE(h.telemetry.back().u_E_V, 0.0);  // the energy loop drives the mass at rest
  // Refused: a mode beyond Run, a gain < 0, a DC voltage beyond the emulator's limit
  // (20 V), and a command whose argument is not finite (the codec's NonFinite).
  h.fe(FeCommandCode::SetMode, 3);
  h.fe(FeCommandCode::SetEnergyLoop, 0, 1e-7, -1, 0);
  h.dc(bias(25));
  bus::FeCommand c;
  c.code = FeCommandCode::SetPll;
  bus::CanFrame f;
  ASSERT_EQ(h.codec.encode(c, f), bus::CodecStatus::Ok);
  const float nan = std::nanf("");
  std::memcpy(&f.data[4], &nan, 4);
  bus::seal(f);
  h.send(f);
  EXPECT_EQ(h.emu.stats().fe_commands_refused, 3u);
  EXPECT_EQ(h.emu.stats().dc_refused, 1u);
  EXPECT_EQ(h.emu.board().dc_voltages(), bias(3));
  h.run(1);
  EXPECT_TRUE(h.telemetry.back().status & bus::kFeCommandRefused);
  EXPECT_EQ(h.telemetry.back().mode, bus::FeMode::Run);
  h.run(1);
  EXPECT_FALSE(h.telemetry.back().status & bus::kFeCommandRefused);
}

TEST(FrontEndDeadline, SilenceFromTheRunnerPutsTheElectrodesAtZeroVolts) {
  FeHarness h(fe_config());
  h.emu.start(0);
  h.dc(bias(3));
  h.fe(FeCommandCode::SetMode, 1);
  h.run(2);
  EXPECT_EQ(h.emu.board().applied_voltages().Vx[0], 3.0);
  h.wall += 0.6;  // > deadline_s = 0.5 without a runner frame
  h.emu.poll(h.wall);
  auto t = h.take();
  ASSERT_FALSE(t.empty());  // told at once
  EXPECT_TRUE(t.back().status & bus::kFeDeadline);
  EXPECT_TRUE(h.emu.deadline_tripped());
  h.run(1);  // the answer is a runner frame: recovered
  EXPECT_FALSE(h.emu.deadline_tripped());
  EXPECT_EQ(h.emu.stats().deadline_trips, 1u);
  EXPECT_EQ(h.emu.stats().deadline_recoveries, 1u);
  EXPECT_FALSE(h.telemetry.back().status & bus::kFeDeadline);

  // Realtime: deadline_s of ticks.
  EmulatorConfig c = fe_config();
  c.emulator.mode = Mode::Realtime;
  c.emulator.deadline_s = 5e-3;  // 10 ticks
  FeHarness r(c);
  r.emu.start(0);
  r.dc(bias(3));
  r.fe(FeCommandCode::SetMode, 1);
  for (int i = 1; i <= 9; ++i) r.emu.tick(i * 0.5e-3);
  EXPECT_FALSE(r.emu.deadline_tripped());
  r.emu.tick(5e-3);
  EXPECT_TRUE(r.emu.deadline_tripped());
  r.emu.tick(5.5e-3);
  EXPECT_EQ(r.emu.board().applied_voltages().Vx[0], 0.0);
}

namespace {
// Lockstep until the record is complete at the fake runner (or `max` answers).
void receive_record(FeHarness& h, std::uint8_t id, int max) {
  h.assembler.start(id, h.wall);
  for (int i = 0; i < max && !h.assembler.complete() && !h.assembler.failed(); ++i) {
    h.run(1, 2e-4);
    std::uint16_t first = 0, count = 0;
    while (h.assembler.next_request(h.wall, first, count)) h.fe(FeCommandCode::RequestBlocks, id, first, count);
  }
}
}  // namespace

// The paper's device, 10 % at 10 deg, under 300 rad/s, at 0 V as in the sample mode: the
// capture's record goes over ISO-TP in 2048-byte blocks, the telemetry thins to one in 10
// ticks meanwhile, the board returns to Hold, and the record identifies the device.
TEST(FrontEndRecord, CaptureIsTransferredAndIdentifies) {
  EmulatorConfig c = fe_config(0.10, 10);
  c.model.device.set_Q(1e4);
  c.model.rotation = RotationProfile::constant(300);
  c.emulator.noise_m = 1e-9;
  FeHarness h(c);
  h.emu.start(0);
  h.fe(FeCommandCode::SetMode, 1);
  const auto& el = c.model.device.el;
  const double k = c.model.device.kn_N_per_m, x0 = 1e-7, d = el.d_m;
  const double v = std::sqrt(k * x0 * (d - x0) * (d - x0) / (el.eps0_F_per_m * el.t_m * el.g_m));  // x1, x2 hold x0
  h.fe(FeCommandCode::SetCaptureTiming, 0, 0.5e-3, 3e-3, 0.5e-3);
  h.fe(FeCommandCode::StartCapture, 5, v, 0, 20e-3);
  receive_record(h, 5, 400);
  ASSERT_TRUE(h.assembler.complete()) << h.assembler.failure_reason();
  EXPECT_EQ(h.assembler.block_count(), 17u);  // the header, then 4000 samples of 8 bytes in 2048
  EXPECT_EQ(h.emu.stats().records, 1u);
  EXPECT_EQ(h.emu.stats().blocks_sent, 17u);
  EXPECT_EQ(h.emu.stats().blocks_resent, 0u);
  EXPECT_EQ(h.assembler.header().n_samples, 4000u);
  EXPECT_EQ(h.assembler.header().release_ns, 4000000u);
  // Telemetry: one a tick before, one in ten while the blocks went out.
  bool thinned = false;
  for (std::size_t i = 1; i < h.telemetry.size(); ++i)
    thinned = thinned || static_cast<std::uint16_t>(h.telemetry[i].seq - h.telemetry[i - 1].seq) == 10;
  EXPECT_TRUE(thinned);
  h.run(2);
  EXPECT_EQ(h.telemetry.back().mode, bus::FeMode::Hold);
  EXPECT_EQ(h.telemetry.back().capture, bus::CapturePhase::Idle);
  EXPECT_EQ(static_cast<std::uint16_t>(h.telemetry.back().seq - h.telemetry[h.telemetry.size() - 2].seq), 1);
  Record r;
  r.fs_Hz = h.assembler.header().fs_Hz;
  r.x_m = h.assembler.x_m();
  r.y_m = h.assembler.y_m();
  PreciseOptions opt;
  opt.estimate_rate = true;
  const Identified id = identify_precise(r, c.model.device.m_kg, k, opt);
  std::printf("over the bus: %zu telemetry frames, %d segments; identified h/kn %.4f %% alpha %.4f deg\n",
              h.telemetry.size(), h.segments, 100 * id.h_N_per_m / c.model.device.kn_N_per_m, rad2deg(id.alpha_rad));
  EXPECT_NEAR(100 * id.h_N_per_m / c.model.device.kn_N_per_m, 10.0, 0.05);
  EXPECT_NEAR(rad2deg(id.alpha_rad), 10.0, 0.05);
}

// Segments dropped, reordered, duplicated and corrupted (0.3 % of the segments each: a
// block of 33 segments breaks one time in three): blocks break, the fake runner asks for
// them with RequestBlocks, and the record still arrives whole.
TEST(FrontEndRecord, SegmentFaultsAreRecoveredByRequestBlocks) {
  EmulatorConfig c = fe_config();
  FeHarness h(c);
  h.emu.start(0);
  h.dc(bias(3));
  h.fe(FeCommandCode::SetMode, 1);
  h.command(bus::CommandCode::InjectFault, 6, 0.003);
  h.command(bus::CommandCode::InjectFault, 7, 0.003);
  h.command(bus::CommandCode::InjectFault, 8, 0.003);
  h.command(bus::CommandCode::InjectFault, 9, 0.003);
  EXPECT_EQ(h.emu.stats().faults.commands, 4u);
  h.fe(FeCommandCode::SetCaptureTiming, 0, 0.5e-3, 0.5e-3, 0);
  h.fe(FeCommandCode::StartCapture, 9, 1.0, 0, 20e-3);
  receive_record(h, 9, 2000);
  ASSERT_TRUE(h.assembler.complete()) << h.assembler.failure_reason();
  const FaultStats& f = h.emu.stats().faults;
  std::printf("segments: %llu dropped, %llu reordered, %llu duplicated, %llu corrupted; %llu blocks re-sent, "
              "%d requests\n",
              (unsigned long long)f.segments_dropped, (unsigned long long)f.segments_reordered,
              (unsigned long long)f.segments_duplicated, (unsigned long long)f.segments_corrupted,
              (unsigned long long)h.emu.stats().blocks_resent, h.assembler.requests_made());
  EXPECT_GT(f.segments_dropped + f.segments_reordered + f.segments_duplicated + f.segments_corrupted, 0u);
  EXPECT_GT(h.emu.stats().blocks_resent, 0u);
  EXPECT_TRUE(h.telemetry.back().status & bus::kFeFaultInjected);
  // The record is what the board recorded.
  const std::vector<float>& xy = h.emu.board().record_xy();
  ASSERT_EQ(h.assembler.x_m().size() * 2, xy.size());
  for (std::size_t k = 0; k < h.assembler.x_m().size(); ++k) ASSERT_EQ(h.assembler.x_m()[k], xy[2 * k]) << k;
  // A request for a record that is not there is refused.
  h.fe(FeCommandCode::RequestBlocks, 8, 0, 1);
  EXPECT_EQ(h.emu.stats().requests_refused, 1u);
}

TEST(FrontEndTruthAndCommands, TruthEveryNTicksRotationPerturbationStop) {
  EmulatorConfig c = fe_config();
  c.emulator.truth_every = 4;
  c.emulator.x0_m = 1e-7;
  FeHarness h(c);
  h.emu.start(0);
  h.command(bus::CommandCode::SetRotationProfile, 0, 100.0);
  h.run(8);
  ASSERT_EQ(h.truth.size(), 2u);
  // Sent with tick 8 (4 ms), about tick 7's end: the window centred there needs the
  // half period after it.
  EXPECT_EQ(h.truth[1].device_time_ns, 3500000u);
  EXPECT_NEAR(h.truth[1].ideal_rad, -0.35, 1e-6);
  EXPECT_NEAR(h.truth[1].Omega_rad_s, 100.0, 1e-9);
  EXPECT_NEAR(h.truth[1].a_m, 1e-7, 1e-9);
  EXPECT_NEAR(h.truth[1].theta_true_rad, -0.35, 1e-3);
  h.command(bus::CommandCode::AddPerturbation, 0, 0.01, deg2rad(30));
  EXPECT_NEAR(h.emu.board().plant().params().perturb_h_N_per_m, 0.01 * c.model.device.kn_N_per_m, 1e-9);
  h.command(bus::CommandCode::AddPerturbation, 0, 2.0, 0);  // not positive definite
  h.command(bus::CommandCode::InjectFault, 12);             // no such kind
  h.command(bus::CommandCode::Operate);                     // the runner's
  EXPECT_EQ(h.emu.stats().commands_rejected, 2u);
  EXPECT_EQ(h.emu.stats().commands_for_runner, 1u);
  EXPECT_FALSE(h.emu.stop_requested());
  h.command(bus::CommandCode::Stop);
  EXPECT_TRUE(h.emu.stop_requested());
}
