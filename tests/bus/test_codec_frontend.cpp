// The front-end mode's frames (drivers/bus/src/codec.cpp, docs/frontend.md §3, §4): round
// trips, pinned layouts, rejections, and the averaged variables.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>

#include "gyro/bus/candump.hpp"
#include "gyro/bus/codec.hpp"
#include "frames.hpp"

using namespace gyro::bus;
using namespace gyro::bus::testing;

namespace {
template <class T>
T round_trip(const FrameCodec& codec, const T& m, std::uint32_t id, std::uint8_t len) {
  CanFrame f;
  EXPECT_EQ(codec.encode(m, f), CodecStatus::Ok);
  EXPECT_EQ(f.id, id);
  EXPECT_EQ(f.len, len);
  EXPECT_TRUE(f.fd && f.brs && f.valid());
  T back{};
  EXPECT_EQ(codec.decode(f, back), CodecStatus::Ok);
  Message any;
  EXPECT_EQ(codec.decode(f, any), CodecStatus::Ok);
  EXPECT_TRUE(std::holds_alternative<T>(any));
  return back;
}
}  // namespace

TEST(DriversCodecFrontEnd, RoundTripEveryFrame) {
  const FrameCodec codec;
  const BusConfig& c = codec.config();

  const FeCommand cm = round_trip(codec, fe_command(), 0x060, kFeCommandLen);
  EXPECT_EQ(cm.seq, 200);
  EXPECT_EQ(cm.code, FeCommandCode::SetEnergyLoop);
  for (int k = 0; k < 3; ++k) EXPECT_FLOAT_EQ(cm.arg[k], fe_command().arg[k]);

  const FeTelemetry t = round_trip(codec, telemetry(), 0x130, kTelemetryLen);
  EXPECT_EQ(t.seq, 65535);
  EXPECT_EQ(t.status, kFePllLocked | kFeRecordReady);
  EXPECT_EQ(t.device_time_ns, telemetry().device_time_ns);
  EXPECT_FLOAT_EQ(t.Cx_m, telemetry().Cx_m);
  EXPECT_FLOAT_EQ(t.Sx_m, telemetry().Sx_m);
  EXPECT_FLOAT_EQ(t.Cy_m, telemetry().Cy_m);
  EXPECT_FLOAT_EQ(t.Sy_m, telemetry().Sy_m);
  EXPECT_FLOAT_EQ(t.omega_rad_s, telemetry().omega_rad_s);
  EXPECT_FLOAT_EQ(t.u_E_V, telemetry().u_E_V);
  EXPECT_FLOAT_EQ(t.u_Q_V_per_m, telemetry().u_Q_V_per_m);
  EXPECT_EQ(t.mode, FeMode::Run);
  EXPECT_EQ(t.capture, CapturePhase::Transfer);
  EXPECT_EQ(t.record_id, 3);

  const DcVoltages d = round_trip(codec, dc(), 0x140, kDcVoltagesLen);
  EXPECT_EQ(d.seq, 513);
  for (int k = 0; k < 8; ++k) EXPECT_NEAR(d.V[k], dc().V[k], 0.5 * c.voltage_lsb_V);

  const AngleRate a = round_trip(codec, angle_rate(), 0x222, kAngleRateLen);
  EXPECT_EQ(a.seq, 17);
  EXPECT_EQ(a.flags, kAngleRateValid | kAngleRateRetrim);
  EXPECT_EQ(a.answers_seq, 65535);
  EXPECT_FLOAT_EQ(a.phi_rad, -2.75);
  EXPECT_FLOAT_EQ(a.rate_rad_s, 299.5);
  EXPECT_NEAR(a.age_s, 347.5e-6, 1e-12);  // 0.1 us steps

  const DeviceTruth tr = round_trip(codec, truth(), 0x230, kTruthLen);
  EXPECT_EQ(tr.seq, 250);
  EXPECT_EQ(tr.device_time_ns, truth().device_time_ns);
  EXPECT_FLOAT_EQ(tr.theta_true_rad, -3.0);
  EXPECT_FLOAT_EQ(tr.ideal_rad, -3.001);
  EXPECT_FLOAT_EQ(tr.Omega_rad_s, 300.0);
  EXPECT_FLOAT_EQ(tr.a_m, 1e-7);
}

namespace {
std::string crc_hex(const CanFrame& f) {
  char b[5];
  const std::uint16_t c = crc16_ccitt({f.data.data(), static_cast<std::size_t>(f.len - 2)});
  std::snprintf(b, sizeof b, "%02X%02X", c & 0xFF, c >> 8);
  return b;
}
}  // namespace

TEST(DriversCodecFrontEnd, LayoutsArePinned) {
  // docs/frontend.md §4 is a contract with real boards: byte offsets, little-endian.
  const FrameCodec codec;
  CanFrame f;
  AngleRate a;
  a.seq = 0x11;
  a.flags = kAngleRateValid;
  a.answers_seq = 0x0203;
  a.phi_rad = 1.0;     // 0x3F800000
  a.rate_rad_s = -2.0;  // 0xC0000000
  a.age_s = 347.5e-6;   // 3475 x 0.1 us = 0x0D93
  ASSERT_EQ(codec.encode(a, f), CodecStatus::Ok);
  EXPECT_EQ(format_candump_frame(f), "222##1" "11" "01" "0302" "0000803F" "000000C0" "930D" + crc_hex(f));

  FeTelemetry t;
  t.seq = 0x0102;
  t.status = kFeFaultInjected | kFeOverrange;
  t.device_time_ns = 0x0807060504030201ull;
  t.Cx_m = 1.0;
  t.mode = FeMode::Capture;
  t.capture = CapturePhase::Record;
  t.record_id = 0xAB;
  ASSERT_EQ(codec.encode(t, f), CodecStatus::Ok);
  EXPECT_EQ(format_candump_frame(f), "130##1" "0201" "0180" "0102030405060708" "0000803F" +
                                         std::string(6 * 8, '0') + "03" "04" "AB" "00" "0000" + crc_hex(f));

  DcVoltages d;
  d.seq = 0x0A0B;
  d.V[0] = 1e-6 * 0x01020304;  // x1 in wire slot 0 (the default drive_map)
  d.V[7] = -1e-6;              // y4: -1 count
  ASSERT_EQ(codec.encode(d, f), CodecStatus::Ok);
  EXPECT_EQ(format_candump_frame(f), "140##1" "0B0A" "0000" "00000000" "04030201" + std::string(6 * 8, '0') +
                                         "FFFFFFFF" + std::string(12, '0') + crc_hex(f));

  DeviceTruth tr;
  tr.seq = 5;
  tr.device_time_ns = 1;
  tr.a_m = 2.0;  // 0x40000000
  ASSERT_EQ(codec.encode(tr, f), CodecStatus::Ok);
  EXPECT_EQ(format_candump_frame(f), "230##1" "05" "00" "0000" "0100000000000000" + std::string(3 * 8, '0') +
                                         "00000040" "0000" + crc_hex(f));

  FeCommand c;
  c.seq = 1;
  c.code = FeCommandCode::StartCapture;
  c.arg_u8 = 3;
  c.arg = {1.0, 0.0, -2.0};
  ASSERT_EQ(codec.encode(c, f), CodecStatus::Ok);
  EXPECT_EQ(format_candump_frame(f), "060##1" "01" "06" "03" "00" "0000803F" "00000000" "000000C0" "0000" + crc_hex(f));
}

TEST(DriversCodecFrontEnd, RejectsBadLengthCheckAndType) {
  const FrameCodec codec;
  CanFrame good;
  ASSERT_EQ(codec.encode(telemetry(), good), CodecStatus::Ok);
  FeTelemetry t;
  CanFrame f = good;
  f.len = 32;
  EXPECT_EQ(codec.decode(f, t), CodecStatus::WrongLength);
  f = good;
  f.fd = false;
  f.brs = false;
  f.len = 8;
  EXPECT_EQ(codec.decode(f, t), CodecStatus::WrongLength);
  for (std::size_t byte : {0u, 4u, 12u, 40u, 47u}) {
    f = good;
    f.data[byte] ^= 0x01;
    EXPECT_EQ(codec.decode(f, t), CodecStatus::BadCheck) << byte;
  }
  AngleRate a;
  EXPECT_EQ(codec.decode(good, a), CodecStatus::UnknownId);  // typed decoder, wrong type

  // every new frame: a wrong length and a flipped bit
  CanFrame fr[4];
  ASSERT_EQ(codec.encode(fe_command(), fr[0]), CodecStatus::Ok);
  ASSERT_EQ(codec.encode(dc(), fr[1]), CodecStatus::Ok);
  ASSERT_EQ(codec.encode(angle_rate(), fr[2]), CodecStatus::Ok);
  ASSERT_EQ(codec.encode(truth(), fr[3]), CodecStatus::Ok);
  for (const CanFrame& g : fr) {
    Message m;
    f = g;
    f.len = g.len == 16 ? 20 : 16;
    EXPECT_EQ(codec.decode(f, m), CodecStatus::WrongLength) << g.id;
    f = g;
    f.data[1] ^= 0x80;
    EXPECT_EQ(codec.decode(f, m), CodecStatus::BadCheck) << g.id;
  }
  // the ISO-TP IDs are not codec frames
  f = good;
  f.id = codec.config().ids.isotp_data;
  EXPECT_EQ(codec.kind(f), FrameKind::None);
}

TEST(DriversCodecFrontEnd, EncoderRefusesNonFiniteAndOutOfRange) {
  const FrameCodec codec;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  CanFrame untouched;
  FeTelemetry t = telemetry();
  t.u_Q_V_per_m = nan;
  EXPECT_EQ(codec.encode(t, untouched), CodecStatus::NonFinite);
  EXPECT_EQ(untouched.len, 0);
  t = telemetry();
  t.omega_rad_s = 1e300;  // finite, but no float32
  EXPECT_EQ(codec.encode(t, untouched), CodecStatus::NonFinite);
  t = telemetry();
  t.mode = static_cast<FeMode>(4);
  EXPECT_EQ(codec.encode(t, untouched), CodecStatus::OutOfRange);
  t = telemetry();
  t.capture = static_cast<CapturePhase>(6);
  EXPECT_EQ(codec.encode(t, untouched), CodecStatus::OutOfRange);

  FeCommand c = fe_command();
  c.arg[2] = std::numeric_limits<double>::infinity();
  EXPECT_EQ(codec.encode(c, untouched), CodecStatus::NonFinite);
  c = fe_command();
  c.code = static_cast<FeCommandCode>(0);
  EXPECT_EQ(codec.encode(c, untouched), CodecStatus::OutOfRange);
  c.code = static_cast<FeCommandCode>(8);
  EXPECT_EQ(codec.encode(c, untouched), CodecStatus::OutOfRange);

  DcVoltages d = dc();
  d.V[6] = 50.001;  // beyond bus.voltage_limit_V
  EXPECT_EQ(codec.encode(d, untouched), CodecStatus::OutOfRange);
  d.V[6] = -50.0;
  CanFrame f;
  EXPECT_EQ(codec.encode(d, f), CodecStatus::Ok);  // at the limit
  d.V[6] = nan;
  EXPECT_EQ(codec.encode(d, untouched), CodecStatus::NonFinite);

  AngleRate a = angle_rate();
  a.rate_rad_s = nan;
  EXPECT_EQ(codec.encode(a, untouched), CodecStatus::NonFinite);
  a = angle_rate();
  a.age_s = nan;
  EXPECT_EQ(codec.encode(a, untouched), CodecStatus::NonFinite);
  a.age_s = -1e-6;
  EXPECT_EQ(codec.encode(a, untouched), CodecStatus::OutOfRange);
  a.age_s = kAngleRateMaxAge_s + 1e-6;
  EXPECT_EQ(codec.encode(a, untouched), CodecStatus::OutOfRange);
  DeviceTruth tr = truth();
  tr.ideal_rad = -std::numeric_limits<double>::infinity();
  EXPECT_EQ(codec.encode(tr, untouched), CodecStatus::NonFinite);
  EXPECT_EQ(untouched.len, 0);
}

TEST(DriversCodecFrontEnd, DecoderRefusesNonFiniteAndOutOfRange) {
  const FrameCodec codec;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  CanFrame f;
  ASSERT_EQ(codec.encode(telemetry(), f), CodecStatus::Ok);
  FeTelemetry t;
  EXPECT_EQ(codec.decode(poke_f32(f, 12, nan), t), CodecStatus::NonFinite);
  EXPECT_EQ(codec.decode(poke_f32(f, 36, inf), t), CodecStatus::NonFinite);
  EXPECT_EQ(codec.decode(poke(f, 40, 4), t), CodecStatus::OutOfRange);  // mode
  EXPECT_EQ(codec.decode(poke(f, 41, 6), t), CodecStatus::OutOfRange);  // capture phase
  EXPECT_EQ(codec.decode(poke(f, 43, 0x5A), t), CodecStatus::Ok);      // reserved: ignored

  ASSERT_EQ(codec.encode(fe_command(), f), CodecStatus::Ok);
  FeCommand c;
  EXPECT_EQ(codec.decode(poke_f32(f, 8, -inf), c), CodecStatus::NonFinite);
  EXPECT_EQ(codec.decode(poke(f, 1, 0), c), CodecStatus::OutOfRange);
  EXPECT_EQ(codec.decode(poke(f, 1, 8), c), CodecStatus::OutOfRange);

  ASSERT_EQ(codec.encode(dc(), f), CodecStatus::Ok);
  DcVoltages d;
  EXPECT_EQ(codec.decode(poke(f, 11, 0x7F), d), CodecStatus::OutOfRange);  // V ~ +2147 V
  BusConfig tight;
  tight.voltage_limit_V = 4.0;  // a receiver with a tighter limit refuses the frame
  EXPECT_EQ(FrameCodec(tight).decode(f, d), CodecStatus::OutOfRange);

  ASSERT_EQ(codec.encode(angle_rate(), f), CodecStatus::Ok);
  AngleRate a;
  EXPECT_EQ(codec.decode(poke_f32(f, 4, nan), a), CodecStatus::NonFinite);
  EXPECT_EQ(codec.decode(poke_f32(f, 8, inf), a), CodecStatus::NonFinite);
  ASSERT_EQ(codec.encode(truth(), f), CodecStatus::Ok);
  DeviceTruth tr;
  EXPECT_EQ(codec.decode(poke_f32(f, 24, nan), tr), CodecStatus::NonFinite);
}

TEST(DriversCodecFrontEnd, ConfiguredIdsAndElectrodeMap) {
  BusConfig cfg;
  cfg.ids.telemetry = 0x131;
  cfg.drive_map = {4, 5, 6, 7, 0, 1, 2, 3};
  cfg.voltage_lsb_V = 1e-3;
  const FrameCodec codec(cfg);
  CanFrame f;
  ASSERT_EQ(codec.encode(telemetry(), f), CodecStatus::Ok);
  EXPECT_EQ(f.id, 0x131u);
  EXPECT_EQ(codec.kind(f), FrameKind::Telemetry);
  DcVoltages d;
  for (int k = 0; k < 8; ++k) d.V[k] = 0.001 * (k + 1);
  ASSERT_EQ(codec.encode(d, f), CodecStatus::Ok);
  EXPECT_EQ(f.data[8], 5);          // slot 0 = electrode 4 (y1)
  EXPECT_EQ(f.data[8 + 4 * 4], 1);  // slot 4 = electrode 0 (x1)
  DcVoltages back;
  ASSERT_EQ(codec.decode(f, back), CodecStatus::Ok);
  for (int k = 0; k < 8; ++k) EXPECT_NEAR(back.V[k], d.V[k], 1e-12);
}

TEST(DriversCodecFrontEnd, AveragedVariablesOfAPattern) {
  // A pattern of amplitude a and quadrature q at angle theta, demodulated at phase 0:
  // x + j-part = (a cos psi, q sin psi) rotated by theta.
  const double a = 1e-7, q = 2e-8, th = 0.6;
  FeTelemetry t;
  t.Cx_m = a * std::cos(th);
  t.Sx_m = -q * std::sin(th);
  t.Cy_m = a * std::sin(th);
  t.Sy_m = q * std::cos(th);
  const AveragedVariables v = averaged_variables(t);
  EXPECT_NEAR(v.E, a * a + q * q, 1e-28);
  EXPECT_NEAR(v.Q, 2 * a * q, 1e-28);
  EXPECT_GT(v.Q, 0);  // counter-clockwise travel
  EXPECT_NEAR(v.R, (a * a - q * q) * std::cos(2 * th), 1e-28);
  EXPECT_NEAR(v.S, (a * a - q * q) * std::sin(2 * th), 1e-28);
  EXPECT_NEAR(v.L, 0, 1e-28);  // in phase with the reference
  EXPECT_NEAR(v.theta_rad, th, 1e-12);
  // theta is defined mod pi: the opposite direction gives the same line
  t.Cx_m = -t.Cx_m;
  t.Cy_m = -t.Cy_m;
  t.Sx_m = -t.Sx_m;
  t.Sy_m = -t.Sy_m;
  EXPECT_NEAR(averaged_variables(t).theta_rad, th, 1e-12);
  // a reference lagging by phi shows as L = (a^2 - q^2) sin 2 phi
  const double phi = 0.1;
  FeTelemetry s;
  s.Cx_m = a * std::cos(phi);
  s.Sx_m = a * std::sin(phi);
  EXPECT_NEAR(averaged_variables(s).L, a * a * std::sin(2 * phi), 1e-28);
}

TEST(DriversCodecFrontEnd, EnumNames) {
  EXPECT_EQ(to_string(FeMode::Capture), "capture");
  EXPECT_EQ(to_string(CapturePhase::Transfer), "transfer");
  EXPECT_EQ(to_string(FeCommandCode::RequestBlocks), "request_blocks");
  EXPECT_EQ(to_string(static_cast<FeMode>(9)), "?");
}

TEST(DriversCodecFrontEnd, RandomFramesNeverCrash) {
  const FrameCodec codec;
  std::mt19937 rng(54321);
  const std::uint32_t ids[] = {0x060, 0x130, 0x140, 0x222, 0x230, 0x700, 0x701};
  const std::uint8_t lens[] = {16, 20, 32, 48, 64};
  std::size_t ok = 0, other = 0;
  for (int i = 0; i < 20000; ++i) {
    CanFrame f;
    f.id = ids[rng() % 7];
    f.fd = rng() % 8 != 0;
    f.len = f.fd ? lens[rng() % 5] : rng() % 9;
    for (auto& b : f.data) b = static_cast<std::uint8_t>(rng());
    if (rng() % 2) seal(f);
    Message m;
    const CodecStatus s = codec.decode(f, m);
    (s == CodecStatus::Ok ? ok : other) += 1;
    if (s == CodecStatus::Ok) {
      CanFrame g;
      ASSERT_EQ(codec.encode(m, g), CodecStatus::Ok);
      Message m2;
      EXPECT_EQ(codec.decode(g, m2), CodecStatus::Ok);
    }
  }
  EXPECT_GT(ok, 0u);
  EXPECT_GT(other, 0u);
}
