// rt/runner/src/runner.cpp: the state machine over cycle() (read -> update -> write): the
// whole calibrate -> trim -> operate sequence, commands only in their states (from the
// process and over the bus), the sample deadline with safe output, latched FAULT and re-arm.
#include <gtest/gtest.h>

#include "runner_bench.hpp"

using namespace gyro;
using namespace gyro::test;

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
  const double t1 = b.run->results().phi_device_s;  // the angle's own time
  ASSERT_GT(t1, t0);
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
