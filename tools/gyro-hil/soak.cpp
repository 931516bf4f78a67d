// gyro-hil soak: a long lockstep run of the emulator and runner processes over the UDP bus.
// The same two-node set-up as `gyro-hil bench` (the runner in IDLE,
// safe drive frames, the device ringing from an initial deflection, so every period is a
// full sample -> drive round trip with the integrator, the codec and cycle()), for N
// periods, with:
//   - progress lines while it runs (periods done, rate, frames lost, RSS of both);
//   - peak and current resident memory (VmHWM, VmRSS from /proc/PID/status) of both
//     processes at the start (after a warm-up) and at the end, and their growth;
//   - the loop statistics of both at the end (periods/s, the emulator's turnaround
//     sample -> drive in us, resends, stale frames);
//   - a verdict: passes when both exit cleanly, every period was answered, no frame was
//     lost (sequence counters of both sides, UDP datagram counters of both sockets) or
//     bad, and neither VmRSS nor VmHWM grew by more than --max-rss-growth-kib.  Lockstep
//     retries (a frame later than the runner's lockstep_retry_s) are reported.
//   gyro-hil soak --periods N [--out DIR] [--json FILE] [--max-rss-growth-kib K]
#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>
#include <string>
#include <thread>

#include "procs.hpp"

namespace gyro::hil {

using json = nlohmann::json;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

struct Mem {
  long hwm_kib = -1, rss_kib = -1;  // VmHWM, VmRSS
  bool ok() const { return hwm_kib >= 0 && rss_kib >= 0; }
};

Mem read_mem(pid_t pid) {
  Mem m;
  std::ifstream f("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(f, line)) {
    if (line.rfind("VmHWM:", 0) == 0) m.hwm_kib = std::stol(line.substr(6));
    if (line.rfind("VmRSS:", 0) == 0) m.rss_kib = std::stol(line.substr(6));
  }
  return m;
}

json mem_json(const Mem& m) { return {{"VmHWM_kib", m.hwm_kib}, {"VmRSS_kib", m.rss_kib}}; }

// The last "gyro-rt: progress: ..." line of the runner's log: samples, lost, bad, stale.
struct Progress {
  long long samples = -1, lost = 0, bad = 0, stale = 0, resends = 0;
};
Progress read_progress(const fs::path& log) {
  Progress p;
  std::ifstream f(log);
  if (!f) return p;
  // Only the tail matters; the log holds one line per --progress-every samples.
  f.seekg(0, std::ios::end);
  const auto size = static_cast<long long>(f.tellg());
  f.seekg(std::max(0LL, size - 4096));
  std::string line, last;
  while (std::getline(f, line))
    if (line.find("gyro-rt: progress:") != std::string::npos) last = line;
  static const std::regex re(
      R"(samples (\d+) periods \d+ lost (\d+) bad (\d+) stale (\d+) resends (\d+))");
  std::smatch m;
  if (std::regex_search(last, m, re)) {
    p.samples = std::stoll(m[1]);
    p.lost = std::stoll(m[2]);
    p.bad = std::stoll(m[3]);
    p.stale = std::stoll(m[4]);
    p.resends = std::stoll(m[5]);
  }
  return p;
}

}  // namespace

int cmd_soak(const std::string& cfg_path, const std::vector<std::string>& sets, long periods, const std::string& out_dir, const std::string& json_path,
             double progress_s, long max_rss_growth_kib) {
  const fs::path out(out_dir);
  fs::create_directories(out);
  const std::vector<std::uint16_t> ports = free_udp_ports(2);
  const std::vector<std::string> run = config_args(cfg_path, two_node_sets(sets, ports));
  load_hil_config(cfg_path, two_node_sets(sets, ports));  // a bad file or --set fails here, before any process
  const long progress_every = std::max(1000L, std::min(periods / 20, 200000L));
  std::fprintf(stderr, "soak: emulator + runner, %ld lockstep periods over udp 127.0.0.1:%u,%u\n", periods,
               ports[0], ports[1]);
  const auto t0 = Clock::now();
  const pid_t emu = spawn(command(emulator_binary(), run, {"--stats-json",
                           (out / "emulator.json").string(), "--max-periods", std::to_string(periods + 1000)}),
                          out / "emulator.out");
  const pid_t rt = spawn(command(runner_binary(), run, {"--json", (out / "runner.json").string(),
                          "--max-periods", std::to_string(periods), "--progress-every",
                          std::to_string(progress_every)}),
                         out / "runner.out");
  auto seconds = [&] { return std::chrono::duration<double>(Clock::now() - t0).count(); };
  // Memory at the start: after a warm-up (the first progress line, or 1 s), when both
  // have mapped and touched what they use; at the end: the last reading while the loop
  // still ran (before gyro-rt's final progress line: its shutdown -- reports, JSON --
  // allocates, and under ASan's quarantine that showed as growth).
  Mem rt_start, emu_start, rt_end, emu_end;
  double t_start_mem = -1, next_print = progress_s;
  int rt_rc = -1, emu_rc = -1;
  bool emu_done = false;
  for (;;) {
    int st = 0;
    if (waitpid(rt, &st, WNOHANG) == rt) {
      rt_rc = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      break;
    }
    const double t = seconds();
    const Mem mr = read_mem(rt), me = read_mem(emu);
    const Progress p = read_progress(out / "runner.out");
    if (mr.ok() && me.ok()) {
      if (!rt_start.ok() && (p.samples > 0 || t > 1.0)) {
        rt_start = mr;
        emu_start = me;
        t_start_mem = t;
      }
      if (p.samples < periods) {
        rt_end = mr;
        emu_end = me;
      }
    }
    if (t >= next_print) {
      const double rate = p.samples > 0 ? static_cast<double>(p.samples) / t : 0;
      std::fprintf(stderr,
                   "soak: %7.1f s  %12lld / %ld periods (%5.1f %%)  %6.0f periods/s  lost %lld bad %lld stale %lld "
                   "resends %lld  RSS runner %ld KiB (peak %ld)  emulator %ld KiB (peak %ld)\n",
                   t, std::max(0LL, p.samples), periods, 100.0 * static_cast<double>(std::max(0LL, p.samples)) / periods,
                   rate, p.lost, p.bad, p.stale, p.resends, mr.rss_kib, mr.hwm_kib, me.rss_kib, me.hwm_kib);
      next_print += progress_s;
    }
    if (!emu_done && waitpid(emu, &st, WNOHANG) == emu) {
      emu_done = true;
      emu_rc = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      std::fprintf(stderr, "soak: the emulator ended early (exit %d)\n", emu_rc);
      kill(rt, SIGTERM);
    }
    if (t > 3600.0 + 1e-4 * static_cast<double>(periods)) {
      std::fprintf(stderr, "soak: timeout\n");
      kill(rt, SIGTERM);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  const double wall = seconds();
  if (!emu_done) {
    kill(emu, SIGTERM);
    emu_rc = wait_for(emu, 30);
  }
  const json rj = read_json(out / "runner.json");
  const json ej = read_json(out / "emulator.json");
  const json rc = rj.value("counters", json::object());
  const json rloop = rj.value("loop", json::object());
  auto u = [](const json& j, const char* k) { return j.value(k, -1LL); };
  const long long answered = u(rc, "samples");
  const long long lost = u(rc, "samples_lost"), bad = u(rc, "bad_frames"), stale = u(rc, "stale_samples"),
                  seqerr = u(rc, "sequence_errors"), resends = u(rc, "drive_resends"),
                  rt_udp_lost = u(rc, "transport_datagrams_lost");
  const json edr = ej.value("drives", json::object());
  const long long e_lost = u(edr, "lost"), e_stale = u(edr, "stale");
  const long long e_bad = ej.value("bad_frames", json::object()).value("total", -1LL);
  const long long e_resends = ej.value("samples", json::object()).value("resends", -1LL);
  const long long udp_lost = ej.value("transport_stats", json::object()).value("datagrams_lost", -1LL);
  const long rt_growth = rt_end.rss_kib - rt_start.rss_kib, emu_growth = emu_end.rss_kib - emu_start.rss_kib;
  const long rt_hwm_growth = rt_end.hwm_kib - rt_start.hwm_kib, emu_hwm_growth = emu_end.hwm_kib - emu_start.hwm_kib;

  json report;
  report["periods_requested"] = periods;
  report["periods_answered"] = answered;
  report["wall_time_s"] = wall;
  report["transport"] = "udp";
  report["frames"] = {{"runner_samples_lost", lost}, {"runner_bad_frames", bad}, {"runner_stale_samples", stale},
                      {"runner_sequence_errors", seqerr}, {"runner_drive_resends", resends},
                      {"emulator_drives_lost", e_lost}, {"emulator_stale_drives", e_stale},
                      {"emulator_bad_frames", e_bad}, {"emulator_sample_resends", e_resends},
                      {"runner_udp_datagrams_lost", rt_udp_lost}, {"emulator_udp_datagrams_lost", udp_lost}};
  report["memory"] = {{"start_at_s", t_start_mem},
                      {"runner", {{"start", mem_json(rt_start)}, {"end", mem_json(rt_end)},
                                  {"VmRSS_growth_kib", rt_growth}, {"VmHWM_growth_kib", rt_hwm_growth}}},
                      {"emulator", {{"start", mem_json(emu_start)}, {"end", mem_json(emu_end)},
                                    {"VmRSS_growth_kib", emu_growth}, {"VmHWM_growth_kib", emu_hwm_growth}}}};
  report["loop"] = {{"runner", rloop},
                    {"emulator", {{"periods", ej.value("periods", 0)}, {"periods_per_s", ej.value("periods_per_s", 0.0)},
                                  {"turnaround_us", ej.value("turnaround_us", json::object())},
                                  {"deadline", ej.value("deadline", json::object())}}}};
  report["exit_codes"] = {{"runner", rt_rc}, {"emulator", emu_rc}};
  // Lost: a gap in either side's sequence counters or in the UDP datagram counters.  A
  // lockstep retry (a frame later than lockstep_retry_s, e.g. a process descheduled) and
  // the stale copy it may bring are recoveries, reported but not failures.
  const bool frames_ok = answered == periods && lost == 0 && bad == 0 && seqerr == 0 && e_lost == 0 &&
                         e_bad == 0 && udp_lost == 0 && rt_udp_lost == 0;
  const bool mem_ok = rt_start.ok() && emu_start.ok() && rt_growth <= max_rss_growth_kib &&
                      emu_growth <= max_rss_growth_kib && rt_hwm_growth <= max_rss_growth_kib &&
                      emu_hwm_growth <= max_rss_growth_kib;
  const bool exit_ok = rt_rc == 0 && (emu_rc == 0 || emu_rc == 128 + SIGTERM);
  report["pass"] = {{"frames", frames_ok}, {"memory", mem_ok}, {"exit", exit_ok}};
  const json tu = ej.value("turnaround_us", json::object());
  std::printf("soak: %lld of %ld lockstep periods answered over udp in %.1f s (%.0f periods/s, %.1f us a period)\n",
              answered, periods, wall, rloop.value("periods_per_s", 0.0),
              rloop.value("periods_per_s", 0.0) > 0 ? 1e6 / rloop.value("periods_per_s", 1.0) : 0.0);
  std::printf("frames: lost %lld (runner) / %lld (emulator) / %lld + %lld (udp datagrams to runner + emulator), bad %lld / %lld, stale %lld / %lld, "
              "sequence errors %lld, lockstep retries %lld, sample re-sends %lld\n",
              lost, e_lost, rt_udp_lost, udp_lost, bad, e_bad, stale, e_stale, seqerr, resends, e_resends);
  std::printf("memory (KiB): runner VmRSS %ld -> %ld (%+ld), VmHWM %ld -> %ld; emulator VmRSS %ld -> %ld (%+ld), "
              "VmHWM %ld -> %ld\n",
              rt_start.rss_kib, rt_end.rss_kib, rt_growth, rt_start.hwm_kib, rt_end.hwm_kib, emu_start.rss_kib,
              emu_end.rss_kib, emu_growth, emu_start.hwm_kib, emu_end.hwm_kib);
  std::printf("emulator turnaround sample -> drive (us): min %.1f avg %.1f p99 %.1f max %.1f (%lld)\n",
              tu.value("min", 0.0), tu.value("avg", 0.0), tu.value("p99", 0.0), tu.value("max", 0.0),
              tu.value("count", 0LL));
  std::printf("soak: %s (frames %s, memory %s, exit %s)\n", frames_ok && mem_ok && exit_ok ? "PASS" : "FAIL",
              frames_ok ? "ok" : "FAIL", mem_ok ? "flat" : "FAIL", exit_ok ? "ok" : "FAIL");
  std::ofstream(out / "report.json") << report.dump(2) << "\n";
  if (!json_path.empty()) std::ofstream(json_path) << report.dump(2) << "\n";
  return frames_ok && mem_ok && exit_ok ? 0 : 1;
}

}  // namespace gyro::hil
