// SocketCanBus on a real SocketCAN interface (vcan tier; label vcan).  Needs vcan0 up:
// run it through tests/vcan/vcan-tier.sh (natively where the kernel has vcan, else in
// the QEMU VM of tools/vcan/run-in-vm.sh).  Without the interface every test FAILS
// unless REQUIRE_VCAN=0 (then they skip).
//
// Environment: GYRO_VCAN_IFACE (default vcan0), GYRO_VCAN_OUTDIR (writable folder for the
// candump log; default /tmp), GYRO_VCAN_CANSEND_FRAME (a Command frame in cansend syntax
// built by an independent encoder, tests/vcan/mkframe.py; default: our own codec's).
//
// What vcan cannot show: error frames come from a CAN controller (bus errors, bus-off,
// ack errors, controller state); vcan has none.  The error-frame path (CAN_RAW_ERR_FILTER,
// delivery as CanFrame{error}, counting) is exercised by having a raw socket send a frame
// with CAN_ERR_FLAG set, which the CAN core routes to error-filter subscribers exactly
// as it routes a controller's.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <thread>

#include "gyro/bus/candump.hpp"
#include "gyro/bus/codec.hpp"
#include "gyro/bus/socketcan.hpp"

extern char** environ;

using namespace gyro::bus;
using namespace std::chrono_literals;

namespace {

std::string env_or(const char* name, const char* fallback) {
  const char* v = std::getenv(name);
  return (v && *v) ? std::string(v) : std::string(fallback);
}
const std::string kIface = env_or("GYRO_VCAN_IFACE", "vcan0");

std::int64_t realtime_ns() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return std::int64_t{ts.tv_sec} * 1000000000 + ts.tv_nsec;
}

// Opens the interface or fails (skips when REQUIRE_VCAN=0).
#define OPEN_OR_FAIL(var, ...)                                                    \
  std::string var##_err;                                                          \
  auto var = SocketCanBus::open(__VA_ARGS__, var##_err);                          \
  if (!var) {                                                                     \
    if (env_or("REQUIRE_VCAN", "1") == "0") GTEST_SKIP() << var##_err;            \
    FAIL() << var##_err << " (REQUIRE_VCAN=1: the vcan tier must run)";           \
  }

// Runs argv (PATH lookup) with stdout to `out_path` (or inherited when empty); returns
// the pid, or -1.
pid_t spawn(const std::vector<std::string>& argv, const std::string& out_path = {}) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  if (!out_path.empty())
    posix_spawn_file_actions_addopen(&fa, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = -1;
  const int r = posix_spawnp(&pid, args[0], &fa, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  return r == 0 ? pid : -1;
}
int wait_exit(pid_t pid) {
  int status = 0;
  if (waitpid(pid, &status, 0) != pid) return -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}
int run(const std::vector<std::string>& argv) {
  const pid_t pid = spawn(argv);
  return pid < 0 ? -1 : wait_exit(pid);
}

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// One frame of every project frame type, encoded by the project's codec.
std::vector<CanFrame> every_frame_type(const FrameCodec& codec) {
  CapacitanceSample s;
  s.seq = 65535;
  s.device_time_ns = 0x0123456789ABCDEFull;
  s.status = kSampleOverrange;
  for (int k = 0; k < 8; ++k) s.C_fF[k] = 100.0 + 1.5 * k - 0.25;
  DriveVoltages d;
  d.seq = 7;
  d.answers_seq = 65535;
  d.mode = DriveMode::Operate;
  for (int k = 0; k < 8; ++k) d.V[k] = (k % 2 ? -1.0 : 1.0) * (4.2 + 0.125 * k);
  StatusReport st;
  st.seq = 3;
  st.state = RunState::Trim;
  st.periods = 123456;
  st.frames_lost = 2;
  IdentifiedParams p;
  p.seq = 9;
  p.flags = kParamsValid | kParamsVerified;
  p.h_N_per_m = 12.5;
  p.kn_N_per_m = 125.0;
  p.alpha_rad = 0.1745;
  p.Q = 10000;
  AngleOutput a;
  a.seq = 200;
  a.flags = kAngleValid;
  a.device_time_ns = 10'000'000;
  a.phi_rad = -0.5;
  a.ideal_rad = -0.501;
  a.a_m = 1e-7;
  a.b_m = 1e-10;
  Command c;
  c.seq = 1;
  c.code = CommandCode::SetRotationProfile;
  c.arg_u8 = 1;
  c.arg = {0.5, 2.0, 100.0};
  std::vector<CanFrame> out;
  for (const Message& m : std::vector<Message>{s, d, st, p, a, c}) {
    CanFrame f;
    EXPECT_EQ(codec.encode(m, f), CodecStatus::Ok);
    out.push_back(f);
  }
  return out;
}

void drain(SocketCanBus& b) {
  CanFrame f;
  while (b.receive(f, 0ns) == IoStatus::Ok) {
  }
}

}  // namespace

TEST(SocketCanVcan, DescribeNamesTheInterface) {
  OPEN_OR_FAIL(bus, kIface, configured_ids(BusConfig{}));
  EXPECT_TRUE(bus->fd_capable());
  EXPECT_NE(bus->describe().find("socketcan " + kIface + " (CAN FD, 6 11-bit ID filter(s)"),
            std::string::npos)
      << bus->describe();
  std::cout << "  " << bus->describe() << "\n";
}

TEST(SocketCanVcan, RoundTripOfEveryFrameTypeWithKernelTimestamps) {
  const FrameCodec codec;
  OPEN_OR_FAIL(tx, kIface, std::vector<std::uint32_t>{});
  OPEN_OR_FAIL(rx, codec.config(), configured_ids(codec.config()));
  drain(*rx);
  const auto frames = every_frame_type(codec);
  ASSERT_EQ(frames.size(), 6U);
  for (const CanFrame& f : frames) {
    ASSERT_TRUE(f.fd);
    const std::int64_t before = realtime_ns();
    ASSERT_EQ(tx->send(f), IoStatus::Ok) << tx->last_error();
    CanFrame got;
    std::int64_t t_ns = -1;
    ASSERT_EQ(rx->receive(got, 2s, &t_ns), IoStatus::Ok) << rx->last_error();
    const std::int64_t after = realtime_ns();
    EXPECT_EQ(got, f);
    EXPECT_TRUE(got.brs);
    Message m;
    EXPECT_EQ(codec.decode(got, m), CodecStatus::Ok) << std::hex << got.id;
    // The kernel's receive time, between our send and our return from receive().
    EXPECT_GE(t_ns, before);
    EXPECT_LE(t_ns, after);
  }
  const TransportStats s = rx->stats();
  EXPECT_EQ(s.frames_received, 6U);
  EXPECT_EQ(s.bad_datagrams, 0U);
  EXPECT_EQ(s.rx_overflow, 0U);
  EXPECT_EQ(tx->stats().frames_sent, 6U);
  // A CAN_RAW socket does not see its own frames (default, as on the UDP bus).
  CanFrame own;
  EXPECT_EQ(tx->receive(own, 50ms), IoStatus::Timeout);
}

TEST(SocketCanVcan, FiltersDropForeignIds) {
  OPEN_OR_FAIL(tx, kIface, std::vector<std::uint32_t>{});
  OPEN_OR_FAIL(rx, kIface, std::vector<std::uint32_t>{0x120, 0x050});
  drain(*rx);
  const std::uint8_t b[8] = {1, 2, 3, 4, 5, 6, 7, 8};
  CanFrame rtr;
  rtr.id = 0x120;
  rtr.rtr = true;
  const std::vector<CanFrame> foreign = {
      make_fd_frame(0x121, b), make_fd_frame(0x7FF, b), make_classic_frame(0x000, b),
      make_fd_frame(0x120, b, /*extended=*/true),  // same number, 29-bit: foreign
      rtr};
  for (const CanFrame& f : foreign) ASSERT_EQ(tx->send(f), IoStatus::Ok) << tx->last_error();
  const CanFrame want1 = make_fd_frame(0x120, b);
  const CanFrame want2 = make_classic_frame(0x050, b);
  ASSERT_EQ(tx->send(want1), IoStatus::Ok);
  ASSERT_EQ(tx->send(want2), IoStatus::Ok);
  CanFrame got;
  ASSERT_EQ(rx->receive(got, 2s), IoStatus::Ok);
  EXPECT_EQ(got, want1);
  ASSERT_EQ(rx->receive(got, 2s), IoStatus::Ok);
  EXPECT_EQ(got, want2);
  EXPECT_EQ(rx->receive(got, 100ms), IoStatus::Timeout);
  EXPECT_EQ(rx->stats().frames_received, 2U);

  // 29-bit filters match 29-bit frames only.
  SocketCanOptions o29;
  o29.interface = kIface;
  o29.ids = {0x120};
  o29.extended_ids = true;
  OPEN_OR_FAIL(rx29, o29);
  ASSERT_EQ(tx->send(make_fd_frame(0x120, b)), IoStatus::Ok);
  ASSERT_EQ(tx->send(make_fd_frame(0x120, b, true)), IoStatus::Ok);
  ASSERT_EQ(rx29->receive(got, 2s), IoStatus::Ok);
  EXPECT_TRUE(got.extended);
  EXPECT_EQ(got.id, 0x120U);
  EXPECT_EQ(rx29->receive(got, 100ms), IoStatus::Timeout);
}

TEST(SocketCanVcan, ErrorFramesAreDeliveredAndCounted) {
  OPEN_OR_FAIL(tx, kIface, std::vector<std::uint32_t>{});
  OPEN_OR_FAIL(rx, kIface, std::vector<std::uint32_t>{0x120});  // filters do not apply
  SocketCanOptions quiet;
  quiet.interface = kIface;
  quiet.ids = {0x120};
  quiet.error_frames = false;
  OPEN_OR_FAIL(no_err, quiet);
  drain(*rx);
  drain(*no_err);
  CanFrame e;
  e.error = true;
  e.id = 0x040;  // CAN_ERR_BUSOFF
  e.len = 8;
  e.data[1] = 0x10;  // CAN_ERR_CRTL_RX_PASSIVE, as a controller would add
  ASSERT_EQ(tx->send(e), IoStatus::Ok) << tx->last_error();
  CanFrame got;
  std::int64_t t_ns = 0;
  ASSERT_EQ(rx->receive(got, 2s, &t_ns), IoStatus::Ok) << rx->last_error();
  EXPECT_TRUE(got.error);
  EXPECT_EQ(got.id, 0x040U);
  EXPECT_EQ(got.data[1], 0x10);
  EXPECT_EQ(rx->error_frames(), 1U);
  Message m;
  EXPECT_EQ(FrameCodec{}.decode(got, m), CodecStatus::ErrorFrame);
  EXPECT_EQ(no_err->receive(got, 100ms), IoStatus::Timeout);
  EXPECT_EQ(no_err->error_frames(), 0U);
}

TEST(SocketCanVcan, ReceiveQueueOverflowIsCounted) {
  OPEN_OR_FAIL(tx, kIface, std::vector<std::uint32_t>{});
  SocketCanOptions small;
  small.interface = kIface;
  small.ids = {0x120};
  small.receive_buffer_bytes = 4096;  // the kernel doubles it; a few frames fit
  OPEN_OR_FAIL(rx, small);
  const std::uint8_t b[64] = {};
  int sent = 0;
  for (int i = 0; i < 500; ++i)
    if (tx->send(make_fd_frame(0x120, b)) == IoStatus::Ok) ++sent;
  ASSERT_GT(sent, 100) << tx->last_error();
  drain(*rx);
  // The count rides on frames queued after the drops.
  ASSERT_EQ(tx->send(make_fd_frame(0x120, b)), IoStatus::Ok);
  CanFrame got;
  ASSERT_EQ(rx->receive(got, 2s), IoStatus::Ok);
  const TransportStats s = rx->stats();
  std::cout << "  sent " << sent + 1 << ", received " << s.frames_received << ", rx_overflow "
            << s.rx_overflow << "\n";
  EXPECT_GT(s.rx_overflow, 0U);
  EXPECT_EQ(s.frames_received + s.rx_overflow, static_cast<std::uint64_t>(sent) + 1);
}

TEST(SocketCanVcan, FdFrameOnClassicInterfaceIsRefusedClearly) {
  // vcan1 (made by the tier script) with a classic MTU, if present.
  const std::string classic = env_or("GYRO_VCAN_CLASSIC_IFACE", "");
  if (classic.empty()) GTEST_SKIP() << "GYRO_VCAN_CLASSIC_IFACE not set";
  OPEN_OR_FAIL(tx, classic, std::vector<std::uint32_t>{});
  EXPECT_FALSE(tx->fd_capable());
  const std::uint8_t b[12] = {};
  EXPECT_EQ(tx->send(make_fd_frame(0x120, b)), IoStatus::InvalidFrame);
  EXPECT_NE(tx->last_error().find("mtu 72"), std::string::npos) << tx->last_error();
  EXPECT_EQ(tx->send(make_classic_frame(0x120, {b, 8})), IoStatus::Ok) << tx->last_error();
}

// cansend (can-utils) puts a project frame on the bus; SocketCanBus receives it and the
// codec decodes it.  The frame text comes from an independent encoder when given.
TEST(SocketCanVcan, CansendToSocketCanBus) {
  const FrameCodec codec;
  OPEN_OR_FAIL(rx, codec.config(), configured_ids(codec.config()));
  drain(*rx);
  std::string text = env_or("GYRO_VCAN_CANSEND_FRAME", "");
  const bool independent = !text.empty();
  Command want;
  want.seq = 42;
  want.code = CommandCode::StartCalibration;
  want.arg_u8 = 1;
  want.arg = {0.5, -2.0, 1000.0};
  if (!independent) {
    CanFrame f;
    ASSERT_EQ(codec.encode(want, f), CodecStatus::Ok);
    text = format_candump_frame(f);
  }
  std::cout << "  cansend " << kIface << " " << text << (independent ? "  (mkframe.py)" : "")
            << "\n";
  ASSERT_EQ(run({"cansend", kIface, text}), 0);
  CanFrame got;
  ASSERT_EQ(rx->receive(got, 2s), IoStatus::Ok) << rx->last_error();
  EXPECT_TRUE(got.fd);
  EXPECT_TRUE(got.brs);
  Command c;
  ASSERT_EQ(codec.decode(got, c), CodecStatus::Ok);
  EXPECT_EQ(c.seq, want.seq);
  EXPECT_EQ(c.code, want.code);
  EXPECT_EQ(c.arg_u8, want.arg_u8);
  for (int k = 0; k < 3; ++k) EXPECT_FLOAT_EQ(static_cast<float>(c.arg[k]), static_cast<float>(want.arg[k]));
}

// SocketCanBus sends; `candump -L` records; read_candump_file parses the log back to the
// same frames, and candump's timestamps are the kernel timestamps our receiver saw.
TEST(SocketCanVcan, SocketCanBusToCandumpLog) {
  const FrameCodec codec;
  OPEN_OR_FAIL(tx, kIface, std::vector<std::uint32_t>{});
  OPEN_OR_FAIL(rx, kIface, std::vector<std::uint32_t>{});
  const std::string log = env_or("GYRO_VCAN_OUTDIR", "/tmp") + "/socketcan_to_candump.log";
  const pid_t dump = spawn({"candump", "-L", kIface}, log);
  ASSERT_GT(dump, 0);
  // Wait until candump listens: probe frames until one shows up in its log.
  const std::uint8_t probe_b[1] = {0xAA};
  const CanFrame probe = make_classic_frame(0x7F0, probe_b);
  bool up = false;
  for (int i = 0; i < 100 && !up; ++i) {
    ASSERT_EQ(tx->send(probe), IoStatus::Ok);
    std::this_thread::sleep_for(50ms);
    up = slurp(log).find("7F0#AA") != std::string::npos;
  }
  ASSERT_TRUE(up) << "candump never logged a probe frame";
  drain(*rx);
  const auto frames = every_frame_type(codec);
  std::vector<std::int64_t> t_ns;
  for (const CanFrame& f : frames) {
    ASSERT_EQ(tx->send(f), IoStatus::Ok) << tx->last_error();
    CanFrame got;
    std::int64_t t = 0;
    ASSERT_EQ(rx->receive(got, 2s, &t), IoStatus::Ok);
    ASSERT_EQ(got, f);
    t_ns.push_back(t);
  }
  const std::uint8_t end_b[1] = {0xEE};
  ASSERT_EQ(tx->send(make_classic_frame(0x7F1, end_b)), IoStatus::Ok);
  for (int i = 0; i < 100 && slurp(log).find("7F1#EE") == std::string::npos; ++i)
    std::this_thread::sleep_for(50ms);
  kill(dump, SIGINT);
  wait_exit(dump);

  const LogReadResult r = read_candump_file(log);
  ASSERT_TRUE(r.ok()) << r.errors.front().message;
  std::vector<LogRecord> ours;
  for (const LogRecord& rec : r.records)
    if (!rec.frame.error && rec.frame.id != 0x7F0 && rec.frame.id != 0x7F1) ours.push_back(rec);
  ASSERT_EQ(ours.size(), frames.size()) << slurp(log);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    EXPECT_EQ(ours[i].interface, kIface);
    EXPECT_EQ(ours[i].frame, frames[i]) << format_candump_line(ours[i]);
    Message m;
    EXPECT_EQ(codec.decode(ours[i].frame, m), CodecStatus::Ok);
    // One skb timestamp, seen by both sockets (candump prints microseconds).
    EXPECT_LE(std::llabs(ours[i].time_us - t_ns[i] / 1000), 1) << format_candump_line(ours[i]);
  }
  std::cout << "  candump -L logged e.g.: " << format_candump_line(ours[0]) << "\n";
}
