// ISO-TP on a real SocketCAN interface (vcan tier; label vcan): the kernel's CAN_ISOTP
// sockets (KernelIsoTpChannel) moving a front-end record, the user-space ISO-TP
// (FrameIsoTpChannel over CAN_RAW) talking to the kernel's both ways, the kernel's
// error report for a wrong sequence number, and isotpdump (can-utils) reading the
// transfer.  Needs vcan0 (MTU 72) and the can-isotp module: run it through
// tests/vcan/vcan-tier.sh (natively or in the QEMU VM of tools/vcan/run-in-vm.sh).
// Without them every test FAILS unless REQUIRE_VCAN=0 (then they skip).
//
// Environment: GYRO_VCAN_IFACE (default vcan0), GYRO_VCAN_OUTDIR (folder for the
// isotpdump log; default /tmp).
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <deque>
#include <fstream>
#include <regex>
#include <sstream>
#include <thread>

#include "gyro/bus/isotp_socket.hpp"
#include "gyro/bus/message_channel.hpp"
#include "gyro/bus/record_transfer.hpp"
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

double now_s() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

IsoTpConfig cfg(std::uint32_t tx, std::uint32_t rx) {
  IsoTpConfig c;
  c.tx_id = tx;
  c.rx_id = rx;
  return c;
}
// The front end sends data on 0x700; the runner's flow control is on 0x701.
const IsoTpConfig kFrontEnd = cfg(0x700, 0x701);
const IsoTpConfig kRunner = cfg(0x701, 0x700);

// Opens a kernel ISO-TP channel or fails (skips when REQUIRE_VCAN=0).
#define OPEN_ISOTP_OR_FAIL(var, config)                                           \
  std::string var##_err;                                                          \
  auto var = KernelIsoTpChannel::open(kIface, config, var##_err);                 \
  if (!var) {                                                                     \
    if (env_or("REQUIRE_VCAN", "1") == "0") GTEST_SKIP() << var##_err;            \
    FAIL() << var##_err << " (REQUIRE_VCAN=1: the vcan tier must run)";           \
  }
#define OPEN_RAW_OR_FAIL(var, ids)                                                \
  std::string var##_err;                                                          \
  auto var = SocketCanBus::open(kIface, ids, var##_err);                          \
  if (!var) {                                                                     \
    if (env_or("REQUIRE_VCAN", "1") == "0") GTEST_SKIP() << var##_err;            \
    FAIL() << var##_err << " (REQUIRE_VCAN=1: the vcan tier must run)";           \
  }

// 4000 samples (32000 bytes of x, y): 17 blocks of 2048 bytes.
struct Record {
  RecordHeader h;
  std::vector<float> xy;
  std::vector<std::vector<std::uint8_t>> blocks;
};
Record make_record(std::uint32_t n, std::uint8_t id) {
  Record r;
  r.h.n_samples = n;
  r.h.fs_Hz = 200e3;
  r.h.release_ns = 42'000'000'000ULL;
  r.h.zero_x_m = 3e-9;
  for (std::uint32_t i = 0; i < n; ++i) {
    const double t = i / r.h.fs_Hz;
    r.xy.push_back(static_cast<float>(2e-6 * std::exp(-t / 0.05) * std::cos(2 * M_PI * 9e3 * t)));
    r.xy.push_back(static_cast<float>(-1e-7 * std::sin(2 * M_PI * 9e3 * t)));
  }
  r.blocks = encode_record_blocks(id, r.h, r.xy, 2048);
  return r;
}

struct TransferResult {
  RecordAssembler assembler{RecordAssemblerConfig{0.5, 3}};
  double seconds = 0;
  std::vector<std::pair<int, int>> requests;
};

// The front end sends every block but `skip` (lost on its first pass), the runner
// assembles and asks again, on the real clock; at most 60 s.
void transfer_record(MessageChannel& fe, MessageChannel& runner, const Record& r,
                     std::uint8_t id, int skip, TransferResult& out) {
  std::deque<std::size_t> queue;
  for (std::size_t i = 0; i < r.blocks.size(); ++i)
    if (static_cast<int>(i) != skip) queue.push_back(i);
  const double t0 = now_s();
  out.assembler.start(id, t0);
  RecordAssembler& a = out.assembler;
  std::vector<std::uint8_t> m;
  while (!a.complete() && !a.failed() && now_s() - t0 < 60) {
    if (!queue.empty()) {
      const MsgStatus s = fe.send_message(r.blocks[queue.front()]);
      ASSERT_TRUE(s == MsgStatus::Ok || s == MsgStatus::Busy) << to_string(s) << ": " << fe.last_error();
      if (s == MsgStatus::Ok) queue.pop_front();
    }
    fe.poll(now_s());
    runner.poll(now_s());
    const MsgStatus s = runner.receive_message(m, 1ms);
    if (s == MsgStatus::Ok) a.on_message(m, now_s());
    if (s == MsgStatus::Error) a.note_link_error(runner.last_error());
    std::uint16_t first, count;
    while (a.next_request(now_s(), first, count)) {
      out.requests.emplace_back(first, count);
      for (std::size_t i = first; i < std::size_t{first} + count && i < r.blocks.size(); ++i)
        queue.push_back(i);
    }
  }
  out.seconds = now_s() - t0;
}

void expect_record(const TransferResult& res, const Record& r) {
  const RecordAssembler& a = res.assembler;
  ASSERT_TRUE(a.complete()) << a.failure_reason();
  EXPECT_EQ(a.header().n_samples, r.h.n_samples);
  EXPECT_EQ(a.header().release_ns, r.h.release_ns);
  ASSERT_EQ(a.x_m().size(), r.h.n_samples);
  for (std::size_t i = 0; i < r.h.n_samples; ++i) {
    ASSERT_EQ(a.x_m()[i], r.xy[2 * i]) << i;
    ASSERT_EQ(a.y_m()[i], r.xy[2 * i + 1]) << i;
  }
}

pid_t spawn(const std::vector<std::string>& argv, const std::string& out_path) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = -1;
  const int r = posix_spawnp(&pid, args[0], &fa, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  return r == 0 ? pid : -1;
}

bool on_path(const std::string& prog) {
  const std::string path = env_or("PATH", "/usr/bin:/bin");
  std::stringstream ss(path);
  for (std::string dir; std::getline(ss, dir, ':');)
    if (::access((dir + "/" + prog).c_str(), X_OK) == 0) return true;
  return false;
}

int count_matches(const std::string& text, const std::regex& re) {
  return static_cast<int>(std::distance(std::sregex_iterator(text.begin(), text.end(), re),
                                        std::sregex_iterator()));
}

}  // namespace

TEST(IsoTpVcan, KernelSocketsMoveA32000ByteRecordWithARerequest) {
  OPEN_ISOTP_OR_FAIL(fe, kFrontEnd);
  OPEN_ISOTP_OR_FAIL(runner, kRunner);
  std::cout << "  " << fe->describe() << "\n  " << runner->describe() << "\n";
  const Record r = make_record(4000, 3);
  ASSERT_EQ(r.blocks.size(), 17u);
  TransferResult res;
  transfer_record(*fe, *runner, r, 3, 7, res);
  expect_record(res, r);
  ASSERT_EQ(res.requests.size(), 1u);
  EXPECT_EQ(res.requests[0], std::make_pair(7, 1));
  // 17 blocks, 500 CFs spaced by the runner's STmin of 600 us: at least 0.3 s.
  EXPECT_GT(res.seconds, 0.29);
  const MessageChannelStats a = fe->stats(), b = runner->stats();
  EXPECT_EQ(a.messages_sent, 17u);
  EXPECT_EQ(b.messages_received, 17u);
  EXPECT_EQ(a.send_errors + b.receive_errors, 0u) << fe->last_error() << runner->last_error();
  std::printf("  32000-byte record, 17 blocks (one asked again): %.3f s, %.1f kB/s\n",
              res.seconds, (32000 + 17 * 12 + 32) / res.seconds / 1e3);
}

// The user-space ISO-TP over CAN_RAW and the kernel's, in both directions: the same
// frames on the wire.
TEST(IsoTpVcan, UserSpaceAndKernelInteroperate) {
  OPEN_ISOTP_OR_FAIL(kernel, kRunner);
  OPEN_RAW_OR_FAIL(raw, std::vector<std::uint32_t>{0x701});
  FrameIsoTpChannel user(*raw, kFrontEnd);
  std::vector<std::uint8_t> up(5000), down(3000);
  for (std::size_t i = 0; i < up.size(); ++i) up[i] = static_cast<std::uint8_t>(i * 13 + 1);
  for (std::size_t i = 0; i < down.size(); ++i) down[i] = static_cast<std::uint8_t>(i * 7 + 5);
  // User space -> kernel.
  ASSERT_EQ(user.send_message(up), MsgStatus::Ok);
  std::vector<std::uint8_t> got;
  const double t0 = now_s();
  while (got.empty() && now_s() - t0 < 10) {
    user.poll(now_s());
    if (kernel->receive_message(got, 100us) == MsgStatus::Error) ADD_FAILURE() << kernel->last_error();
  }
  EXPECT_EQ(got, up);
  EXPECT_FALSE(user.sending());
  // Kernel -> user space: the kernel paces its CFs by our FC's STmin.
  ASSERT_EQ(kernel->send_message(down), MsgStatus::Ok) << kernel->last_error();
  got.clear();
  const double t1 = now_s();
  while (got.empty() && now_s() - t1 < 10) {
    user.poll(now_s());
    user.receive_message(got, 0ns);
    std::this_thread::sleep_for(50us);
  }
  EXPECT_EQ(got, down);
  const MessageChannelStats s = user.stats();
  EXPECT_EQ(s.receive_errors + s.send_errors, 0u) << user.last_error();
  EXPECT_EQ(s.messages_sent, 1u);
  EXPECT_EQ(s.messages_received, 1u);
}

// A CF with the wrong sequence number: the kernel reports EILSEQ, counted by name.
TEST(IsoTpVcan, KernelReportsAWrongSequenceNumber) {
  OPEN_ISOTP_OR_FAIL(runner, kRunner);
  OPEN_RAW_OR_FAIL(raw, std::vector<std::uint32_t>{0x701});
  std::vector<std::uint8_t> ff(64, 0x55), cf(64, 0x66);
  ff[0] = 0x10;
  ff[1] = 200;  // 200 bytes
  cf[0] = 0x22;  // sequence number 2 where 1 is due
  ASSERT_EQ(raw->send(make_fd_frame(0x700, ff)), IoStatus::Ok) << raw->last_error();
  CanFrame fc;
  ASSERT_EQ(raw->receive(fc, 2s), IoStatus::Ok) << raw->last_error();
  EXPECT_EQ(fc.id, 0x701u);
  EXPECT_EQ(fc.data[0], 0x30);  // CTS
  EXPECT_EQ(fc.data[2], 0xF6);  // STmin 600 us
  ASSERT_EQ(raw->send(make_fd_frame(0x700, cf)), IoStatus::Ok);
  std::vector<std::uint8_t> got;
  EXPECT_EQ(runner->receive_message(got, 2s), MsgStatus::Error);
  EXPECT_EQ(runner->stats().rx_wrong_sequence, 1u);
  EXPECT_NE(runner->last_error().find("wrong sequence number"), std::string::npos)
      << runner->last_error();
  std::cout << "  " << runner->last_error() << "\n";
}

// isotpdump -s 701 -d 700 (docs/frontend.md §6) reads the kernel sockets' transfer.
TEST(IsoTpVcan, IsotpdumpShowsTheTransfer) {
  if (!on_path("isotpdump")) GTEST_SKIP() << "isotpdump (can-utils) is not installed here";
  OPEN_ISOTP_OR_FAIL(fe, kFrontEnd);
  OPEN_ISOTP_OR_FAIL(runner, kRunner);
  const std::string log = env_or("GYRO_VCAN_OUTDIR", "/tmp") + "/isotpdump.log";
  const pid_t dump = spawn({"isotpdump", "-s", "701", "-d", "700", kIface}, log);
  ASSERT_GT(dump, 0);
  std::this_thread::sleep_for(1s);  // let it bind before the first frame
  const Record r = make_record(600, 4);  // 4 blocks: 44, 2060, 2060 and 716 bytes
  TransferResult res;
  transfer_record(*fe, *runner, r, 4, -1, res);
  expect_record(res, r);
  std::this_thread::sleep_for(500ms);
  ::kill(dump, SIGTERM);
  int status = 0;
  ASSERT_EQ(::waitpid(dump, &status, 0), dump);
  EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGTERM) << "isotpdump exited early";
  std::ifstream in(log);
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  std::cout << text.substr(0, 600) << "...\n";
  EXPECT_EQ(count_matches(text, std::regex(R"(700 +\[\d+\] +\[SF\] ln: 44 )")), 1) << text;
  EXPECT_EQ(count_matches(text, std::regex(R"(700 +\[64\] +\[FF\] ln: 2060 )")), 2);
  EXPECT_EQ(count_matches(text, std::regex(R"(700 +\[64\] +\[FF\] ln: 716 )")), 1);
  EXPECT_EQ(count_matches(text, std::regex(R"(700 +\[\d+\] +\[CF\] sn: )")), 32 + 32 + 11);
  EXPECT_EQ(count_matches(text, std::regex(R"(701 +\[\d+\] +\[FC\] FC: 0 = CTS # BS: 0 = off # STmin: 0xF6 = 600 us)")), 3);
  // The header block's bytes: 52 04 00 00 04 00 20 00, then the magic 47 59 52 43.
  EXPECT_NE(text.find("data: 52 04 00 00 04 00 20 00 47 59 52 43"), std::string::npos);
}
