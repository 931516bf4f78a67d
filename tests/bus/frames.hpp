// Reference frames and frame surgery shared by the bus unit tests (tests/bus/test_*.cpp).
#pragma once

#include <cstdint>
#include <cstring>
#include <initializer_list>
#include <vector>

#include "gyro/bus/can_frame.hpp"
#include "gyro/bus/codec.hpp"

namespace gyro::bus::testing {

inline std::vector<std::uint8_t> bytes(std::initializer_list<int> b) {
  std::vector<std::uint8_t> v;
  for (int x : b) v.push_back(static_cast<std::uint8_t>(x));
  return v;
}

inline CapacitanceSample sample() {
  CapacitanceSample s;
  s.seq = 65534;
  s.device_time_ns = 0x0123456789ABCDEFull;
  s.status = kSampleOverrange;
  for (int k = 0; k < 8; ++k) s.C_fF[k] = 10.6 + 0.0123456 * k - (k % 2 ? 0.5 : 0.0);
  return s;
}
inline DriveVoltages drive() {
  DriveVoltages d;
  d.seq = 7;
  d.answers_seq = 65534;
  d.mode = DriveMode::Operate;
  for (int k = 0; k < 8; ++k) d.V[k] = 4.2 + 0.001234 * k * (k % 2 ? -1 : 1);
  return d;
}
inline StatusReport status() {
  StatusReport s;
  s.seq = 255;
  s.state = RunState::Trim;
  s.fault_code = 0xBEEF;
  s.periods = 123456789;
  s.frames_received = 1;
  s.frames_lost = 2;
  s.bad_frames = 3;
  s.overruns = 4;
  s.stale_samples = 5;
  return s;
}
inline IdentifiedParams params() { return {3, kParamsValid, 0.1 * 1.73, 1.73, 0.1745, 20000.0}; }
inline AngleOutput angle() { return {9, kAngleValid, 5'000'000'000ull, -1.2345, -1.2346, 1e-7, 2e-10}; }
inline Command command() {
  Command c;
  c.seq = 42;
  c.code = CommandCode::SetRotationProfile;
  c.arg_u8 = 1;
  c.arg = {0.5, 2.0, 10.0};
  return c;
}

// front-end mode (docs/frontend.md §4)
inline FeCommand fe_command() {
  FeCommand c;
  c.seq = 200;
  c.code = FeCommandCode::SetEnergyLoop;
  c.arg_u8 = 0;
  c.arg = {1e-7, 2.5e6, 1.25e9};
  return c;
}
inline FeTelemetry telemetry() {
  FeTelemetry t;
  t.seq = 65535;
  t.status = kFePllLocked | kFeRecordReady;
  t.device_time_ns = 0x0011223344556677ull;
  t.Cx_m = 9.5e-8;
  t.Sx_m = -1.5e-9;
  t.Cy_m = 3.1e-8;
  t.Sy_m = 2.5e-9;
  t.omega_rad_s = 61512.5;
  t.u_E_V = 0.0125;
  t.u_Q_V_per_m = -3.5e4;
  t.mode = FeMode::Run;
  t.capture = CapturePhase::Transfer;
  t.record_id = 3;
  return t;
}
inline DcVoltages dc() {
  DcVoltages d;
  d.seq = 513;
  for (int k = 0; k < 8; ++k) d.V[k] = 4.2 + 0.01 * k * (k % 2 ? -1 : 1);
  return d;
}
inline AngleRate angle_rate() {
  AngleRate a;
  a.seq = 17;
  a.flags = kAngleRateValid | kAngleRateRetrim;
  a.answers_seq = 65535;
  a.phi_rad = -2.75;
  a.rate_rad_s = 299.5;
  a.age_s = 347.5e-6;
  return a;
}
inline DeviceTruth truth() {
  DeviceTruth t;
  t.seq = 250;
  t.device_time_ns = 10'000'000'123ull;
  t.theta_true_rad = -3.0;
  t.ideal_rad = -3.001;
  t.Omega_rad_s = 300.0;
  t.a_m = 1e-7;
  return t;
}

// Rewrites one byte of a frame and re-seals its CRC (to reach the checks behind it).
inline CanFrame poke(CanFrame f, std::size_t at, std::uint8_t v) {
  f.data[at] = v;
  seal(f);
  return f;
}
inline CanFrame poke_f32(CanFrame f, std::size_t at, float v) {
  std::uint32_t u;
  std::memcpy(&u, &v, 4);
  for (int i = 0; i < 4; ++i) f.data[at + i] = static_cast<std::uint8_t>(u >> (8 * i));
  seal(f);
  return f;
}

}  // namespace gyro::bus::testing
