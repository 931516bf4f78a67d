// codec_vectors: prints, as a candump -L log on stdout, one frame of every gyro-hil frame
// type encoded by the C++ codec (gyro::bus::FrameCodec, default BusConfig) with fixed
// values, then one Command frame for each code (seq = code), then one frame of each
// front-end frame type (docs/frontend.md §4), then one FeCommand for each code (seq =
// code).  tests/diag/test_dbc.py decodes these with the DBC (cantools or canmatrix) and
// tests/diag/test_diag_tools.py with tools/diag/gyroframes.py, and compares
// tools/diag/frame.py's command frames with them byte for byte.
//
// Usage: codec_vectors            (the values are the ones listed in tests/test_dbc.py)
#include <cmath>
#include <cstdio>
#include <string>

#include "gyro/bus/candump.hpp"
#include "gyro/bus/codec.hpp"

using namespace gyro::bus;

namespace {
int failures = 0;
std::int64_t t_us = 1700000000000000;

template <class M>
void emit(const FrameCodec& codec, const M& m) {
  CanFrame f;
  const CodecStatus s = codec.encode(m, f);
  if (s != CodecStatus::Ok) {
    std::fprintf(stderr, "codec_vectors: encode failed: %.*s\n",
                 static_cast<int>(to_string(s).size()), to_string(s).data());
    ++failures;
    return;
  }
  LogRecord r;
  r.time_us = t_us;
  t_us += 1000;
  r.interface = "vcan0";
  r.frame = f;
  std::printf("%s\n", format_candump_line(r).c_str());
}
// One frame of each front-end type (the values are listed in tests/diag/test_dbc.py).
void emit_frontend(const FrameCodec& codec) {
  FeCommand fc;
  fc.seq = 0;  // then 1..7: the FeCommands of every code, in sequence
  fc.code = FeCommandCode::SetQuadLoop;
  fc.arg_u8 = 1;
  fc.arg = {0.0, 2500.0, -1.5e6};
  emit(codec, fc);

  FeTelemetry t;
  t.seq = 0xFFFE;
  t.status = kFePllLocked | kFeRecordReady | kFeFaultInjected;
  t.device_time_ns = 123456789012ULL;
  t.Cx_m = 9.5e-8;
  t.Sx_m = -1.5e-9;
  t.Cy_m = 3.25e-8;
  t.Sy_m = 2.5e-9;
  t.omega_rad_s = 61512.5;
  t.u_E_V = 0.0125;
  t.u_Q_V_per_m = -35000.0;
  t.mode = FeMode::Run;
  t.capture = CapturePhase::Record;
  t.record_id = 7;
  emit(codec, t);

  DcVoltages dc;
  dc.seq = 0x0102;
  dc.V = {4.2, 4.1, 4.3, -4.2, 49.999999, -50.0, 0.000001, 0.0};
  emit(codec, dc);

  AngleRate ar;
  ar.seq = 77;
  ar.flags = kAngleRateValid | kAngleRateRetrim;
  ar.answers_seq = 0xFFFE;
  ar.phi_rad = -3.5;
  ar.rate_rad_s = 299.75;
  ar.age_s = 352.5e-6;
  emit(codec, ar);

  DeviceTruth tr;
  tr.seq = 250;
  tr.device_time_ns = 10000000123ULL;
  tr.theta_true_rad = -3.0;
  tr.ideal_rad = -3.001;
  tr.Omega_rad_s = 300.0;
  tr.a_m = 1e-7;
  emit(codec, tr);
}
}  // namespace

int main() {
  const FrameCodec codec;

  Command cmd;
  cmd.seq = 0;
  cmd.code = CommandCode::SetRotationProfile;
  cmd.arg_u8 = 1;
  cmd.arg = {0.5, -1.25, 100.0};
  emit(codec, cmd);

  DriveVoltages dv;
  dv.seq = 0xBEEF;
  dv.answers_seq = 0x1234;
  dv.mode = DriveMode::Operate;
  dv.V = {4.2, -4.2, 0.000001, -0.000001, 49.999999, -50.0, 12.345678, 0.0};
  emit(codec, dv);

  CapacitanceSample cs;
  cs.seq = 65535;
  cs.device_time_ns = 0x0123456789ABCDEFULL;
  cs.status = kSampleStale | kSampleFaultInjected;
  cs.C_fF = {1234.567891, -1234.567891, 0.000001, 2000.0, -2000.0, 0.0, 1.5, -0.25};
  emit(codec, cs);

  StatusReport st;
  st.seq = 200;
  st.state = RunState::Operate;
  st.fault_code = 0xA55A;
  st.periods = 4000000000U;
  st.frames_received = 123456789;
  st.frames_lost = 3;
  st.bad_frames = 4;
  st.overruns = 5;
  st.stale_samples = 6;
  emit(codec, st);

  IdentifiedParams ip;
  ip.seq = 9;
  ip.flags = kParamsValid | kParamsVerified;
  ip.h_N_per_m = 12.5;
  ip.kn_N_per_m = 125.0;
  ip.alpha_rad = 0.174533;  // 10 degrees (float32-rounded on the wire)
  ip.Q = 10000.0;
  emit(codec, ip);

  AngleOutput ao;
  ao.seq = 255;
  ao.flags = kAngleValid;
  ao.device_time_ns = 10000000;
  ao.phi_rad = -0.785398;
  ao.ideal_rad = -0.7854;
  ao.a_m = 1e-7;
  ao.b_m = -2.5e-10;
  emit(codec, ao);

  for (int code = 1; code <= kCommandCodeMax; ++code) {
    Command c;
    c.seq = static_cast<std::uint8_t>(code);
    c.code = static_cast<CommandCode>(code);
    emit(codec, c);
  }
  emit_frontend(codec);
  for (int code = 1; code <= kFeCommandCodeMax; ++code) {
    FeCommand c;
    c.seq = static_cast<std::uint8_t>(code);
    c.code = static_cast<FeCommandCode>(code);
    emit(codec, c);
  }
  return failures == 0 ? 0 : 1;
}
