// gyro-hil bench: lockstep throughput of the emulator and runner processes over the bus,
// against the physical limit of the same machine measured in the same run: a bare
// two-process UDP ping-pong of one datagram each way (tools/pingpong/udp_pingpong).
// The runner stays in IDLE (safe drive frames) while the emulated device rings from an
// initial deflection, so each period is a full sample -> drive round trip with the
// integrator, the codec and the runner's cycle() in it, and no identification stalls.
// Passes (exit 0) when both processes and both ping-pongs exit 0 and the ratio to the
// ping-pong is a positive number; else exit 1.
#include <signal.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "procs.hpp"

namespace gyro::hil {

using json = nlohmann::json;
namespace fs = std::filesystem;

namespace {

// The bare UDP ping-pong, same machine, same run; its JSON (discarded when it failed).
json pingpong(const fs::path& out, long n, const char* tag) {
  std::fprintf(stderr, "bench: UDP ping-pong (%s), %ld round trips ...\n", tag, n);
  const fs::path log = out / (std::string("pingpong-") + tag + ".json");
  const pid_t p = spawn({(exe_dir() / "udp_pingpong").string(), std::to_string(n)}, log);
  const int rc = wait_for(p, 300);
  if (rc != 0) std::fprintf(stderr, "bench: udp_pingpong (%s) exit %d: see %s\n", tag, rc, log.c_str());
  return rc == 0 ? last_json_line(log) : json(json::value_t::discarded);
}

double round_trips_per_s(const json& ping) {
  return ping.is_object() ? ping.value("round_trips_per_s", NAN) : NAN;
}

struct Pair {
  int rt_rc = -1, emu_rc = -1;
};

// Emulator and runner, lockstep, two nodes on `ports`, for `periods` periods: the one
// configuration file with --set overrides (procs.hpp two_node_sets), no file written.
Pair run_pair(const BenchOptions& o, const fs::path& out, const std::vector<std::uint16_t>& ports) {
  const std::vector<std::string> run = config_args(o.cfg_path, two_node_sets(o.sets, ports));
  std::fprintf(stderr, "bench: emulator + runner, %ld lockstep periods over udp ...\n", o.periods);
  remove_stale_reports(out);  // a run that writes none must not read an earlier one
  const pid_t emu = spawn(command(emulator_binary(), run, {"--stats-json", (out / "emulator.json").string(),
                                                           "--max-periods", std::to_string(o.periods + 1000)}),
                          out / "emulator.out");
  const pid_t rt = spawn(command(runner_binary(), run, {"--json", (out / "runner.json").string(),
                                                        "--max-periods", std::to_string(o.periods)}),
                         out / "runner.out");
  Pair p;
  p.rt_rc = wait_for(rt, 600);
  p.emu_rc = stop_process(emu, SIGTERM, 30);  // it exits 0 on SIGTERM, after its JSON
  return p;
}

void print_summary(const json& report, long periods) {
  const json& bus = report["bus"];
  const json& peer = report["peer"];
  const json& lim = report["limit"];
  std::printf("lockstep over udp: %.0f periods/s (%ld periods, lost %d, bad %d)\n",
              report["loop"].value("periods_per_s", 0.0), periods, bus.value("frames_lost", -1),
              bus.value("bad_frames", -1));
  std::printf("bare UDP ping-pong: %.0f round trips/s (mean of %.0f before and %.0f after; p50 %.1f us)\n",
              peer.value("round_trips_per_s", NAN), peer.value("before", NAN), peer.value("after", NAN),
              peer.value("rtt_us", json::object()).value("p50", 0.0));
  std::printf("ratio: %.2f x the ping-pong; a period costs %.1f us against %.1f us for the bare round trip:\n"
              "  the round trip itself is the limit (each side makes the ping-pong's two syscalls per period,\n"
              "  a blocking recvfrom and a sendto); the remaining %.1f us are the emulator's integration\n"
              "  and codec plus the runner's cycle()\n",
              report.value("ratio_to_peer", NAN), lim.value("period_us", NAN), lim.value("peer_round_trip_us", NAN),
              lim.value("processing_us", NAN));
}

}  // namespace

int cmd_bench(const BenchOptions& o) {
  const fs::path out(o.out_dir);
  fs::create_directories(out);
  if (o.transport != "udp")
    throw std::runtime_error("bench: transport '" + o.transport +
                             "' needs the runner and emulator on SocketCAN, which this build cannot open here "
                             "(run it inside tools/vcan/run-in-vm.sh where vcan0 exists)");
  // The ping-pong once before and once after the loop, so that a change of machine load
  // during the run shows (and averages out).
  // Two nodes on ports free now; a bad file or --set fails here, before any process.
  const std::vector<std::uint16_t> ports = free_udp_ports(2);
  load_hil_config(o.cfg_path, two_node_sets(o.sets, ports));
  const std::string where = "127.0.0.1:" + std::to_string(ports[0]) + "," + std::to_string(ports[1]);
  const long n_ping = std::min(o.periods, 200000L);
  const json ping_before = pingpong(out, n_ping, "before");
  const Pair pair = run_pair(o, out, ports);
  const json ping_after = pingpong(out, n_ping, "after");
  const double ping_rate = 0.5 * (round_trips_per_s(ping_before) + round_trips_per_s(ping_after));
  const json rj = read_json(out / "runner.json");
  const json ej = read_json(out / "emulator.json");
  const json loop = rj.value("loop", json::object());
  const double rate = loop.value("periods_per_s", 0.0);
  const json bus_stats = rj.value("bus", json::object());

  json report;
  report["transport"] = o.transport;
  report["interface"] = where;
  report["bus"] = {{"frames_sent", bus_stats.value("frames_sent", 0)},
                   {"frames_received", bus_stats.value("frames_received", 0)},
                   {"frames_lost", bus_stats.value("frames_lost", 0)},
                   {"bad_frames", bus_stats.value("bad_frames", 0)}};
  report["loop"] = loop;
  report["peer"] = {{"name", "two-process UDP ping-pong, one 64-byte datagram each way"},
                    {"round_trips_per_s", ping_rate}, {"before", round_trips_per_s(ping_before)},
                    {"after", round_trips_per_s(ping_after)},
                    {"rtt_us", ping_after.is_object() ? ping_after.value("rtt_us", json::object()) : json::object()}};
  const double ratio = rate / ping_rate;
  report["ratio_to_peer"] = ratio;  // NaN is written as null
  const double per_period_us = rate > 0 ? 1e6 / rate : 0, per_rtt_us = 1e6 / ping_rate;
  report["limit"] = {{"period_us", per_period_us}, {"peer_round_trip_us", per_rtt_us},
                     {"processing_us", per_period_us - per_rtt_us}, {"emulator", ej.value("timing", json::object())}};
  report["exit_codes"] = {{"runner", pair.rt_rc}, {"emulator", pair.emu_rc}};
  print_summary(report, o.periods);
  std::ofstream(out / "report.json") << report.dump(2) << "\n";
  if (!o.json_path.empty()) std::ofstream(o.json_path) << report.dump(2) << "\n";
  const bool ratio_ok = std::isfinite(ratio) && ratio > 0;
  const bool exit_ok = pair.rt_rc == 0 && pair.emu_rc == 0 && ping_before.is_object() && ping_after.is_object();
  std::printf("bench: %s (ratio %s, exit codes runner %d, emulator %d, ping-pong %s)\n",
              ratio_ok && exit_ok ? "PASS" : "FAIL", ratio_ok ? "ok" : "not a positive number", pair.rt_rc,
              pair.emu_rc, ping_before.is_object() && ping_after.is_object() ? "0 0" : "failed");
  return ratio_ok && exit_ok ? 0 : 1;
}

}  // namespace gyro::hil
