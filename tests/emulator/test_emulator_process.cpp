// plant_emulator/gyro-emulator over the UDP bus: two-process smoke tests (lockstep in
// sample mode and in front-end mode, then the Stop command, the exit code and the stats
// JSON).
#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

#include "gyro/bus/udp_bus.hpp"

#include "emulator_harness.hpp"

using namespace gyro;
using namespace gyro::emu;
using namespace gyro::emu::test;

namespace fs = std::filesystem;

// --- two processes over the UDP bus ----------------------------------------------------

namespace {
bus::UdpBusOptions any_port() {
  bus::UdpBusOptions o;
  o.ports = {0, 1};  // self = 0: bind any free port
  return o;
}
fs::path emulator_binary() {
  if (const char* p = std::getenv("GYRO_EMULATOR")) return p;
  return fs::read_symlink("/proc/self/exe").parent_path() / "gyro-emulator";
}
std::uint16_t free_udp_port() {
  std::string err;
  auto b = bus::UdpBus::open(any_port(), err);
  return b ? b->local_port() : 0;
}

// gyro-emulator --config cfg --stats-json stats, its stdout and stderr into dir.
pid_t spawn_emulator(const fs::path& bin, const fs::path& cfg, const fs::path& stats, const fs::path& dir) {
  const std::string a0 = bin.string(), a1 = "--config", a2 = cfg.string(), a3 = "--stats-json",
                    a4 = stats.string();
  char* argv[] = {const_cast<char*>(a0.c_str()), const_cast<char*>(a1.c_str()),
                  const_cast<char*>(a2.c_str()), const_cast<char*>(a3.c_str()),
                  const_cast<char*>(a4.c_str()), nullptr};
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, (dir / "stdout.txt").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&fa, 2, (dir / "stderr.txt").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  pid_t pid = 0;
  if (posix_spawn(&pid, a0.c_str(), &fa, nullptr, argv, environ) != 0) pid = 0;
  posix_spawn_file_actions_destroy(&fa);
  return pid;
}

// Sends Stop and waits up to 5 s for the exit (SIGKILL after that); the exit status, -1
// when it had to be killed.
int stop_emulator(bus::UdpBus& runner, const bus::FrameCodec& codec, pid_t pid) {
  bus::Command stop;
  stop.code = bus::CommandCode::Stop;
  bus::CanFrame f;
  if (codec.encode(stop, f) == bus::CodecStatus::Ok) runner.send(f);
  int status = 0;
  pid_t done = 0;
  for (int i = 0; i < 100 && done == 0; ++i) {
    done = waitpid(pid, &status, WNOHANG);
    if (done == 0) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (done == 0) {
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
    return -1;
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::string read_file(const fs::path& p) {
  std::ifstream f(p);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}
}  // namespace

TEST(EmulatorProcess, LockstepOverUdpThenStopCommand) {
  const fs::path bin = emulator_binary();
  if (!fs::exists(bin)) GTEST_SKIP() << "no " << bin;
  std::string err;
  auto runner = bus::UdpBus::open(any_port(), err);
  ASSERT_TRUE(runner) << err;
  const std::uint16_t emu_port = free_udp_port();
  ASSERT_NE(emu_port, 0);
  runner->set_ports({runner->local_port(), emu_port});
  const fs::path dir = fs::temp_directory_path() / ("gyro_emu_test_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path cfg = dir / "emu.toml", stats = dir / "stats.json";
  {
    std::ofstream f(cfg);
    f << "[device]\nh_rel = 0.1\nalpha_deg = 10\nQ = 10000\n[rotation]\nrate_rad_per_s = 300\n"
      << "[bus]\nudp_ports = [" << runner->local_port() << ", " << emu_port << "]\n"
      << "[emulator]\nx0_m = 1e-7\nnode = 1\n";
  }
  const pid_t pid = spawn_emulator(bin, cfg, stats, dir);
  ASSERT_GT(pid, 0);

  bus::FrameCodec codec;
  const ElectrodeGeometry el = paper_device().el;
  int periods = 0;
  std::uint16_t seq = 0;
  double max_x = 0;
  const auto t0 = std::chrono::steady_clock::now();
  while (periods < 2000 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(20)) {
    bus::CanFrame f;
    if (runner->receive(f, std::chrono::milliseconds(200)) != bus::IoStatus::Ok) continue;
    bus::CapacitanceSample s;
    if (codec.decode(f, s) != bus::CodecStatus::Ok) continue;
    if (s.seq != static_cast<std::uint16_t>(periods)) continue;  // a re-send of sample 0
    max_x = std::max(max_x, std::abs(decoded_deflection(el, s).x()));
    bus::DriveVoltages d;
    d.seq = seq++;
    d.answers_seq = s.seq;
    d.mode = bus::DriveMode::Free;
    ASSERT_EQ(codec.encode(d, f), bus::CodecStatus::Ok);
    ASSERT_EQ(runner->send(f), bus::IoStatus::Ok);
    ++periods;
  }
  EXPECT_EQ(periods, 2000);
  EXPECT_GT(max_x, 0.09e-6);  // the released mass, read through the capacitances
  EXPECT_EQ(stop_emulator(*runner, codec, pid), 0) << "exit status (-1: killed, did not stop)";
  const std::string j = read_file(stats);
  EXPECT_NE(j.find("\"stop_reason\": \"stop command\""), std::string::npos) << j;
  EXPECT_NE(j.find("\"periods\": 2000"), std::string::npos) << j;
  EXPECT_NE(j.find("\"stale_drives\": 0"), std::string::npos) << j;
  EXPECT_NE(j.find("\"total\": 0"), std::string::npos) << j;
  fs::remove_all(dir);
}

// Front-end mode (loop.link = "frontend"): the fake runner answers 2000 ticks of telemetry
// with AngleRates; the released pattern shows in Cx; DeviceTruth comes every 20 ticks; the
// stats carry the CPU time per device second, well under 0.5.
TEST(EmulatorProcess, FrontEndLockstepOverUdpThenStopCommand) {
  const fs::path bin = emulator_binary();
  if (!fs::exists(bin)) GTEST_SKIP() << "no " << bin;
  std::string err;
  auto runner = bus::UdpBus::open(any_port(), err);
  ASSERT_TRUE(runner) << err;
  const std::uint16_t emu_port = free_udp_port();
  ASSERT_NE(emu_port, 0);
  runner->set_ports({runner->local_port(), emu_port});
  const fs::path dir = fs::temp_directory_path() / ("gyro_emu_fe_test_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path cfg = dir / "emu.toml", stats = dir / "stats.json";
  {
    std::ofstream f(cfg);
    f << "[device]\nh_rel = 0.001\nalpha_deg = 30\nQ = 10000\n[rotation]\nrate_rad_per_s = 300\n"
      << "[bus]\nudp_ports = [" << runner->local_port() << ", " << emu_port << "]\n"
      << "[loop]\nlink = \"frontend\"\n[emulator]\nx0_m = 1e-7\nnode = 1\ntruth_every = 20\n";
  }
  const pid_t pid = spawn_emulator(bin, cfg, stats, dir);
  ASSERT_GT(pid, 0);
  bus::FrameCodec codec;
  int ticks = 0, truth = 0;
  std::uint8_t seq = 0;
  double max_C = 0;
  const auto t0 = std::chrono::steady_clock::now();
  while (ticks < 2000 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(20)) {
    bus::CanFrame f;
    if (runner->receive(f, std::chrono::milliseconds(200)) != bus::IoStatus::Ok) continue;
    bus::Message m;
    if (codec.decode(f, m) != bus::CodecStatus::Ok) continue;
    if (std::holds_alternative<bus::DeviceTruth>(m)) ++truth;
    const auto* t = std::get_if<bus::FeTelemetry>(&m);
    if (!t || t->seq != static_cast<std::uint16_t>(ticks)) continue;  // a re-send
    max_C = std::max(max_C, std::hypot(t->Cx_m, t->Cy_m));
    bus::AngleRate a;
    a.seq = seq++;
    a.answers_seq = t->seq;
    ASSERT_EQ(codec.encode(a, f), bus::CodecStatus::Ok);
    ASSERT_EQ(runner->send(f), bus::IoStatus::Ok);
    ++ticks;
  }
  EXPECT_EQ(ticks, 2000);
  EXPECT_GE(truth, 99);
  EXPECT_GT(max_C, 0.09e-6);  // the released pattern, demodulated by the board
  EXPECT_EQ(stop_emulator(*runner, codec, pid), 0) << "exit status (-1: killed, did not stop)";
  const std::string j = read_file(stats);
  EXPECT_NE(j.find("\"link\": \"frontend\""), std::string::npos) << j;
  EXPECT_NE(j.find("\"stop_reason\": \"stop command\""), std::string::npos) << j;
  EXPECT_NE(j.find("\"periods\": 2000"), std::string::npos) << j;
  EXPECT_NE(j.find("\"stale\": 0"), std::string::npos) << j;
  const std::size_t at = j.find("\"cpu_s_per_device_s\": ");
  ASSERT_NE(at, std::string::npos) << j;
  const double cpu = std::stod(j.substr(at + 22));
  std::printf("gyro-emulator in front-end mode: %.3f CPU s per device s (lockstep over UDP)\n", cpu);
  EXPECT_GT(cpu, 0.0);
#if !defined(GYRO_SANITIZE)
  EXPECT_LT(cpu, 0.5);  // a budget, not behaviour: ASan's instrumentation alone is ~8x
#endif
  fs::remove_all(dir);
}
