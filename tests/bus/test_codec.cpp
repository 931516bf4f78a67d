// The frame codec: CRC, every frame type, layout, rejections, scaling, extended IDs (drivers/bus/src/codec.cpp).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>

#include "gyro/bus/candump.hpp"
#include "gyro/bus/codec.hpp"
#include "frames.hpp"

using namespace gyro::bus;
using namespace gyro::bus::testing;

TEST(DriversCodec, CrcCheckValue) {
  const std::string s = "123456789";
  EXPECT_EQ(crc16_ccitt({reinterpret_cast<const std::uint8_t*>(s.data()), s.size()}), 0x29B1);
}

TEST(DriversCodec, RoundTripEveryFrameType) {
  const FrameCodec codec;
  const BusConfig& c = codec.config();
  CanFrame f;

  ASSERT_EQ(codec.encode(sample(), f), CodecStatus::Ok);
  EXPECT_EQ(f.id, c.ids.sample);
  EXPECT_EQ(f.len, kSampleLen);
  EXPECT_TRUE(f.fd && f.brs && f.valid());
  CapacitanceSample s;
  ASSERT_EQ(codec.decode(f, s), CodecStatus::Ok);
  EXPECT_EQ(s.seq, sample().seq);
  EXPECT_EQ(s.device_time_ns, sample().device_time_ns);
  EXPECT_EQ(s.status, sample().status);
  for (int k = 0; k < 8; ++k) EXPECT_NEAR(s.C_fF[k], sample().C_fF[k], 0.5 * c.capacitance_lsb_fF);

  ASSERT_EQ(codec.encode(drive(), f), CodecStatus::Ok);
  EXPECT_EQ(f.len, kDriveLen);
  DriveVoltages d;
  ASSERT_EQ(codec.decode(f, d), CodecStatus::Ok);
  EXPECT_EQ(d.seq, 7);
  EXPECT_EQ(d.answers_seq, 65534);
  EXPECT_EQ(d.mode, DriveMode::Operate);
  for (int k = 0; k < 8; ++k) EXPECT_NEAR(d.V[k], drive().V[k], 0.5 * c.voltage_lsb_V);

  ASSERT_EQ(codec.encode(status(), f), CodecStatus::Ok);
  EXPECT_EQ(f.len, kStatusLen);
  StatusReport st;
  ASSERT_EQ(codec.decode(f, st), CodecStatus::Ok);
  EXPECT_EQ(st.seq, 255);
  EXPECT_EQ(st.state, RunState::Trim);
  EXPECT_EQ(st.fault_code, 0xBEEF);
  EXPECT_EQ(st.periods, 123456789u);
  EXPECT_EQ(st.frames_received + st.frames_lost + st.bad_frames + st.overruns + st.stale_samples, 15u);

  ASSERT_EQ(codec.encode(params(), f), CodecStatus::Ok);
  EXPECT_EQ(f.len, kParamsLen);
  IdentifiedParams p;
  ASSERT_EQ(codec.decode(f, p), CodecStatus::Ok);
  EXPECT_EQ(p.flags, kParamsValid);
  EXPECT_FLOAT_EQ(p.h_N_per_m, params().h_N_per_m);
  EXPECT_FLOAT_EQ(p.kn_N_per_m, params().kn_N_per_m);
  EXPECT_FLOAT_EQ(p.alpha_rad, params().alpha_rad);
  EXPECT_FLOAT_EQ(p.Q, params().Q);

  ASSERT_EQ(codec.encode(angle(), f), CodecStatus::Ok);
  EXPECT_EQ(f.len, kAngleLen);
  AngleOutput a;
  ASSERT_EQ(codec.decode(f, a), CodecStatus::Ok);
  EXPECT_EQ(a.device_time_ns, angle().device_time_ns);
  EXPECT_FLOAT_EQ(a.phi_rad, angle().phi_rad);
  EXPECT_FLOAT_EQ(a.ideal_rad, angle().ideal_rad);
  EXPECT_FLOAT_EQ(a.a_m, angle().a_m);
  EXPECT_FLOAT_EQ(a.b_m, angle().b_m);

  ASSERT_EQ(codec.encode(command(), f), CodecStatus::Ok);
  EXPECT_EQ(f.len, kCommandLen);
  Command cm;
  ASSERT_EQ(codec.decode(f, cm), CodecStatus::Ok);
  EXPECT_EQ(cm.seq, 42);
  EXPECT_EQ(cm.code, CommandCode::SetRotationProfile);
  EXPECT_EQ(cm.arg_u8, 1);
  EXPECT_EQ(cm.arg[2], 10.0);

  // the variant decoder dispatches by ID
  Message m;
  ASSERT_EQ(codec.decode(f, m), CodecStatus::Ok);
  EXPECT_TRUE(std::holds_alternative<Command>(m));
  ASSERT_EQ(codec.encode(Message{status()}, f), CodecStatus::Ok);
  ASSERT_EQ(codec.decode(f, m), CodecStatus::Ok);
  EXPECT_EQ(std::get<StatusReport>(m).fault_code, 0xBEEF);
}

TEST(DriversCodec, StatusLayoutIsPinned) {
  // The wire layout is a contract with the DBC, cansend scripts and real boards.
  StatusReport s;
  s.seq = 0x11;
  s.state = RunState::Operate;
  s.fault_code = 0x0102;
  s.periods = 0x0A0B0C0D;
  CanFrame f;
  ASSERT_EQ(FrameCodec().encode(s, f), CodecStatus::Ok);
  EXPECT_EQ(format_candump_frame(f),
            "200##1" "11" "03" "0201" "0D0C0B0A" "00000000" "00000000" "00000000" "00000000"
            "00000000" "0000" +
                [&] {
                  char b[5];
                  const std::uint16_t c = crc16_ccitt({f.data.data(), 30});
                  std::snprintf(b, sizeof b, "%02X%02X", c & 0xFF, c >> 8);
                  return std::string(b);
                }());
}

TEST(DriversCodec, RejectsForeignAndMalformedFrames) {
  const FrameCodec codec;
  CanFrame good;
  ASSERT_EQ(codec.encode(sample(), good), CodecStatus::Ok);
  CapacitanceSample s;
  Message m;

  CanFrame f = good;
  f.id = 0x321;
  EXPECT_EQ(codec.decode(f, s), CodecStatus::UnknownId);
  EXPECT_EQ(codec.decode(f, m), CodecStatus::UnknownId);
  f = good;
  f.extended = true;  // same number, 29-bit: another frame
  EXPECT_EQ(codec.decode(f, m), CodecStatus::UnknownId);
  DriveVoltages d;
  EXPECT_EQ(codec.decode(good, d), CodecStatus::UnknownId);  // typed decoder, wrong type

  f = good;
  f.len = 32;
  EXPECT_EQ(codec.decode(f, s), CodecStatus::WrongLength);
  f = good;
  f.fd = false;
  f.brs = false;
  f.len = 8;
  EXPECT_EQ(codec.decode(f, m), CodecStatus::WrongLength);

  for (std::size_t byte : {0u, 5u, 20u, 47u}) {
    f = good;
    f.data[byte] ^= 0x10;
    EXPECT_EQ(codec.decode(f, s), CodecStatus::BadCheck) << byte;
  }

  CanFrame e;
  e.error = true;
  e.id = 0x004;
  e.len = 8;
  EXPECT_EQ(codec.decode(e, m), CodecStatus::ErrorFrame);
  EXPECT_EQ(codec.decode(e, s), CodecStatus::ErrorFrame);
}

TEST(DriversCodec, NonFiniteAndOutOfRange) {
  const FrameCodec codec;
  CanFrame f;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();

  // encoder refuses and leaves `out` alone
  CanFrame untouched;
  IdentifiedParams p = params();
  p.Q = std::numeric_limits<double>::infinity();
  EXPECT_EQ(codec.encode(p, untouched), CodecStatus::NonFinite);
  EXPECT_EQ(untouched.len, 0);
  p = params();
  p.kn_N_per_m = 1e300;  // finite, but no float32
  EXPECT_EQ(codec.encode(p, f), CodecStatus::NonFinite);
  CapacitanceSample s = sample();
  s.C_fF[3] = std::nan("");
  EXPECT_EQ(codec.encode(s, f), CodecStatus::NonFinite);
  s = sample();
  s.C_fF[3] = 1e6;  // 1 nF at 1 zF per count saturates int32
  EXPECT_EQ(codec.encode(s, f), CodecStatus::OutOfRange);
  DriveVoltages d = drive();
  d.V[5] = 50.01;
  EXPECT_EQ(codec.encode(d, f), CodecStatus::OutOfRange);
  d.V[5] = -50.0;
  EXPECT_EQ(codec.encode(d, f), CodecStatus::Ok);  // at the limit
  d = drive();
  d.mode = static_cast<DriveMode>(9);
  EXPECT_EQ(codec.encode(d, f), CodecStatus::OutOfRange);
  Command c = command();
  c.arg[0] = nan;
  EXPECT_EQ(codec.encode(c, f), CodecStatus::NonFinite);
  c = command();
  c.code = static_cast<CommandCode>(0);
  EXPECT_EQ(codec.encode(c, f), CodecStatus::OutOfRange);

  // decoder: values that pass the CRC but are not acceptable
  ASSERT_EQ(codec.encode(params(), f), CodecStatus::Ok);
  IdentifiedParams pd;
  EXPECT_EQ(codec.decode(poke_f32(f, 8, nan), pd), CodecStatus::NonFinite);
  EXPECT_EQ(codec.decode(poke_f32(f, 16, inf), pd), CodecStatus::NonFinite);
  ASSERT_EQ(codec.encode(angle(), f), CodecStatus::Ok);
  AngleOutput ad;
  EXPECT_EQ(codec.decode(poke_f32(f, 12, nan), ad), CodecStatus::NonFinite);
  ASSERT_EQ(codec.encode(command(), f), CodecStatus::Ok);
  Command cd;
  EXPECT_EQ(codec.decode(poke_f32(f, 4, -inf), cd), CodecStatus::NonFinite);
  EXPECT_EQ(codec.decode(poke(f, 1, 0), cd), CodecStatus::OutOfRange);
  EXPECT_EQ(codec.decode(poke(f, 1, 8), cd), CodecStatus::OutOfRange);
  ASSERT_EQ(codec.encode(status(), f), CodecStatus::Ok);
  StatusReport sd;
  EXPECT_EQ(codec.decode(poke(f, 1, 5), sd), CodecStatus::OutOfRange);
  ASSERT_EQ(codec.encode(drive(), f), CodecStatus::Ok);
  DriveVoltages dd;
  EXPECT_EQ(codec.decode(poke(f, 4, 4), dd), CodecStatus::OutOfRange);  // mode
  EXPECT_EQ(codec.decode(poke(f, 11, 0x7F), dd), CodecStatus::OutOfRange);  // V[0] ~ +2147 V
  // a receiver with a tighter limit than the sender rejects the frame
  BusConfig tight;
  tight.voltage_limit_V = 4.0;
  EXPECT_EQ(FrameCodec(tight).decode(f, dd), CodecStatus::OutOfRange);
}

TEST(DriversCodec, ElectrodeMapAndScaling) {
  BusConfig cfg;
  cfg.sense_map = {7, 6, 5, 4, 3, 2, 1, 0};
  cfg.drive_map = {4, 5, 6, 7, 0, 1, 2, 3};
  cfg.capacitance_lsb_fF = 1e-3;
  cfg.capacitance_offset_fF = 10.0;
  cfg.voltage_lsb_V = 1e-3;
  const FrameCodec codec(cfg);
  CapacitanceSample s;
  for (int k = 0; k < 8; ++k) s.C_fF[k] = 10.0 + 0.001 * (k + 1);  // raw = k + 1
  CanFrame f;
  ASSERT_EQ(codec.encode(s, f), CodecStatus::Ok);
  // wire slot 0 carries electrode 7 (raw 8), slot 7 electrode 0 (raw 1)
  EXPECT_EQ(f.data[12], 8);
  EXPECT_EQ(f.data[12 + 4 * 7], 1);
  CapacitanceSample back;
  ASSERT_EQ(codec.decode(f, back), CodecStatus::Ok);
  for (int k = 0; k < 8; ++k) EXPECT_NEAR(back.C_fF[k], s.C_fF[k], 1e-12);

  DriveVoltages d;
  for (int k = 0; k < 8; ++k) d.V[k] = 0.001 * (k + 1);
  ASSERT_EQ(codec.encode(d, f), CodecStatus::Ok);
  EXPECT_EQ(f.data[8], 5);          // slot 0 = electrode 4 (y1)
  EXPECT_EQ(f.data[8 + 4 * 4], 1);  // slot 4 = electrode 0 (x1)
  DriveVoltages dback;
  ASSERT_EQ(codec.decode(f, dback), CodecStatus::Ok);
  for (int k = 0; k < 8; ++k) EXPECT_NEAR(dback.V[k], d.V[k], 1e-12);
}

TEST(DriversCodec, ExtendedIdsAndClassicBitRate) {
  BusConfig cfg;
  cfg.extended_ids = true;
  cfg.brs = false;
  cfg.ids.sample = 0x18FF1234;
  const FrameCodec codec(cfg);
  CanFrame f;
  ASSERT_EQ(codec.encode(sample(), f), CodecStatus::Ok);
  EXPECT_TRUE(f.extended);
  EXPECT_FALSE(f.brs);
  EXPECT_EQ(f.id, 0x18FF1234u);
  CapacitanceSample s;
  EXPECT_EQ(codec.decode(f, s), CodecStatus::Ok);
  f.extended = false;
  f.id = 0x120;  // the 11-bit default means nothing here
  EXPECT_EQ(codec.decode(f, s), CodecStatus::UnknownId);
}

TEST(DriversCodec, RandomFramesNeverCrash) {
  const FrameCodec codec;
  std::mt19937 rng(12345);
  const std::uint32_t ids[] = {0x050, 0x110, 0x120, 0x200, 0x210, 0x220, 0x7FF};
  std::size_t ok = 0, other = 0;
  for (int i = 0; i < 20000; ++i) {
    CanFrame f;
    f.id = ids[rng() % 7];
    f.fd = rng() % 4 != 0;
    f.len = f.fd ? fd_length_for_dlc(rng() % 16) : rng() % 9;
    for (auto& b : f.data) b = static_cast<std::uint8_t>(rng());
    if (rng() % 2) seal(f);  // half with a valid check, to reach the field checks
    Message m;
    const CodecStatus s = codec.decode(f, m);
    (s == CodecStatus::Ok ? ok : other) += 1;
    if (s == CodecStatus::Ok) {  // what decodes re-encodes to a frame that decodes
      CanFrame g;
      if (codec.encode(m, g) == CodecStatus::Ok) {
        Message m2;
        EXPECT_EQ(codec.decode(g, m2), CodecStatus::Ok);
      }
    }
  }
  EXPECT_GT(ok, 0u);
  EXPECT_GT(other, 0u);
}
