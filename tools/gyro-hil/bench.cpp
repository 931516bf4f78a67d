// gyro-hil bench: lockstep throughput of the emulator and runner processes over the bus,
// against the physical limit of the same machine measured in the same run: a bare
// two-process UDP ping-pong of one datagram each way (tools/pingpong/udp_pingpong).
// The runner stays in IDLE (safe drive frames) while the emulated device rings from an
// initial deflection, so each period is a full sample -> drive round trip with the
// integrator, the codec and the runner's cycle() in it, and no identification stalls.
#include <signal.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "gyro/bus/udp_bus.hpp"
#include "procs.hpp"

namespace gyro::hil {

using json = nlohmann::json;
namespace fs = std::filesystem;

int cmd_bench(const std::string& cfg_path, const std::vector<std::string>& sets, const std::string& transport, long periods,
              const std::string& out_dir, const std::string& json_path) {
  const fs::path out(out_dir);
  fs::create_directories(out);
  if (transport != "udp")
    throw std::runtime_error("bench: transport '" + transport +
                             "' needs the runner and emulator on SocketCAN, which this build cannot open here "
                             "(run it inside tools/vcan/run-in-vm.sh where vcan0 exists)");
  // 1. The peer: bare UDP ping-pong, same machine, same run - once before and once after
  // the loop, so that a change of machine load during the run shows (and averages out).
  const long n_ping = std::min(periods, 200000L);
  auto pingpong = [&](const char* tag) {
    std::fprintf(stderr, "bench: UDP ping-pong (%s), %ld round trips ...\n", tag, n_ping);
    const fs::path log = out / (std::string("pingpong-") + tag + ".json");
    const pid_t p = spawn({(exe_dir() / "udp_pingpong").string(), std::to_string(n_ping)}, log);
    const json j = wait_for(p, 300) == 0 ? last_json_line(log) : json(json::value_t::discarded);
    if (j.is_discarded()) throw std::runtime_error("udp_pingpong failed: see " + log.string());
    return j;
  };
  const json ping_before = pingpong("before");
  // 2. Emulator and runner, lockstep, two nodes on free ports.
  const std::vector<std::uint16_t> ports = free_udp_ports(2);
  const std::vector<std::string> run = config_args(cfg_path, two_node_sets(sets, ports));
  load_hil_config(cfg_path, two_node_sets(sets, ports));  // a bad file or --set fails here, before any process
  std::fprintf(stderr, "bench: emulator + runner, %ld lockstep periods over udp ...\n", periods);
  const pid_t emu = spawn(command(emulator_binary(), run, {"--stats-json",
                           (out / "emulator.json").string(), "--max-periods", std::to_string(periods + 1000)}),
                          out / "emulator.out");
  const pid_t rt = spawn(command(runner_binary(), run, {"--json", (out / "runner.json").string(),
                          "--max-periods", std::to_string(periods)}),
                         out / "runner.out");
  const int rt_rc = wait_for(rt, 600);
  kill(emu, SIGTERM);
  const int emu_rc = wait_for(emu, 30);
  const json ping_after = pingpong("after");
  const double ping_rate = 0.5 * (ping_before.at("round_trips_per_s").get<double>() +
                                  ping_after.at("round_trips_per_s").get<double>());
  const json ping = ping_after;
  const json rj = read_json(out / "runner.json");
  const json ej = read_json(out / "emulator.json");
  const json loop = rj.value("loop", json::object());
  const double rate = loop.value("periods_per_s", 0.0);
  const json bus_stats = rj.value("bus", json::object());

  json report;
  report["transport"] = transport;
  report["interface"] = "127.0.0.1:" + std::to_string(ports[0]) + "," + std::to_string(ports[1]);
  report["bus"] = {{"frames_sent", bus_stats.value("frames_sent", 0)},
                   {"frames_received", bus_stats.value("frames_received", 0)},
                   {"frames_lost", bus_stats.value("frames_lost", 0)},
                   {"bad_frames", bus_stats.value("bad_frames", 0)}};
  report["loop"] = loop;
  report["peer"] = {{"name", "two-process UDP ping-pong, one 64-byte datagram each way"},
                    {"round_trips_per_s", ping_rate},
                    {"before", ping_before.at("round_trips_per_s")},
                    {"after", ping_after.at("round_trips_per_s")},
                    {"rtt_us", ping.value("rtt_us", json::object())}};
  report["ratio_to_peer"] = rate / ping_rate;
  const double per_period_us = rate > 0 ? 1e6 / rate : 0, per_rtt_us = 1e6 / ping_rate;
  report["limit"] = {{"period_us", per_period_us},
                     {"peer_round_trip_us", per_rtt_us},
                     {"processing_us", per_period_us - per_rtt_us},
                     {"emulator", ej.value("timing", json::object())}};
  report["exit_codes"] = {{"runner", rt_rc}, {"emulator", emu_rc}};
  std::printf("lockstep over udp: %.0f periods/s (%ld periods, lost %d, bad %d)\n", rate, periods,
              bus_stats.value("frames_lost", -1), bus_stats.value("bad_frames", -1));
  std::printf("bare UDP ping-pong: %.0f round trips/s (mean of %.0f before and %.0f after; p50 %.1f us)\n",
              ping_rate, ping_before.at("round_trips_per_s").get<double>(),
              ping_after.at("round_trips_per_s").get<double>(),
              ping.value("rtt_us", json::object()).value("p50", 0.0));
  std::printf("ratio: %.2f x the ping-pong; a period costs %.1f us against %.1f us for the bare round trip:\n"
              "  the round trip itself is the limit (each side makes the ping-pong's two syscalls per period,\n"
              "  a blocking recvfrom and a sendto); the remaining %.1f us are the emulator's integration\n"
              "  and codec plus the runner's cycle()\n",
              rate / ping_rate, per_period_us, per_rtt_us, per_period_us - per_rtt_us);
  std::ofstream(out / "report.json") << report.dump(2) << "\n";
  if (!json_path.empty()) std::ofstream(json_path) << report.dump(2) << "\n";
  return rt_rc == 0 || rt_rc == 3 ? 0 : 1;
}

}  // namespace gyro::hil
