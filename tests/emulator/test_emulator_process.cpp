// plant_emulator/gyro-emulator over the UDP bus: one two-process smoke test (lockstep, then
// the Stop command and the stats JSON).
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
  ASSERT_EQ(posix_spawn(&pid, a0.c_str(), &fa, nullptr, argv, environ), 0);
  posix_spawn_file_actions_destroy(&fa);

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
  bus::Command stop;
  stop.code = bus::CommandCode::Stop;
  bus::CanFrame f;
  ASSERT_EQ(codec.encode(stop, f), bus::CodecStatus::Ok);
  runner->send(f);
  int status = 0;
  pid_t done = 0;
  for (int i = 0; i < 100 && done == 0; ++i) {
    done = waitpid(pid, &status, WNOHANG);
    if (done == 0) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (done == 0) {
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
    FAIL() << "gyro-emulator did not stop";
  }
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  std::ifstream sf(stats);
  std::stringstream ss;
  ss << sf.rdbuf();
  const std::string j = ss.str();
  EXPECT_NE(j.find("\"stop_reason\": \"stop command\""), std::string::npos) << j;
  EXPECT_NE(j.find("\"periods\": 2000"), std::string::npos) << j;
  EXPECT_NE(j.find("\"stale_drives\": 0"), std::string::npos) << j;
  EXPECT_NE(j.find("\"total\": 0"), std::string::npos) << j;
  fs::remove_all(dir);
}
