// drivers/: CAN frames and FD lengths, the frame codec, [bus] configuration, sequence
// tracking, candump logs, cannelloni framing and the UDP bus (on in-process sockets).
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <sstream>

#include "gyro/bus/bus_config.hpp"
#include "gyro/bus/can_frame.hpp"
#include "gyro/bus/candump.hpp"
#include "gyro/bus/cannelloni.hpp"
#include "gyro/bus/codec.hpp"
#include "gyro/bus/sequence.hpp"
#include "gyro/bus/udp_bus.hpp"
#include "gyro/params/config_file.hpp"

using namespace gyro::bus;
using namespace std::chrono_literals;

namespace {

std::vector<std::uint8_t> bytes(std::initializer_list<int> b) {
  std::vector<std::uint8_t> v;
  for (int x : b) v.push_back(static_cast<std::uint8_t>(x));
  return v;
}

CapacitanceSample sample() {
  CapacitanceSample s;
  s.seq = 65534;
  s.device_time_ns = 0x0123456789ABCDEFull;
  s.status = kSampleOverrange;
  for (int k = 0; k < 8; ++k) s.C_fF[k] = 10.6 + 0.0123456 * k - (k % 2 ? 0.5 : 0.0);
  return s;
}
DriveVoltages drive() {
  DriveVoltages d;
  d.seq = 7;
  d.answers_seq = 65534;
  d.mode = DriveMode::Operate;
  for (int k = 0; k < 8; ++k) d.V[k] = 4.2 + 0.001234 * k * (k % 2 ? -1 : 1);
  return d;
}
StatusReport status() {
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
IdentifiedParams params() { return {3, kParamsValid, 0.1 * 1.73, 1.73, 0.1745, 20000.0}; }
AngleOutput angle() { return {9, kAngleValid, 5'000'000'000ull, -1.2345, -1.2346, 1e-7, 2e-10}; }
Command command() {
  Command c;
  c.seq = 42;
  c.code = CommandCode::SetRotationProfile;
  c.arg_u8 = 1;
  c.arg = {0.5, 2.0, 10.0};
  return c;
}

// Rewrites one byte of a frame and re-seals its CRC (to reach the checks behind it).
CanFrame poke(CanFrame f, std::size_t at, std::uint8_t v) {
  f.data[at] = v;
  seal(f);
  return f;
}
CanFrame poke_f32(CanFrame f, std::size_t at, float v) {
  std::uint32_t u;
  std::memcpy(&u, &v, 4);
  for (int i = 0; i < 4; ++i) f.data[at + i] = static_cast<std::uint8_t>(u >> (8 * i));
  seal(f);
  return f;
}

}  // namespace

// --- CanFrame ----------------------------------------------------------------------------

TEST(DriversCanFrame, FdLengthRules) {
  const std::vector<int> valid = {0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64};
  for (int n = 0; n <= 70; ++n) {
    const bool want = std::find(valid.begin(), valid.end(), n) != valid.end();
    EXPECT_EQ(is_valid_fd_length(n), want) << n;
  }
  for (std::uint8_t dlc = 0; dlc < 16; ++dlc) {
    EXPECT_EQ(fd_length_for_dlc(dlc), valid[dlc]);
    EXPECT_EQ(fd_dlc_for_length(valid[dlc]), dlc);
  }
  EXPECT_EQ(fd_round_up_length(9), 12);
  EXPECT_EQ(fd_round_up_length(33), 48);
  EXPECT_EQ(fd_round_up_length(64), 64);
  EXPECT_EQ(fd_round_up_length(65), 64);
}

TEST(DriversCanFrame, Validity) {
  CanFrame f;
  f.id = 0x7FF;
  f.len = 8;
  EXPECT_TRUE(f.valid());
  f.len = 9;
  EXPECT_FALSE(f.valid());  // classic: at most 8
  f.fd = true;
  EXPECT_FALSE(f.valid());  // 9 is no FD length
  f.len = 12;
  EXPECT_TRUE(f.valid());
  f.rtr = true;
  EXPECT_FALSE(f.valid());  // no remote request in FD
  f.rtr = false;
  f.id = 0x800;
  EXPECT_FALSE(f.valid());  // beyond 11 bits
  f.extended = true;
  EXPECT_TRUE(f.valid());
  f.id = 0x20000000;
  EXPECT_FALSE(f.valid());  // beyond 29 bits
  CanFrame c;
  c.brs = true;
  EXPECT_FALSE(c.valid());  // BRS only on FD
}

TEST(DriversCanFrame, LinuxCanIdRoundTrip) {
  CanFrame f;
  f.id = 0x1ABCDEF0;
  f.extended = true;
  EXPECT_EQ(f.linux_can_id(), 0x9ABCDEF0u);
  CanFrame g;
  g.set_linux_can_id(0x9ABCDEF0u);
  EXPECT_TRUE(g.extended);
  EXPECT_EQ(g.id, 0x1ABCDEF0u);
  g.set_linux_can_id(0x40000123u);
  EXPECT_TRUE(g.rtr);
  EXPECT_FALSE(g.extended);
  EXPECT_EQ(g.id, 0x123u);
  g.set_linux_can_id(0x20000004u);
  EXPECT_TRUE(g.error);
  EXPECT_EQ(g.id, 4u);
  EXPECT_EQ(g.linux_can_id(), 0x20000004u);
}

TEST(DriversCanFrame, EqualityIgnoresPadding) {
  auto a = make_fd_frame(0x120, bytes({1, 2, 3}));
  auto b = a;
  b.data[10] = 99;
  EXPECT_EQ(a, b);
  b.data[2] = 4;
  EXPECT_NE(a, b);
}

// --- codec -------------------------------------------------------------------------------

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

// --- [bus] configuration -------------------------------------------------------------------

TEST(DriversBusConfig, DefaultsWithoutBusTable) {
  const BusConfig c = parse_bus_config("[device]\nm_kg = 1e-9\n", "x.toml");
  EXPECT_EQ(c.transport, "udp");
  EXPECT_EQ(c.ids.sample, 0x120u);
  EXPECT_EQ(c.udp_ports.size(), 2u);
}

TEST(DriversBusConfig, ReadsEveryKey) {
  const BusConfig c = parse_bus_config(R"(
[bus]
transport = "socketcan"
interface = "can1"
udp_host = "127.0.0.2"
udp_ports = [40000, 40001, 40002]
extended_ids = true
brs = false
command_id = 0x18000050
drive_id = 0x18000110
sample_id = 0x18000120
status_id = 0x18000200
params_id = 0x18000210
angle_id = 0x18000220
capacitance_lsb_fF = 1e-3
capacitance_offset_fF = 1000.0
voltage_lsb_V = 0.0005
voltage_limit_V = 100
sense_map = [1, 0, 3, 2, 5, 4, 7, 6]
drive_map = [0, 1, 2, 3, 7, 6, 5, 4]
)", "board.toml");
  EXPECT_EQ(c.transport, "socketcan");
  EXPECT_EQ(c.interface, "can1");
  EXPECT_EQ(c.udp_host, "127.0.0.2");
  EXPECT_EQ(c.udp_ports, (std::vector<std::uint16_t>{40000, 40001, 40002}));
  EXPECT_TRUE(c.extended_ids);
  EXPECT_FALSE(c.brs);
  EXPECT_EQ(c.ids.command, 0x18000050u);
  EXPECT_EQ(c.ids.angle, 0x18000220u);
  EXPECT_EQ(c.capacitance_lsb_fF, 1e-3);
  EXPECT_EQ(c.capacitance_offset_fF, 1000.0);
  EXPECT_EQ(c.voltage_lsb_V, 0.0005);
  EXPECT_EQ(c.voltage_limit_V, 100.0);
  EXPECT_EQ(c.sense_map[0], 1);
  EXPECT_EQ(c.drive_map[4], 7);
}

TEST(DriversBusConfig, BadInputNamesFileLineAndKey) {
  auto fails = [](const std::string& body, const std::string& want) {
    try {
      parse_bus_config("[bus]\n" + body, "b.toml");
      ADD_FAILURE() << "accepted: " << body;
    } catch (const gyro::ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(want), std::string::npos)
          << e.what() << " (wanted '" << want << "')";
    }
  };
  fails("sample_idd = 0x120\n", "b.toml:2: bus.sample_idd: unknown key");
  fails("sample_id = 0x800\n", "b.toml:2: bus.sample_id: must be an integer in 0..2047");
  fails("sample_id = 1.5\n", "bus.sample_id: must be an integer");
  fails("sample_id = 0x110\n", "bus.sample_id: duplicate frame ID");
  fails("brs = \"yes\"\n", "bus.brs: must be true or false");
  fails("transport = \"serial\"\n", "bus.transport: must be \"udp\" or \"socketcan\"");
  fails("voltage_lsb_V = 0\n", "bus.voltage_lsb_V: must be > 0");
  fails("voltage_lsb_V = 1e-9\n", "bus.voltage_limit_V: exceeds the int32 range");
  fails("sense_map = [0, 1, 2, 3, 4, 5, 6]\n", "b.toml:2: bus.sense_map: must list 8");
  fails("drive_map = [0, 1, 2, 3, 4, 5, 6, 6]\n", "bus.drive_map: must be a permutation");
  fails("drive_map = [0, 1, 2, 3, 4, 5, 6, \"7\"]\n", "bus.drive_map: elements must be integers");
  fails("udp_ports = [47000]\n", "bus.udp_ports: needs at least two ports");
  fails("udp_ports = [47000, 47000]\n", "bus.udp_ports: duplicate port 47000");
  fails("udp_ports = [47000, 70000]\n", "bus.udp_ports: ports must be in 1..65535");
  fails("sample_id = \n", "b.toml:2:");  // TOML syntax error
  try {
    parse_bus_config("bus = 3\n", "c.toml");
    ADD_FAILURE();
  } catch (const gyro::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("c.toml:1: bus: must be a table"), std::string::npos)
        << e.what();
  }
  EXPECT_THROW(load_bus_config("/nonexistent/bus.toml"), gyro::ConfigError);
}

// --- sequence tracking ---------------------------------------------------------------------

TEST(DriversSequence, InOrderAcrossWraparound) {
  SequenceTracker t(8);
  EXPECT_EQ(t.update(253), SeqEvent::First);
  for (std::uint32_t s : {254u, 255u, 0u, 1u, 2u}) EXPECT_EQ(t.update(s), SeqEvent::InOrder) << s;
  EXPECT_EQ(t.stats().lost, 0u);
  EXPECT_EQ(t.stats().in_order, 5u);
  EXPECT_EQ(t.expected(), 3u);

  SequenceTracker w(16);
  w.update(65535);
  EXPECT_EQ(w.update(0), SeqEvent::InOrder);
  EXPECT_EQ(w.update(65536 + 1), SeqEvent::InOrder);  // high bits ignored
}

TEST(DriversSequence, LostThenReorderedThenDuplicate) {
  SequenceTracker t(8);
  t.update(1);
  t.update(2);
  EXPECT_EQ(t.update(5), SeqEvent::Gap);
  EXPECT_EQ(t.last_gap(), 2u);
  EXPECT_EQ(t.stats().lost, 2u);
  EXPECT_EQ(t.update(3), SeqEvent::Reordered);  // late, fills a gap
  EXPECT_EQ(t.stats().lost, 1u);
  EXPECT_EQ(t.stats().reordered, 1u);
  EXPECT_EQ(t.update(3), SeqEvent::Duplicate);
  EXPECT_EQ(t.update(5), SeqEvent::Duplicate);
  EXPECT_EQ(t.update(2), SeqEvent::Duplicate);
  EXPECT_EQ(t.update(6), SeqEvent::InOrder);
  EXPECT_EQ(t.stats().duplicates, 3u);
  EXPECT_EQ(t.stats().lost, 1u);  // 4 never came
  EXPECT_EQ(t.stats().received, 8u);
}

TEST(DriversSequence, GapAcrossWraparoundAndTooOld) {
  SequenceTracker t(8);
  t.update(250);
  EXPECT_EQ(t.update(3), SeqEvent::Gap);  // 251..255, 0..2 missing
  EXPECT_EQ(t.stats().lost, 8u);
  EXPECT_EQ(t.update(255), SeqEvent::Reordered);
  EXPECT_EQ(t.stats().lost, 7u);
  // beyond the window: too old, loss stays counted
  SequenceTracker u(16);
  u.update(1000);
  EXPECT_EQ(u.update(1100), SeqEvent::Gap);
  EXPECT_EQ(u.stats().lost, 99u);
  EXPECT_EQ(u.update(1010), SeqEvent::TooOld);
  EXPECT_EQ(u.update(1090), SeqEvent::Reordered);
  EXPECT_EQ(u.stats().lost, 98u);
  // numbers from before the first one are not "reordered"
  SequenceTracker v(16);
  v.update(500);
  EXPECT_EQ(v.update(499), SeqEvent::TooOld);
  EXPECT_EQ(v.stats().lost, 0u);
  // half the range back on an 8-bit counter counts as behind, not a 128-frame gap
  SequenceTracker x(8);
  x.update(0);
  EXPECT_EQ(x.update(128), SeqEvent::TooOld);
  EXPECT_EQ(x.update(127), SeqEvent::Gap);
  EXPECT_EQ(x.stats().lost, 126u);
  x.reset();
  EXPECT_FALSE(x.started());
  EXPECT_EQ(x.stats().received, 0u);
}

TEST(DriversSequence, LongRandomisedRunAddsUp) {
  // a sender emitting 0..N-1 on a 16-bit counter through a channel that drops, duplicates
  // and swaps neighbours: every counter matches the channel's own bookkeeping.
  std::mt19937 rng(7);
  SequenceTracker t(16);
  std::uint64_t dropped = 0, duplicated = 0, swapped = 0, delivered = 0;
  std::vector<std::uint32_t> out;
  const std::uint32_t N = 200000;
  for (std::uint32_t s = 0; s < N; ++s) {
    const unsigned r = rng() % 1000;
    if (r < 5 && s > 0 && s + 1 < N) { ++dropped; continue; }
    out.push_back(s & 0xFFFF);
    if (r >= 5 && r < 8) { out.push_back(s & 0xFFFF); ++duplicated; }
  }
  for (std::size_t i = 1; i + 2 < out.size(); i += 2)
    if (rng() % 1000 < 4 && out[i] != out[i + 1] && out[i + 1] != out[i + 2] &&
        out[i - 1] != out[i]) {
      std::swap(out[i], out[i + 1]);
      ++swapped;
    }
  for (auto s : out) { t.update(s); ++delivered; }
  EXPECT_EQ(t.stats().received, delivered);
  EXPECT_EQ(t.stats().lost, dropped);
  EXPECT_EQ(t.stats().duplicates, duplicated);
  EXPECT_EQ(t.stats().reordered, swapped);
  EXPECT_EQ(t.stats().too_old, 0u);
}

// --- candump logs ----------------------------------------------------------------------

TEST(DriversCandump, FormatsLikeCandump) {
  LogRecord r;
  r.time_us = 1699999999123456;
  r.interface = "vcan0";
  r.frame = make_classic_frame(0x123, bytes({0xDE, 0xAD, 0xBE, 0xEF}));
  EXPECT_EQ(format_candump_line(r), "(1699999999.123456) vcan0 123#DEADBEEF");
  r.frame = make_fd_frame(0x123, bytes({0xDE, 0xAD, 0xBE, 0xEF}));
  EXPECT_EQ(format_candump_line(r), "(1699999999.123456) vcan0 123##1DEADBEEF");
  r.frame.brs = false;
  r.frame.esi = true;
  EXPECT_EQ(format_candump_frame(r.frame), "123##2DEADBEEF");
  r.frame = make_classic_frame(0x1234567, bytes({}), true);
  EXPECT_EQ(format_candump_frame(r.frame), "01234567#");
  r.frame.rtr = true;
  r.frame.len = 3;
  EXPECT_EQ(format_candump_frame(r.frame), "01234567#R3");
  CanFrame e;
  e.error = true;
  e.id = 0x004;
  e.len = 8;
  e.data[1] = 0x04;
  EXPECT_EQ(format_candump_frame(e), "20000004#0004000000000000");
  r.time_us = 5;
  r.frame = make_classic_frame(0x7FF, bytes({1}));
  EXPECT_EQ(format_candump_line(r), "(0000000000.000005) vcan0 7FF#01");
}

TEST(DriversCandump, ParsesEveryKind) {
  LogRecord r;
  std::string why;
  ASSERT_TRUE(parse_candump_line("(1699999999.123456) vcan0 123#DEADBEEF", r, why)) << why;
  EXPECT_EQ(r.time_us, 1699999999123456);
  EXPECT_EQ(r.interface, "vcan0");
  EXPECT_EQ(r.frame, make_classic_frame(0x123, bytes({0xDE, 0xAD, 0xBE, 0xEF})));
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 123##1DEADBEEF", r, why)) << why;
  EXPECT_EQ(r.frame, make_fd_frame(0x123, bytes({0xDE, 0xAD, 0xBE, 0xEF})));
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 123##5", r, why)) << why;  // FDF|BRS, empty
  EXPECT_TRUE(r.frame.fd && r.frame.brs && r.frame.len == 0);
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 1abcdef0#de.ad.be.ef R", r, why)) << why;
  EXPECT_TRUE(r.frame.extended);
  EXPECT_EQ(r.frame.id, 0x1ABCDEF0u);
  EXPECT_EQ(r.frame.len, 4);
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 123#R", r, why)) << why;
  EXPECT_TRUE(r.frame.rtr);
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 20000080#0000000000000000", r, why)) << why;
  EXPECT_TRUE(r.frame.error);
  EXPECT_EQ(r.frame.id, 0x80u);
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 123#1122334455667788_C", r, why)) << why;
  EXPECT_EQ(r.frame.len, 8);
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 123#", r, why)) << why;
  EXPECT_EQ(r.frame.len, 0);
}

TEST(DriversCandump, RejectsMalformedFrames) {
  const std::pair<const char*, const char*> bad[] = {
      {"1699999999.123456) vcan0 123#00", "expected '('"},
      {"(1699999999.123456 vcan0 123#00", "not closed"},
      {"(1699999999.12345) vcan0 123#00", "6 digits"},
      {"(16999x9999.123456) vcan0 123#00", "non-digit"},
      {"(1.000000) vcan0", "interface frame"},
      {"(1.000000) vcan0 12#00", "3 (11-bit) or 8 (29-bit)"},
      {"(1.000000) vcan0 800#00", "above 7FF"},
      {"(1.000000) vcan0 G23#00", "bad hex in CAN ID"},
      {"(1.000000) vcan0 123-00", "no '#'"},
      {"(1.000000) vcan0 123#0", "odd number"},
      {"(1.000000) vcan0 123#0G", "bad data hex"},
      {"(1.000000) vcan0 123#112233445566778899", "more than 8"},
      {"(1.000000) vcan0 123##1" "00112233445566778899AABBCC", "CAN FD length 13"},
      {"(1.000000) vcan0 123##", "flags hex digit"},
      {"(1.000000) vcan0 123#R9", "remote request length"},
      {"(1.000000) vcan0 123#00 extra", "unexpected text"},
      {"(1.000000) vcan0 123#1122_9", "DLC suffix only follows 8"},
      {"(1.000000) vcan0 A0000000#00", "error frame ID with EFF/RTR"},
      {"(1.000000) vcan0 60000001#00", "error frame ID with EFF/RTR"},
      {"(1.000000) vcan0 20000004##100", "error frames are not CAN FD"},
  };
  for (const auto& [line, want] : bad) {
    LogRecord r;
    std::string why;
    EXPECT_FALSE(parse_candump_line(line, r, why)) << line;
    EXPECT_NE(why.find(want), std::string::npos) << line << " -> " << why;
  }
}

TEST(DriversCandump, WriterReaderRoundTripOfProjectFrames) {
  const FrameCodec codec;
  std::ostringstream os;
  std::vector<LogRecord> written;
  {
    CandumpWriter w(os, 1);
    CanFrame f;
    const Message msgs[] = {sample(), drive(), status(), params(), angle(), command()};
    std::int64_t t = 1700000000000000;
    for (int rep = 0; rep < 50; ++rep)
      for (const auto& m : msgs) {
        ASSERT_EQ(codec.encode(m, f), CodecStatus::Ok);
        LogRecord r{t += 37, "vcan0", f};
        ASSERT_TRUE(w.write(r));
        written.push_back(r);
      }
    EXPECT_EQ(w.lines(), 300u);
  }
  std::istringstream is(os.str());
  const LogReadResult res = read_candump(is);
  ASSERT_TRUE(res.ok()) << res.errors.front().message;
  ASSERT_EQ(res.records.size(), written.size());
  for (std::size_t i = 0; i < written.size(); ++i) {
    EXPECT_EQ(res.records[i].time_us, written[i].time_us);
    EXPECT_EQ(res.records[i].frame, written[i].frame);
    Message m;
    EXPECT_EQ(codec.decode(res.records[i].frame, m), CodecStatus::Ok);
  }
}

TEST(DriversCandump, ReaderReportsLineNumbersAndKeepsGoodFrames) {
  std::istringstream is(
      "(1.000001) vcan0 123#01\n"
      "\n"
      "(1.000002) vcan0 123#0G\r\n"
      "(1.000003) vcan0 124##1DEADBEEF\r\n"
      "garbage\n"
      "(1.000004) vcan0 125#02\n"
      "(1.000005) vcan0 126##1DEADB");  // truncated final line (odd digits, no newline)
  const LogReadResult res = read_candump(is);
  EXPECT_EQ(res.lines, 7u);
  ASSERT_EQ(res.records.size(), 3u);
  EXPECT_EQ(res.records[0].frame.id, 0x123u);
  EXPECT_EQ(res.records[1].frame.id, 0x124u);
  EXPECT_EQ(res.records[2].frame.id, 0x125u);
  ASSERT_EQ(res.errors.size(), 3u);
  EXPECT_EQ(res.errors[0].line, 3u);
  EXPECT_NE(res.errors[0].message.find("line 3: bad data hex"), std::string::npos)
      << res.errors[0].message;
  EXPECT_EQ(res.errors[1].line, 5u);
  EXPECT_EQ(res.errors[2].line, 7u);
  EXPECT_NE(res.errors[2].message.find("line 7: truncated final line"), std::string::npos)
      << res.errors[2].message;

  // a final line without newline that parses is kept
  std::istringstream ok("(1.000001) vcan0 123#01");
  EXPECT_EQ(read_candump(ok).records.size(), 1u);
  const LogReadResult missing = read_candump_file("/nonexistent/x.log");
  ASSERT_EQ(missing.errors.size(), 1u);
  EXPECT_NE(missing.errors[0].message.find("cannot open"), std::string::npos);
}

// --- cannelloni framing --------------------------------------------------------------------

TEST(DriversCannelloni, EncodesTheV2Layout) {
  std::array<std::uint8_t, kCannelloniMaxFrameDatagram> buf{};
  auto classic = make_classic_frame(0x123, bytes({0xAA, 0xBB}));
  ASSERT_EQ(encode_cannelloni(classic, 7, buf), 12u);
  EXPECT_EQ(std::vector<std::uint8_t>(buf.begin(), buf.begin() + 12),
            bytes({2, 0, 7, 0, 1, 0x00, 0x00, 0x01, 0x23, 2, 0xAA, 0xBB}));
  auto fd = make_fd_frame(0x1ABCDEF0, bytes({1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12}), true);
  ASSERT_EQ(encode_cannelloni(fd, 255, buf), 5u + 6u + 12u);
  EXPECT_EQ(std::vector<std::uint8_t>(buf.begin(), buf.begin() + 11),
            bytes({2, 0, 255, 0, 1, 0x9A, 0xBC, 0xDE, 0xF0, 0x80 | 12, 0x01}));
  CanFrame rtr;
  rtr.id = 0x10;
  rtr.rtr = true;
  rtr.len = 4;
  ASSERT_EQ(encode_cannelloni(rtr, 0, buf), 10u);  // no data for remote requests
  EXPECT_EQ(buf[5], 0x40);
  CanFrame invalid;
  invalid.len = 9;
  EXPECT_EQ(encode_cannelloni(invalid, 0, buf), 0u);
  std::array<std::uint8_t, 8> small{};
  EXPECT_EQ(encode_cannelloni(classic, 0, small), 0u);
}

TEST(DriversCannelloni, DecodesAndRejects) {
  std::array<CanFrame, 4> out{};
  CannelloniDatagram info;
  // two frames in one datagram (what cannelloni itself sends under load)
  const auto two = bytes({2, 0, 9, 0, 2, 0, 0, 1, 0x23, 1, 0x55,            // classic
                          0x80, 0, 0, 0x42, 0x80 | 8, 0x03, 1, 2, 3, 4, 5, 6, 7, 8});  // FD
  ASSERT_EQ(decode_cannelloni(two, out, info), DatagramStatus::Ok);
  EXPECT_EQ(info.seq_no, 9);
  EXPECT_EQ(info.count, 2);
  EXPECT_EQ(info.stored, 2u);
  EXPECT_EQ(out[0], make_classic_frame(0x123, bytes({0x55})));
  EXPECT_TRUE(out[1].fd && out[1].extended && out[1].brs && out[1].esi);
  EXPECT_EQ(out[1].id, 0x42u);
  EXPECT_EQ(out[1].len, 8);
  // capacity smaller than the count: validated, first frames kept
  ASSERT_EQ(decode_cannelloni(two, std::span<CanFrame>(out.data(), 1), info), DatagramStatus::Ok);
  EXPECT_EQ(info.stored, 1u);

  for (std::size_t cut = 0; cut < two.size(); ++cut)
    EXPECT_EQ(decode_cannelloni({two.data(), cut}, out, info), DatagramStatus::Truncated) << cut;
  auto v1 = two;
  v1[0] = 1;
  EXPECT_EQ(decode_cannelloni(v1, out, info), DatagramStatus::BadVersion);
  auto ack = two;
  ack[1] = 1;
  EXPECT_EQ(decode_cannelloni(ack, out, info), DatagramStatus::BadVersion);
  auto trailing = two;
  trailing.push_back(0);
  EXPECT_EQ(decode_cannelloni(trailing, out, info), DatagramStatus::Trailing);
  auto badlen = bytes({2, 0, 0, 0, 1, 0, 0, 1, 0x23, 9, 1, 2, 3, 4, 5, 6, 7, 8, 9});
  EXPECT_EQ(decode_cannelloni(badlen, out, info), DatagramStatus::BadFrame);
  auto badfd = bytes({2, 0, 0, 0, 1, 0, 0, 1, 0x23, 0x80 | 13, 0});
  EXPECT_EQ(decode_cannelloni(badfd, out, info), DatagramStatus::BadFrame);
  EXPECT_EQ(info.stored, 0u);
  // empty DATA packet is well formed
  EXPECT_EQ(decode_cannelloni(bytes({2, 0, 0, 0, 0}), out, info), DatagramStatus::Ok);
  EXPECT_EQ(info.count, 0);
}

// --- UDP bus -----------------------------------------------------------------------------

namespace {

// A raw socket for writing arbitrary datagrams at a bus node.
struct RawSender {
  int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  ~RawSender() { ::close(fd); }
  void send(std::uint16_t port, const std::vector<std::uint8_t>& d) const {
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(::sendto(fd, d.data(), d.size(), 0, reinterpret_cast<sockaddr*>(&a), sizeof a),
              static_cast<ssize_t>(d.size()));
  }
};

}  // namespace

TEST(DriversUdpBus, RoundTripOfEveryFrameType) {
  std::string err;
  auto g = UdpBus::open_group(2, err);
  ASSERT_EQ(g.size(), 2u) << err;
  Transport& a = *g[0];
  Transport& b = *g[1];
  const FrameCodec codec;
  const Message msgs[] = {sample(), drive(), status(), params(), angle(), command()};
  for (const auto& m : msgs) {
    CanFrame f, got;
    ASSERT_EQ(codec.encode(m, f), CodecStatus::Ok);
    ASSERT_EQ(a.send(f), IoStatus::Ok) << a.last_error();
    std::int64_t t = 0;
    ASSERT_EQ(b.receive(got, 1s, &t), IoStatus::Ok);
    EXPECT_EQ(got, f);
    EXPECT_GT(t, 1600000000LL * 1000000000LL);  // wall-clock receive time
    Message back;
    EXPECT_EQ(codec.decode(got, back), CodecStatus::Ok);
    EXPECT_EQ(back.index(), m.index());
    // and the other way
    ASSERT_EQ(b.send(f), IoStatus::Ok);
    ASSERT_EQ(a.receive(got, 1s), IoStatus::Ok);
    EXPECT_EQ(got, f);
  }
  // classic, extended, RTR and error frames pass as well
  CanFrame rtr = make_classic_frame(0x1FFFFFFF, bytes({}), true);
  rtr.rtr = true;
  rtr.len = 2;
  CanFrame e;
  e.error = true;
  e.id = 0x40;
  e.len = 8;
  for (const CanFrame& f : {make_classic_frame(0x7FF, bytes({1, 2, 3})), rtr, e}) {
    CanFrame got;
    ASSERT_EQ(a.send(f), IoStatus::Ok);
    ASSERT_EQ(b.receive(got, 1s), IoStatus::Ok);
    EXPECT_EQ(got, f);
  }
  const TransportStats sa = a.stats(), sb = b.stats();
  EXPECT_EQ(sa.frames_sent, 9u);
  EXPECT_EQ(sb.frames_received, 9u);
  EXPECT_EQ(sa.frames_received, 6u);
  EXPECT_EQ(sb.bad_datagrams + sb.datagrams_lost + sb.send_errors + sb.receive_errors, 0u);
  EXPECT_NE(a.describe().find("udp 127.0.0.1:"), std::string::npos);
}

TEST(DriversUdpBus, EveryNodeSeesEveryOtherNodesFrames) {
  std::string err;
  auto g = UdpBus::open_group(3, err);
  ASSERT_EQ(g.size(), 3u) << err;
  for (std::size_t i = 0; i < 3; ++i) {
    ASSERT_EQ(g[i]->send(make_fd_frame(0x100 + i, bytes({int(i)}))), IoStatus::Ok);
  }
  for (std::size_t i = 0; i < 3; ++i) {
    std::vector<std::uint32_t> ids;
    CanFrame f;
    while (g[i]->receive(f, 20ms) == IoStatus::Ok) ids.push_back(f.id);
    std::sort(ids.begin(), ids.end());
    std::vector<std::uint32_t> want;
    for (std::size_t j = 0; j < 3; ++j)
      if (j != i) want.push_back(0x100 + j);  // not its own, as a CAN_RAW socket
    EXPECT_EQ(ids, want) << "node " << i;
  }
}

TEST(DriversUdpBus, TimeoutAndNonBlockingReceive) {
  std::string err;
  auto g = UdpBus::open_group(2, err);
  ASSERT_EQ(g.size(), 2u) << err;
  CanFrame f;
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(g[1]->receive(f, 0ns), IoStatus::Timeout);
  EXPECT_EQ(g[1]->receive(f, 10ms), IoStatus::Timeout);
  const auto dt = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(dt, 10ms);
  EXPECT_LT(dt, 500ms);
  ASSERT_EQ(g[0]->send(make_fd_frame(0x120, bytes({1}))), IoStatus::Ok);
  EXPECT_EQ(g[1]->receive(f, 0ns), IoStatus::Ok);  // already there: no wait needed
  CanFrame invalid;
  invalid.len = 9;
  EXPECT_EQ(g[0]->send(invalid), IoStatus::InvalidFrame);
  EXPECT_EQ(g[0]->stats().frames_sent, 1u);
}

TEST(DriversUdpBus, BadDatagramsAreCountedNotDelivered) {
  std::string err;
  auto g = UdpBus::open_group(2, err);
  ASSERT_EQ(g.size(), 2u) << err;
  UdpBus& rx = *g[1];
  RawSender raw;
  const auto good = bytes({2, 0, 0, 0, 1, 0, 0, 1, 0x23, 1, 0x55});
  raw.send(rx.local_port(), bytes({}));                           // empty: truncated
  raw.send(rx.local_port(), bytes({2, 0, 0}));                    // short header
  raw.send(rx.local_port(), bytes({2, 0, 0, 0, 1, 0, 0, 1}));     // frame cut short
  raw.send(rx.local_port(), bytes({1, 0, 0, 0, 1, 0, 0, 1, 0x23, 1, 0x55}));  // version 1
  raw.send(rx.local_port(), bytes({2, 0, 0, 0, 1, 0, 0, 1, 0x23, 12, 1, 2, 3, 4, 5, 6, 7, 8,
                                   9, 10, 11, 12}));               // classic len 12
  auto trailing = good;
  trailing.push_back(0xEE);
  raw.send(rx.local_port(), trailing);
  raw.send(rx.local_port(), good);
  CanFrame f;
  ASSERT_EQ(rx.receive(f, 1s), IoStatus::Ok);
  EXPECT_EQ(f, make_classic_frame(0x123, bytes({0x55})));
  EXPECT_EQ(rx.receive(f, 0ns), IoStatus::Timeout);
  const TransportStats s = rx.stats();
  EXPECT_EQ(s.bad_datagrams, 6u);
  EXPECT_EQ(s.bad_truncated, 3u);
  EXPECT_EQ(s.bad_version, 1u);
  EXPECT_EQ(s.bad_frame, 1u);
  EXPECT_EQ(s.bad_trailing, 1u);
  EXPECT_EQ(s.frames_received, 1u);
}

TEST(DriversUdpBus, DatagramCountersAndMultiFrameDatagrams) {
  std::string err;
  auto g = UdpBus::open_group(2, err);
  ASSERT_EQ(g.size(), 2u) << err;
  UdpBus& rx = *g[1];
  RawSender raw;
  for (int seq : {0, 1, 5, 3, 5}) {  // 2, 4 lost; 3 late; 5 repeated
    raw.send(rx.local_port(), bytes({2, 0, seq, 0, 2, 0, 0, 1, 0x23, 1, seq,  // two frames
                                     0, 0, 1, 0x24, 0}));
  }
  CanFrame f;
  int n = 0;
  while (rx.receive(f, 20ms) == IoStatus::Ok) ++n;
  EXPECT_EQ(n, 10);
  EXPECT_EQ(rx.stats().datagrams_lost, 2u);
}

TEST(DriversUdpBus, ConfiguredPortsAndBindErrors) {
  std::string err;
  // take two free ports, release them, then open a bus on them from a BusConfig; another
  // process may grab a released port in between, so try a few times
  std::uint16_t p0 = 0, p1 = 0;
  BusConfig cfg;
  std::unique_ptr<UdpBus> a, b;
  for (int attempt = 0; attempt < 5 && !(a && b); ++attempt) {
    {
      auto g = UdpBus::open_group(2, err);
      ASSERT_EQ(g.size(), 2u) << err;
      p0 = g[0]->local_port();
      p1 = g[1]->local_port();
    }
    cfg.udp_ports = {p0, p1};
    a = UdpBus::open(cfg, 0, err);
    b = a ? UdpBus::open(cfg, 1, err) : nullptr;
    if (!(a && b)) a.reset();
  }
  ASSERT_TRUE(a && b) << err;
  EXPECT_EQ(a->local_port(), p0);
  ASSERT_EQ(a->send(make_fd_frame(0x120, bytes({9}))), IoStatus::Ok);
  CanFrame f;
  ASSERT_EQ(b->receive(f, 1s), IoStatus::Ok);
  EXPECT_EQ(f.data[0], 9);

  auto clash = UdpBus::open(cfg, 0, err);  // port already bound
  EXPECT_FALSE(clash);
  EXPECT_NE(err.find("cannot bind 127.0.0.1:" + std::to_string(p0)), std::string::npos) << err;
  EXPECT_FALSE(UdpBus::open(cfg, 2, err));
  EXPECT_NE(err.find("node index 2"), std::string::npos) << err;
  UdpBusOptions o;
  o.host = "not-an-address";
  EXPECT_FALSE(UdpBus::open(o, err));
  EXPECT_NE(err.find("bad host address"), std::string::npos) << err;
}

TEST(DriversUdpBus, LockstepPingPongIsFastAndLossless) {
  // 5000 request/answer round trips in lockstep, counters checked at both ends.
  std::string err;
  auto g = UdpBus::open_group(2, err);
  ASSERT_EQ(g.size(), 2u) << err;
  const FrameCodec codec;
  SequenceTracker at_emulator(16), at_runner(16);
  CapacitanceSample s = sample();
  DriveVoltages d = drive();
  CanFrame f;
  for (int i = 0; i < 5000; ++i) {
    s.seq = static_cast<std::uint16_t>(i);
    ASSERT_EQ(codec.encode(s, f), CodecStatus::Ok);
    ASSERT_EQ(g[0]->send(f), IoStatus::Ok);
    ASSERT_EQ(g[1]->receive(f, 1s), IoStatus::Ok);
    CapacitanceSample got;
    ASSERT_EQ(codec.decode(f, got), CodecStatus::Ok);
    at_runner.update(got.seq);
    d.seq = static_cast<std::uint16_t>(i + 100);
    d.answers_seq = got.seq;
    ASSERT_EQ(codec.encode(d, f), CodecStatus::Ok);
    ASSERT_EQ(g[1]->send(f), IoStatus::Ok);
    ASSERT_EQ(g[0]->receive(f, 1s), IoStatus::Ok);
    DriveVoltages dg;
    ASSERT_EQ(codec.decode(f, dg), CodecStatus::Ok);
    EXPECT_EQ(dg.answers_seq, s.seq);
    at_emulator.update(dg.seq);
  }
  EXPECT_EQ(at_runner.stats().in_order, 4999u);
  EXPECT_EQ(at_emulator.stats().lost, 0u);
  EXPECT_EQ(g[0]->stats().datagrams_lost + g[1]->stats().datagrams_lost, 0u);
}

#include "gyro/bus/bitrate.hpp"

TEST(DriversBitrate, CanFdFrameTimes) {
  // 48 bytes at 1/8 Mbit/s: 31 us arbitration + (5+384+4+21)*1.25/8 us data = ~95.7 us.
  EXPECT_NEAR(gyro::bus::canfd_frame_time_s(48) * 1e6, 31 + 517.5 / 8, 1e-9);
  // The project's lockstep at 200 kHz (a sample and a drive frame a period) is ~38x what
  // a 1/8 Mbit/s CAN FD bus carries: only vcan (or the UDP bus) can.
  EXPECT_GT(gyro::bus::canfd_bus_load(2 * 200e3, 48), 30.0);
  // ... while a 5 kHz loop fits.
  EXPECT_LT(gyro::bus::canfd_bus_load(2 * 5e3, 48), 1.0);
  // A classic 8-byte-class short frame is faster than a long one.
  EXPECT_LT(gyro::bus::canfd_frame_time_s(8), gyro::bus::canfd_frame_time_s(64));
}
