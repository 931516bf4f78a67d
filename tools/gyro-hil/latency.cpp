// gyro-hil latency: both processes in realtime mode (absolute deadlines on
// CLOCK_MONOTONIC) at one wall-clock period, the device time scaled so that the 200 kHz
// control rate fits that period, then Debian's cyclictest at the same period on the same
// machine; wake-up latency min/avg/p99/max side by side.  SCHED_FIFO (priority 80, as the
// cyclictest run) and mlockall where permitted, for all three.
#include <signal.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "gyro/bus/udp_bus.hpp"
#include "procs.hpp"

namespace gyro::hil {

using json = nlohmann::json;
namespace fs = std::filesystem;

int cmd_latency(const std::string& cfg_path, const std::vector<std::string>& sets, double period_us, double seconds, const std::string& out_dir,
                const std::string& json_path) {
  const fs::path out(out_dir);
  fs::create_directories(out);
  const std::vector<std::uint16_t> ports = free_udp_ports(2);
  // device seconds per wall second: one control period (5 us at 200 kHz) per wall period
  const double rate_Hz = load_hil_config(cfg_path, sets).loop.control_rate_Hz;
  const double scale = 1.0 / (rate_Hz * period_us * 1e-6);
  std::vector<std::string> run_sets = two_node_sets(sets, ports);
  run_sets.push_back("loop.mode=realtime");  // [loop]: read by both processes
  run_sets.push_back("loop.time_scale=" + std::to_string(scale));
  load_hil_config(cfg_path, run_sets);  // a bad file or --set fails here, before any process
  const std::vector<std::string> run = config_args(cfg_path, run_sets);
  std::fprintf(stderr, "latency: emulator + runner in realtime at %.0f us (time scale %.3g) for %.1f s ...\n",
               period_us, scale, seconds);
  const pid_t emu = spawn(command(emulator_binary(), run, {"--stats-json",
                           (out / "emulator.json").string(), "--fifo", "80"}),
                          out / "emulator.out");
  const pid_t rt = spawn(command(runner_binary(), run, {"--json", (out / "runner.json").string(),
                          "--start", "--fifo", "80"}),
                         out / "runner.out");
  std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
  kill(rt, SIGTERM);
  const int rt_rc = wait_for(rt, 30);
  kill(emu, SIGTERM);
  const int emu_rc = wait_for(emu, 30);
  std::fprintf(stderr, "latency: cyclictest at %.0f us for %.1f s ...\n", period_us, seconds);
  const fs::path ct_log = out / "cyclictest.json";
  const pid_t ct = spawn({"/bin/bash", (fs::path(GYRO_HIL_SOURCE_DIR) / "tools/latency/run-cyclictest.sh").string(),
                          "-i", std::to_string(static_cast<int>(period_us)), "-d", std::to_string(seconds)},
                         ct_log);
  const int ct_rc = wait_for(ct, seconds + 60);
  json ctj = last_json_line(ct_log);
  if (ctj.is_discarded()) ctj = json::object();  // cyclictest could not run: reported empty
  const json rj = read_json(out / "runner.json"), ej = read_json(out / "emulator.json");
  const json rl = rj.value("loop", json::object());
  json report;
  report["period_us"] = period_us;
  report["time_scale"] = scale;
  report["duration_s"] = seconds;
  report["runner"] = {{"latency_us", rl.value("latency_us", json::object())}, {"overruns", rl.value("overruns", 0)},
                      {"periods", rl.value("periods", 0)}, {"sched", rl.value("sched", "")},
                      {"states", rj.value("states", json::array())}};
  report["emulator"] = {{"latency_us", ej.value("latency_us", json::object())}, {"overruns", ej.value("overruns", 0)},
                        {"periods", ej.value("periods", 0)}, {"sched", ej.value("sched", "")}};
  report["cyclictest"] = ctj;
  report["exit_codes"] = {{"runner", rt_rc}, {"emulator", emu_rc}, {"cyclictest", ct_rc}};
  auto row = [](const char* name, const json& l, const std::string& extra) {
    std::printf("%-12s %8.1f %8.1f %8.1f %9.1f   %s\n", name, l.value("min", NAN), l.value("avg", NAN),
                l.value("p99", NAN), l.value("max", NAN), extra.c_str());
  };
  std::printf("wake-up latency at a %.0f us period (us)\n%-12s %8s %8s %8s %9s\n", period_us, "", "min", "avg",
              "p99", "max");
  row("gyro-rt", report["runner"]["latency_us"],
      std::to_string(report["runner"]["overruns"].get<long>()) + " overruns, " +
          report["runner"]["sched"].get<std::string>());
  row("gyro-emulator", report["emulator"]["latency_us"],
      std::to_string(report["emulator"]["overruns"].get<long>()) + " overruns, " +
          report["emulator"]["sched"].get<std::string>());
  row("cyclictest", ctj.value("latency_us", json::object()), ctj.is_object() && ctj.value("rt_priority", 0) > 0
                                                                   ? "SCHED_FIFO " + std::to_string(ctj.value("rt_priority", 0))
                                                                   : "");
  std::ofstream(out / "report.json") << report.dump(2) << "\n";
  if (!json_path.empty()) std::ofstream(json_path) << report.dump(2) << "\n";
  return (rt_rc == 0 || rt_rc == 3) && emu_rc == 0 ? 0 : 1;
}

}  // namespace gyro::hil
