// rt/runner/src/frontend_runner.cpp (and its procedures): the front-end mode's protocol
// against a scripted front end on the memory bus (frontend_script.hpp): the FeCommands in
// order, one AngleRate per telemetry, the record transfer and its named failure, the
// deadline with safe output, the re-trim.
#include <gtest/gtest.h>

#include <cstdio>

#include "frontend_script.hpp"

using namespace gyro;
using namespace gyro::test;

namespace {
// The codes of the commands, in the order sent.
std::vector<FeCommandCode> codes(const std::vector<bus::FeCommand>& c) {
  std::vector<FeCommandCode> out;
  for (const auto& x : c) out.push_back(x.code);
  return out;
}
}  // namespace

TEST(FrontEndRunner, CalibrateTrimOperateSendsTheCommandsInOrder) {
  FeBench b;
  b.step(20);
  ASSERT_EQ(b.run->state(), RunState::Idle);
  ASSERT_FALSE(b.fe->commands.empty());
  EXPECT_EQ(b.fe->commands.front().code, FeCommandCode::SetMode);  // IDLE: Safe
  EXPECT_EQ(b.fe->commands.front().arg_u8, static_cast<std::uint8_t>(FeMode::Safe));
  b.fe->commands.clear();
  b.run->command(bus::CommandCode::StartCalibration);
  ASSERT_TRUE(b.run_until(RunState::Trim, 40000)) << to_string(b.run->fault()) << ": " << b.run->results().fault_reason;
  // CALIBRATE: Hold, the bias on every electrode, the timing, the capture.
  const std::vector<FeCommandCode> want_cal{FeCommandCode::SetMode, FeCommandCode::SetCaptureTiming,
                                            FeCommandCode::StartCapture};
  EXPECT_EQ(codes(b.fe->commands), want_cal);
  EXPECT_EQ(b.fe->commands[0].arg_u8, static_cast<std::uint8_t>(FeMode::Hold));
  ASSERT_GE(b.fe->dcs.size(), 1u);
  for (double v : b.fe->dcs[0].V) EXPECT_NEAR(v, b.cfg.calibrate_bias_V, 1e-6);
  const auto& start = b.fe->commands[2];
  EXPECT_EQ(start.arg_u8, 1);                        // record id 1
  EXPECT_GT(start.arg[0], 5.0);                      // volts: the pull of x1, x2 at 0 V DC
  EXPECT_EQ(start.arg[2], static_cast<float>(b.cfg.record_s));
  EXPECT_NEAR(b.fe->commands[1].arg[0], b.cfg.settle_s, 1e-9);
  const auto& id = b.run->results().id;
  std::printf("identified h/kn %.4f %% alpha %.4f deg kn %.5f N/m (truth %.5f)\n", 100 * id.h_rel(),
              rad2deg(id.alpha_rad), id.kn_N_per_m, b.truth.kn_N_per_m);
  EXPECT_NEAR(100 * id.h_rel(), 10.0, 0.02);
  EXPECT_NEAR(rad2deg(id.alpha_rad), 10.0, 0.02);
  EXPECT_NEAR(id.kn_N_per_m, b.truth.kn_N_per_m, 1e-3 * b.truth.kn_N_per_m);  // the bias given back
  // TRIM: the trim's DC voltages, then the verification capture (record 2).
  b.fe->commands.clear();
  ASSERT_TRUE(b.run_until(RunState::Operate, 40000)) << b.run->results().fault_reason;
  ASSERT_GE(b.fe->dcs.size(), 2u);
  const std::vector<FeCommandCode> want_trim{FeCommandCode::SetCaptureTiming, FeCommandCode::StartCapture};
  EXPECT_EQ(codes(b.fe->commands), want_trim);
  EXPECT_EQ(b.fe->commands[1].arg_u8, 2);
  EXPECT_TRUE(b.run->results().verified);
  EXPECT_LT(std::abs(b.run->results().verify.h_rel()), 5e-4);
  // OPERATE: the PLL at the tuned frequency, the loops, Run.
  b.fe->commands.clear();
  b.step(3);
  const std::vector<FeCommandCode> want_op{FeCommandCode::SetPll, FeCommandCode::SetEnergyLoop,
                                           FeCommandCode::SetQuadLoop, FeCommandCode::SetMode};
  EXPECT_EQ(codes(b.fe->commands), want_op);
  const auto& pll = b.fe->commands[0];
  const double f_tuned = std::sqrt(b.run->results().trim.k_tuned_N_per_m / b.cfg.nominal.m_kg) / (2 * kPi);
  EXPECT_NEAR(pll.arg[0], f_tuned, 0.01);
  EXPECT_NEAR(b.fe->commands[1].arg[0], b.cfg.operate_amplitude_m, 1e-12);
  EXPECT_EQ(b.fe->commands[2].arg_u8, 1);
  EXPECT_GT(b.fe->commands[2].arg[1], 0);
  EXPECT_EQ(b.fe->commands[3].arg_u8, static_cast<std::uint8_t>(FeMode::Run));
  const std::vector<RunState> want{RunState::Idle, RunState::Calibrate, RunState::Trim, RunState::Operate};
  EXPECT_EQ(b.run->results().states, want);
  EXPECT_EQ(b.run->counters().bad_frames, 0u);
}

TEST(FrontEndRunner, AnswersEveryTelemetryWithOneAngleRateAndTracksTheAngle) {
  FeBench b;
  b.cfg.retrim = false;
  b.build();
  b.step(10);
  b.run->command(bus::CommandCode::StartCalibration);
  ASSERT_TRUE(b.run_until(RunState::Operate, 80000)) << b.run->results().fault_reason;
  b.fe->rate_rad_s = deg2rad(1000);
  b.step(4000);  // 2 s of ticks at 2 kHz, one tick a step in OPERATE
  // One answer per telemetry frame, each answering its own, in every state.
  EXPECT_EQ(b.fe->answers.size(), b.fe->telemetry_sent - 1);  // the newest is not answered yet
  for (std::size_t k = 1; k < b.fe->answers.size(); ++k)
    EXPECT_NE(b.fe->answers[k].answers_seq, b.fe->answers[k - 1].answers_seq);
  // Valid only in OPERATE: the first answers (IDLE, CALIBRATE) are not.
  EXPECT_EQ(b.fe->answers.front().flags & bus::kAngleRateValid, 0);
  EXPECT_NE(b.fe->answers.back().flags & bus::kAngleRateValid, 0);
  // The angle is the pattern's since OPERATE's first telemetry; the rate is Omega.
  const double t0 = b.run->results().operate_start_device_s, t1 = b.run->device_time_s();
  const double want = -b.fe->rate_rad_s * (t1 - t0);
  std::printf("phi %.4f deg (want %.4f), rate %.3f deg/s\n", rad2deg(b.run->results().phi_rad), rad2deg(want),
              rad2deg(b.run->results().rate_rad_s));
  EXPECT_NEAR(rad2deg(b.run->results().phi_rad), rad2deg(want), 0.01);
  EXPECT_NEAR(rad2deg(b.fe->answers.back().rate_rad_s), 1000.0, 0.5);
  EXPECT_EQ(b.run->counters().samples_lost, 0u);
}

TEST(FrontEndRunner, SilentFrontEndFaultsAndKeepsSendingSafe) {
  FeBench b;
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  b.step(20);
  ASSERT_EQ(b.run->state(), RunState::Calibrate);
  b.fe->silent = true;
  b.fe->commands.clear();
  for (int i = 0; i < 30; ++i) {  // 0.3 s of wall time, no telemetry
    b.wall += 0.01;
    b.step();
  }
  EXPECT_EQ(b.run->state(), RunState::Fault);
  EXPECT_EQ(b.run->fault(), FaultCode::SampleDeadline);
  EXPECT_EQ(b.run->results().fault_reason, "sample deadline");
  // SetMode Safe at the entry and again every fe_safe_every_s.
  const auto safe = b.fe->commands_of(FeCommandCode::SetMode);
  EXPECT_GE(safe.size(), 4u);
  for (const auto& c : safe) EXPECT_EQ(c.arg_u8, static_cast<std::uint8_t>(FeMode::Safe));
  b.run->command(bus::CommandCode::Rearm);
  EXPECT_EQ(b.run->state(), RunState::Idle);
}

TEST(FrontEndRunner, ABlockThatNeverArrivesIsAFaultWithItsName) {
  FeBench b;
  b.fe->corrupt_block = 3;  // every copy of block 3 fails its CRC
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  ASSERT_TRUE(b.run_until(RunState::Fault, 80000));
  EXPECT_EQ(b.run->fault(), FaultCode::TransferFailed);
  const std::string& why = b.run->results().fault_reason;
  std::printf("fault reason: %s\n", why.c_str());
  EXPECT_NE(why.find("record 1: block 3 of"), std::string::npos) << why;
  EXPECT_NE(why.find("after 3 requests"), std::string::npos) << why;
  EXPECT_NE(why.find("CRC"), std::string::npos) << why;
  EXPECT_EQ(b.run->counters().block_requests, 3u);
  const auto req = b.fe->commands_of(FeCommandCode::RequestBlocks);
  ASSERT_EQ(req.size(), 3u);
  EXPECT_EQ(req[0].arg[0], 3.0f);
  EXPECT_EQ(req[0].arg[1], 1.0f);
  // FAULT: safe output.
  EXPECT_EQ(b.fe->commands.back().code, FeCommandCode::SetMode);
  EXPECT_EQ(b.fe->commands.back().arg_u8, static_cast<std::uint8_t>(FeMode::Safe));
}

TEST(FrontEndRunner, ALostBlockIsAskedForAgain) {
  FeBench b;
  b.fe->drop_block_once = 5;
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  ASSERT_TRUE(b.run_until(RunState::Trim, 80000)) << b.run->results().fault_reason;
  EXPECT_EQ(b.run->counters().block_requests, 1u);
  const auto req = b.fe->commands_of(FeCommandCode::RequestBlocks);
  ASSERT_EQ(req.size(), 1u);
  EXPECT_EQ(req[0].arg[0], 5.0f);
  EXPECT_NEAR(100 * b.run->results().id.h_rel(), 10.0, 0.02);
}

TEST(FrontEndRunner, ACaptureTheFrontEndNeverRunsFaults) {
  FeBench b;
  b.fe->ignore_capture = true;
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  ASSERT_TRUE(b.run_until(RunState::Fault, 20000));
  EXPECT_EQ(b.run->fault(), FaultCode::CaptureFailed);
  EXPECT_EQ(b.fe->commands_of(FeCommandCode::StartCapture).size(), 1u + b.cfg.transfer_retries);
  EXPECT_NE(b.run->results().fault_reason.find("record 1: the front end did not run the capture"), std::string::npos)
      << b.run->results().fault_reason;
}

TEST(FrontEndRunner, ARepeatedTelemetryIsAnsweredAgain) {
  FeBench b;
  b.step(5);
  const std::uint16_t seq = b.fe->seq;
  b.fe->drop_answers = 1;  // our answer to `seq` is lost ...
  b.step(1);
  EXPECT_EQ(b.fe->seq, seq);
  b.fe->send_telemetry();  // ... so the front end says `seq` again
  b.step(1);
  EXPECT_EQ(b.run->counters().answer_resends, 1u);
  EXPECT_EQ(b.run->counters().stale_samples, 1u);
  EXPECT_EQ(b.fe->seq, static_cast<std::uint16_t>(seq + 1));  // the answer arrived: it moved on
}

TEST(FrontEndRunner, RetrimMovesAPersistingMismatchIntoTheTrim) {
  FeBench b;
  ASSERT_TRUE(b.operate_then_perturb()) << b.run->results().fault_reason;
  const std::size_t dcs_before = b.fe->dcs.size();
  // The effort's part with a period of 180 deg in theta (what a trim can take out), fitted
  // over the last 0.18 s: one turn of 2 theta at 1000 deg/s.  The rest is the plates'
  // stiffening at the pattern's amplitude with a period of 90 deg, which no trim removes
  // (the scripted front end has it as the emulated board does: retrim.hpp).
  double first = 0, sc = 0, ss = 0, s_all = 0;
  int n = 0;
  for (int k = 0; k < 2000; ++k) {  // 1 s
    b.step();
    const double u = b.run->frontend().u_Q_V_per_m;
    if (k < 100) first = std::max(first, std::abs(u));
    if (k >= 1640) {
      const double th = b.fe->theta(b.fe->t_s());
      sc += -std::sin(2 * th) * u;
      ss += std::cos(2 * th) * u;
      s_all = std::max(s_all, std::abs(u));
      ++n;
    }
  }
  const double last = 2.0 / n * std::hypot(sc, ss);
  std::printf("re-trims %llu, |u_Q| %.4g V/m at the change -> its 180-deg part %.4g V/m after 1 s (max %.4g; c %.5f "
              "s %.5f N/m)\n",
              static_cast<unsigned long long>(b.run->frontend().retrims), first, last, s_all,
              b.run->frontend().retrim_c_N_per_m, b.run->frontend().retrim_s_N_per_m);
  EXPECT_GT(b.fe->dcs.size(), dcs_before);
  EXPECT_LE(static_cast<double>(b.fe->dcs.size() - dcs_before), b.cfg.frontend.retrim_rate_Hz + 1);  // at most retrim_rate_Hz
  EXPECT_LT(last, 0.02 * first);
  // 1 % at 30 deg (c = 0.00775, s = 0.01342 N/m), less the plates' own 180-deg part.
  EXPECT_NEAR(b.run->frontend().retrim_c_N_per_m, 0.00775, 6e-4);
  EXPECT_NEAR(b.run->frontend().retrim_s_N_per_m, 0.01342, 6e-4);
  EXPECT_EQ(b.run->state(), RunState::Operate);
  EXPECT_NE(b.fe->answers.back().flags & bus::kAngleRateRetrim, 0);
}

TEST(FrontEndRunner, ACalibrationBiasIsGivenBackToKn) {
  FeBench b;
  b.cfg.calibrate_bias_V = 2.0;
  b.build();
  b.step(5);
  b.run->command(bus::CommandCode::StartCalibration);
  ASSERT_TRUE(b.run_until(RunState::Trim, 40000)) << b.run->results().fault_reason;
  for (double v : b.fe->dcs.at(0).V) EXPECT_NEAR(v, 2.0, 1e-6);
  // The record rang 2.7 % softer; the identified k_n is the suspension's.
  EXPECT_NEAR(b.run->results().id.kn_N_per_m, b.truth.kn_N_per_m, 1e-3 * b.truth.kn_N_per_m);
  EXPECT_NEAR(100 * b.run->results().id.h_rel(), 10.0, 0.02);
  // A bias that softens the device beyond the trim margin is refused at configure time.
  b.cfg.calibrate_bias_V = 12.0;
  EXPECT_THROW(validate(b.cfg), std::invalid_argument);
}

// frontend.retrim_rate_Hz = 0 is the table's "no re-trim": OPERATE runs (no division by
// zero), sends no DcVoltages under a persisting mismatch, and counts no re-trim.
TEST(FrontEndRunner, RetrimRateZeroMeansNoRetrim) {
  FeBench b;
  b.cfg.frontend.retrim_rate_Hz = 0;
  b.build();
  ASSERT_TRUE(b.operate_then_perturb()) << b.run->results().fault_reason;
  const std::size_t dcs_before = b.fe->dcs.size();
  b.step(2000);
  EXPECT_EQ(b.fe->dcs.size(), dcs_before);
  EXPECT_EQ(b.run->frontend().retrims, 0u);
  EXPECT_EQ(b.run->state(), RunState::Operate);
}
