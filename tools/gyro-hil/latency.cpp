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
#include <string>
#include <thread>
#include <vector>

#include "commands.hpp"
#include "procs.hpp"

namespace gyro::hil {

using json = nlohmann::json;
namespace fs = std::filesystem;

namespace {

struct Codes {
  int rt = -1, emu = -1, ct = -1;
};

// The run's overrides: two nodes on free ports, both processes in realtime mode with the
// device time scaled so that one control period (5 us at 200 kHz) takes one wall period.
// A bad file or --set fails here, before any process.
std::vector<std::string> realtime_sets(const LatencyOptions& o, double& scale) {
  const std::vector<std::uint16_t> ports = free_udp_ports(2);
  const double rate_Hz = load_hil_config(o.cfg_path, o.sets).loop.control_rate_Hz;
  scale = 1.0 / (rate_Hz * o.period_us * 1e-6);
  std::vector<std::string> run_sets = two_node_sets(o.sets, ports);
  run_sets.push_back("loop.mode=realtime");  // [loop]: read by both processes
  run_sets.push_back("loop.time_scale=" + std::to_string(scale));
  load_hil_config(o.cfg_path, run_sets);
  return run_sets;
}

// Emulator and runner in realtime mode at the period, side by side, for o.seconds.
void run_pair(const LatencyOptions& o, const fs::path& out, const std::vector<std::string>& run_sets, double scale,
              Codes& rc) {
  const std::vector<std::string> run = config_args(o.cfg_path, run_sets);
  std::fprintf(stderr, "latency: emulator + runner in realtime at %.0f us (time scale %.3g) for %.1f s ...\n",
               o.period_us, scale, o.seconds);
  remove_stale_reports(out);  // a run that writes none must not read an earlier one
  const pid_t emu = spawn(command(emulator_binary(), run, {"--stats-json",
                           (out / "emulator.json").string(), "--fifo", "80"}),
                          out / "emulator.out");
  const pid_t rt = spawn(command(runner_binary(), run, {"--json", (out / "runner.json").string(),
                          "--start", "--fifo", "80"}),
                         out / "runner.out");
  std::this_thread::sleep_for(std::chrono::duration<double>(o.seconds));
  rc.rt = stop_process(rt, SIGTERM, 30);
  rc.emu = stop_process(emu, SIGTERM, 30);
}

// Debian's cyclictest at the same period; its JSON (empty when it could not run).
json run_cyclictest(const LatencyOptions& o, const fs::path& out, Codes& rc) {
  std::fprintf(stderr, "latency: cyclictest at %.0f us for %.1f s ...\n", o.period_us, o.seconds);
  const fs::path ct_log = out / "cyclictest.json";
  const pid_t ct = spawn({"/bin/bash", (fs::path(GYRO_HIL_SOURCE_DIR) / "tools/latency/run-cyclictest.sh").string(),
                          "-i", std::to_string(static_cast<int>(o.period_us)), "-d", std::to_string(o.seconds)},
                         ct_log);
  rc.ct = wait_for(ct, o.seconds + 60);
  json ctj = last_json_line(ct_log);
  return ctj.is_discarded() ? json::object() : ctj;  // could not run: reported empty
}

void print_table(const json& report, const json& ctj) {
  auto row = [](const char* name, const json& l, const std::string& extra) {
    std::printf("%-12s %8.1f %8.1f %8.1f %9.1f   %s\n", name, l.value("min", NAN), l.value("avg", NAN),
                l.value("p99", NAN), l.value("max", NAN), extra.c_str());
  };
  std::printf("wake-up latency at a %.0f us period (us)\n%-12s %8s %8s %8s %9s\n",
              report["period_us"].get<double>(), "", "min", "avg", "p99", "max");
  for (const char* who : {"runner", "emulator"}) {
    const json& r = report[who];
    row(who == std::string("runner") ? "gyro-rt" : "gyro-emulator", r["latency_us"],
        std::to_string(r["overruns"].get<long>()) + " overruns, " + r["sched"].get<std::string>());
  }
  const json lat = ctj.value("latency_us", json::object());
  row("cyclictest", lat.is_object() ? lat : json::object(),
      ctj.value("rt_priority", json()).is_number() ? "SCHED_FIFO " + std::to_string(ctj.value("rt_priority", 0)) : "");
}

}  // namespace

// Exit 0 when the runner ends cleanly (0, or 3: a fault latched -- the realtime run is
// for latency, and a deadline fault on a loaded machine is what it measures), the
// emulator exits 0 and cyclictest ran or was not permitted here (3); else 1.
int cmd_latency(const LatencyOptions& o) {
  const fs::path out(o.out_dir);
  fs::create_directories(out);
  double scale = 1;
  const std::vector<std::string> run_sets = realtime_sets(o, scale);
  Codes rc;
  run_pair(o, out, run_sets, scale, rc);
  const json ctj = run_cyclictest(o, out, rc);
  const json rj = read_json(out / "runner.json"), ej = read_json(out / "emulator.json");
  const json rl = rj.value("loop", json::object());
  json report;
  report["period_us"] = o.period_us;
  report["time_scale"] = scale;
  report["duration_s"] = o.seconds;
  report["runner"] = {{"latency_us", rl.value("latency_us", json::object())}, {"overruns", rl.value("overruns", 0)},
                      {"periods", rl.value("periods", 0)}, {"sched", rl.value("sched", "")},
                      {"states", rj.value("states", json::array())}};
  report["emulator"] = {{"latency_us", ej.value("latency_us", json::object())}, {"overruns", ej.value("overruns", 0)},
                        {"periods", ej.value("periods", 0)}, {"sched", ej.value("sched", "")}};
  report["cyclictest"] = ctj;
  report["exit_codes"] = {{"runner", rc.rt}, {"emulator", rc.emu}, {"cyclictest", rc.ct}};
  print_table(report, ctj);
  std::ofstream(out / "report.json") << report.dump(2) << "\n";
  if (!o.json_path.empty()) std::ofstream(o.json_path) << report.dump(2) << "\n";
  const bool ok = (rc.rt == 0 || rc.rt == 3) && rc.emu == 0 && (rc.ct == 0 || rc.ct == 3) &&
                  rl.value("periods", 0L) > 0 && ej.value("periods", 0L) > 0;
  std::printf("latency: %s (exit codes runner %d, emulator %d, cyclictest %d)\n", ok ? "PASS" : "FAIL", rc.rt,
              rc.emu, rc.ct);
  return ok ? 0 : 1;
}

}  // namespace gyro::hil
