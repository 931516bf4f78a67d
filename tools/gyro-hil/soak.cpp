// gyro-hil soak: a long lockstep run of the emulator and runner processes over the UDP bus.
// The same two-node set-up as `gyro-hil bench` (the runner in IDLE,
// safe drive frames, the device ringing from an initial deflection, so every period is a
// full sample -> drive round trip with the integrator, the codec and cycle()), for N
// periods, with:
//   - progress lines while it runs (periods done, rate, frames lost, RSS of both), from
//     the processes' JSON-lines progress files (--progress-json of gyro-rt and
//     gyro-emulator; the last line of each says "final": true when its loop ended);
//   - peak and current resident memory (VmHWM, VmRSS from /proc/PID/status) of both
//     processes at the start (after a warm-up) and at the end, and their growth;
//   - the loop statistics of both at the end (periods/s, the emulator's turnaround
//     sample -> drive in us, resends, stale frames), from their exit JSON;
//   - a verdict: passes when both exit 0, every period was answered, no frame was
//     lost (sequence counters of both sides, UDP datagram counters of both sockets) or
//     bad, and neither VmRSS nor VmHWM grew by more than --max-rss-growth-kib.  Lockstep
//     retries (a frame later than the runner's lockstep_retry_s) are reported.  A run
//     that does not end within its time limit is stopped and fails.
//   gyro-hil soak --periods N [--out DIR] [--json FILE] [--max-rss-growth-kib K]
#include <signal.h>
#include <sys/types.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "commands.hpp"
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

// The runner's newest progress line (gyro-rt --progress-json): samples answered, frames
// lost, bad, stale, lockstep retries, and whether its loop has ended.
struct Progress {
  long long samples = -1, lost = 0, bad = 0, stale = 0, resends = 0;
  bool final = false;
};

Progress read_progress(const fs::path& file) {
  Progress p;
  const json j = last_json_object(file);
  if (j.is_discarded()) return p;
  p.samples = j.value("samples", -1LL);
  p.lost = j.value("samples_lost", 0LL);
  p.bad = j.value("bad_frames", 0LL);
  p.stale = j.value("stale_samples", 0LL);
  p.resends = j.value("drive_resends", 0LL);
  p.final = j.value("final", false);
  return p;
}

struct Run {
  fs::path out, rt_progress, emu_progress;
  std::vector<std::uint16_t> ports;
  pid_t emu = -1, rt = -1;
};

// Starts both on the one configuration file with --set overrides (two nodes on free
// ports, procs.hpp two_node_sets); a bad file or --set fails here, before any process.
Run start(const SoakOptions& o) {
  Run r;
  r.out = o.out_dir;
  fs::create_directories(r.out);
  r.ports = free_udp_ports(2);
  const std::vector<std::string> sets = two_node_sets(o.sets, r.ports);
  load_hil_config(o.cfg_path, sets);
  const std::vector<std::string> run = config_args(o.cfg_path, sets);
  r.rt_progress = r.out / "runner.progress.jsonl";
  r.emu_progress = r.out / "emulator.progress.jsonl";
  // An earlier run's files would read as this run's progress before the children
  // truncate them (and start the memory reading before they have even run).
  for (const auto& f : {r.rt_progress, r.emu_progress}) fs::remove(f);
  remove_stale_reports(r.out);
  const std::string every = std::to_string(std::max(1000L, std::min(o.periods / 20, 200000L)));
  std::fprintf(stderr, "soak: emulator + runner, %ld lockstep periods over udp 127.0.0.1:%u,%u\n", o.periods,
               r.ports[0], r.ports[1]);
  r.emu = spawn(command(emulator_binary(), run, {"--stats-json", (r.out / "emulator.json").string(),
                                                 "--max-periods", std::to_string(o.periods + 1000),
                                                 "--progress-json", r.emu_progress.string(), "--progress-every", every}),
                r.out / "emulator.out");
  r.rt = spawn(command(runner_binary(), run, {"--json", (r.out / "runner.json").string(),
                                              "--max-periods", std::to_string(o.periods), "--progress-every", every,
                                              "--progress-json", r.rt_progress.string()}),
               r.out / "runner.out");
  return r;
}

// What the watch saw: memory at the start and the end of the loops, exit codes, time.
struct Watch {
  Mem rt_start, emu_start, rt_end, emu_end;
  double t_start_mem = -1, wall = 0;
  int rt_rc = -1, emu_rc = -1;
  bool timed_out = false;
};

// Memory at the start: after a warm-up (the first progress line, or 1 s), when both have
// mapped and touched what they use; at the end: the last reading while the runner's loop
// still ran (before its final progress line: its shutdown -- reports, JSON -- allocates,
// and under ASan's quarantine that showed as growth).
void sample_memory(Watch& w, const Run& r, const Progress& p, double t) {
  const Mem mr = read_mem(r.rt), me = read_mem(r.emu);
  if (!mr.ok() || !me.ok()) return;
  if (!w.rt_start.ok() && (p.samples > 0 || t > 1.0)) {
    w.rt_start = mr;
    w.emu_start = me;
    w.t_start_mem = t;
  }
  if (!p.final) {
    w.rt_end = mr;
    w.emu_end = me;
  }
}

void print_progress(const SoakOptions& o, const Run& r, const Progress& p, double t) {
  const Mem mr = read_mem(r.rt), me = read_mem(r.emu);
  const long long done = std::max(0LL, p.samples);
  std::fprintf(stderr,
               "soak: %7.1f s  %12lld / %ld periods (%5.1f %%)  %6.0f periods/s  lost %lld bad %lld stale %lld "
               "resends %lld  RSS runner %ld KiB (peak %ld)  emulator %ld KiB (peak %ld)\n",
               t, done, o.periods, 100.0 * static_cast<double>(done) / static_cast<double>(o.periods),
               done > 0 ? static_cast<double>(done) / t : 0.0, p.lost, p.bad, p.stale, p.resends, mr.rss_kib,
               mr.hwm_kib, me.rss_kib, me.hwm_kib);
}

// Follows the run until the runner exits; stops the emulator after it.  The emulator
// ending first, or the time limit, stops the runner (SIGTERM, then SIGKILL).
Watch watch(const SoakOptions& o, const Run& r) {
  Watch w;
  const auto t0 = Clock::now();
  auto seconds = [&] { return std::chrono::duration<double>(Clock::now() - t0).count(); };
  const double limit_s = 3600.0 + 1e-4 * static_cast<double>(o.periods);
  double next_print = o.progress_s;
  bool emu_done = false;
  while (!try_wait(r.rt, w.rt_rc)) {
    const double t = seconds();
    const Progress p = read_progress(r.rt_progress);
    sample_memory(w, r, p, t);
    if (t >= next_print) {
      print_progress(o, r, p, t);
      next_print += o.progress_s;
    }
    if (!emu_done && try_wait(r.emu, w.emu_rc)) {
      emu_done = true;
      std::fprintf(stderr, "soak: the emulator ended early (exit %d)\n", w.emu_rc);
      w.rt_rc = stop_process(r.rt, SIGTERM, 30);
      break;
    }
    if (t > limit_s) {
      std::fprintf(stderr, "soak: no end within %.0f s: stopping the runner\n", limit_s);
      w.timed_out = true;
      w.rt_rc = stop_process(r.rt, SIGTERM, 30);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  w.wall = seconds();
  if (!emu_done) w.emu_rc = stop_process(r.emu, SIGTERM, 30);  // it exits 0 on SIGTERM
  return w;
}

// The counters of both processes' exit JSON that the verdict needs.
struct Frames {
  long long answered, lost, bad, stale, seqerr, resends, rt_udp_lost;
  long long e_lost, e_stale, e_bad, e_resends, udp_lost;
};

Frames read_frames(const json& rj, const json& ej) {
  const json rc = rj.value("counters", json::object());
  auto u = [](const json& j, const char* k) { return j.value(k, -1LL); };
  const json edr = ej.value("drives", json::object());
  return {u(rc, "samples"), u(rc, "samples_lost"), u(rc, "bad_frames"), u(rc, "stale_samples"),
          u(rc, "sequence_errors"), u(rc, "drive_resends"), u(rc, "transport_datagrams_lost"),
          u(edr, "lost"), u(edr, "stale"), ej.value("bad_frames", json::object()).value("total", -1LL),
          ej.value("samples", json::object()).value("resends", -1LL),
          ej.value("transport_stats", json::object()).value("datagrams_lost", -1LL)};
}

struct Verdict {
  bool frames, memory, exit;
  bool ok() const { return frames && memory && exit; }
};

Verdict judge(const SoakOptions& o, const Watch& w, const Frames& f) {
  Verdict v;
  // Lost: a gap in either side's sequence counters or in the UDP datagram counters.  A
  // lockstep retry (a frame later than lockstep_retry_s, e.g. a process descheduled) and
  // the stale copy it may bring are recoveries, reported but not failures.
  v.frames = f.answered == o.periods && f.lost == 0 && f.bad == 0 && f.seqerr == 0 && f.e_lost == 0 &&
             f.e_bad == 0 && f.udp_lost == 0 && f.rt_udp_lost == 0;
  const long g = o.max_rss_growth_kib;
  v.memory = w.rt_start.ok() && w.emu_start.ok() && w.rt_end.rss_kib - w.rt_start.rss_kib <= g &&
             w.emu_end.rss_kib - w.emu_start.rss_kib <= g && w.rt_end.hwm_kib - w.rt_start.hwm_kib <= g &&
             w.emu_end.hwm_kib - w.emu_start.hwm_kib <= g;
  v.exit = !w.timed_out && w.rt_rc == 0 && w.emu_rc == 0;
  return v;
}

json memory_json(const Mem& start, const Mem& end) {
  return {{"start", mem_json(start)}, {"end", mem_json(end)}, {"VmRSS_growth_kib", end.rss_kib - start.rss_kib},
          {"VmHWM_growth_kib", end.hwm_kib - start.hwm_kib}};
}

json report_json(const SoakOptions& o, const Watch& w, const Frames& f, const Verdict& v, const json& rj,
                 const json& ej) {
  json report;
  report["periods_requested"] = o.periods;
  report["periods_answered"] = f.answered;
  report["wall_time_s"] = w.wall;
  report["transport"] = "udp";
  report["frames"] = {{"runner_samples_lost", f.lost}, {"runner_bad_frames", f.bad},
                      {"runner_stale_samples", f.stale}, {"runner_sequence_errors", f.seqerr},
                      {"runner_drive_resends", f.resends}, {"emulator_drives_lost", f.e_lost},
                      {"emulator_stale_drives", f.e_stale}, {"emulator_bad_frames", f.e_bad},
                      {"emulator_sample_resends", f.e_resends}, {"runner_udp_datagrams_lost", f.rt_udp_lost},
                      {"emulator_udp_datagrams_lost", f.udp_lost}};
  report["memory"] = {{"start_at_s", w.t_start_mem}, {"runner", memory_json(w.rt_start, w.rt_end)},
                      {"emulator", memory_json(w.emu_start, w.emu_end)}};
  report["loop"] = {{"runner", rj.value("loop", json::object())},
                    {"emulator", {{"periods", ej.value("periods", 0)}, {"periods_per_s", ej.value("periods_per_s", 0.0)},
                                  {"turnaround_us", ej.value("turnaround_us", json::object())},
                                  {"deadline", ej.value("deadline", json::object())}}}};
  report["exit_codes"] = {{"runner", w.rt_rc}, {"emulator", w.emu_rc}};
  report["timed_out"] = w.timed_out;
  report["pass"] = {{"frames", v.frames}, {"memory", v.memory}, {"exit", v.exit}};
  return report;
}

void print_summary(const SoakOptions& o, const Watch& w, const Frames& f, const Verdict& v, const json& report) {
  const json& rloop = report["loop"]["runner"];
  const double rate = rloop.value("periods_per_s", 0.0);
  std::printf("soak: %lld of %ld lockstep periods answered over udp in %.1f s (%.0f periods/s, %.1f us a period)\n",
              f.answered, o.periods, w.wall, rate, rate > 0 ? 1e6 / rate : 0.0);
  std::printf("frames: lost %lld (runner) / %lld (emulator) / %lld + %lld (udp datagrams to runner + emulator), "
              "bad %lld / %lld, stale %lld / %lld, sequence errors %lld, lockstep retries %lld, sample re-sends %lld\n",
              f.lost, f.e_lost, f.rt_udp_lost, f.udp_lost, f.bad, f.e_bad, f.stale, f.e_stale, f.seqerr, f.resends,
              f.e_resends);
  std::printf("memory (KiB): runner VmRSS %ld -> %ld (%+ld), VmHWM %ld -> %ld; emulator VmRSS %ld -> %ld (%+ld), "
              "VmHWM %ld -> %ld\n",
              w.rt_start.rss_kib, w.rt_end.rss_kib, w.rt_end.rss_kib - w.rt_start.rss_kib, w.rt_start.hwm_kib,
              w.rt_end.hwm_kib, w.emu_start.rss_kib, w.emu_end.rss_kib, w.emu_end.rss_kib - w.emu_start.rss_kib,
              w.emu_start.hwm_kib, w.emu_end.hwm_kib);
  const json& tu = report["loop"]["emulator"]["turnaround_us"];
  std::printf("emulator turnaround sample -> drive (us): min %.1f avg %.1f p99 %.1f max %.1f (%lld)\n",
              tu.value("min", 0.0), tu.value("avg", 0.0), tu.value("p99", 0.0), tu.value("max", 0.0),
              tu.value("count", 0LL));
  std::printf("soak: %s (frames %s, memory %s, exit %s: runner %d, emulator %d%s)\n", v.ok() ? "PASS" : "FAIL",
              v.frames ? "ok" : "FAIL", v.memory ? "flat" : "FAIL", v.exit ? "ok" : "FAIL", w.rt_rc, w.emu_rc,
              w.timed_out ? ", timed out" : "");
}

}  // namespace

int cmd_soak(const SoakOptions& o) {
  const Run r = start(o);
  const Watch w = watch(o, r);
  const json rj = read_json(r.out / "runner.json");
  const json ej = read_json(r.out / "emulator.json");
  const Frames f = read_frames(rj, ej);
  const Verdict v = judge(o, w, f);
  const json report = report_json(o, w, f, v, rj, ej);
  print_summary(o, w, f, v, report);
  std::ofstream(r.out / "report.json") << report.dump(2) << "\n";
  if (!o.json_path.empty()) std::ofstream(o.json_path) << report.dump(2) << "\n";
  return v.ok() ? 0 : 1;
}

}  // namespace gyro::hil
