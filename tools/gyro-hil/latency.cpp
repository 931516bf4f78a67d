// gyro-hil latency: both processes in realtime mode (absolute deadlines on
// CLOCK_MONOTONIC) at one wall-clock period beside Debian's cyclictest at the same period
// on the same machine; wake-up latency min/avg/p50/p99/max and deadline misses side by
// side.  SCHED_FIFO (priority 80, as the cyclictest run) and mlockall where permitted,
// for all three.
//  - sample mode (loop.link = "sample"): the device time is scaled so that one 200 kHz
//    control period takes one wall period (--period-us, default 100 us), for --seconds
//    (default 5); cyclictest runs after the pair, so that it measures the machine without
//    the pair's two busy loops on its two cores.
//  - front-end mode (--set loop.link=frontend): true real time, time_scale = 1 (device
//    seconds are wall seconds), at the front end's loop period 1/frontend.loop_rate_Hz
//    (500 us), for --seconds (default 60), cyclictest concurrently with the pair: the
//    pair takes a small part of a core, and the machine (shared, its load changing by the
//    minute) is then measured in the same minute and under the same load as the pair.
//    The runner calibrates, trims and operates (--start) and must end in OPERATE, and the
//    emulator must use at most max_cpu_per_device_s of one core.
#include <signal.h>

#include <chrono>
#include <cmath>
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

// What the run is, from the file, the --set overrides and the options.
struct Plan {
  bool frontend = false;
  double period_us = 100, seconds = 5, scale = 1;
  bool cyclictest_with = false;  // concurrently with the pair (else after it)
  std::vector<std::string> sets;
  RotationProfile rotation;
};

// The run's overrides: two nodes on free ports, both processes in realtime mode, the
// device time scaled (sample mode) or not (front end).  A bad file, --set or option
// fails here, before any process.
Plan make_plan(const LatencyOptions& o) {
  const HilConfig cfg = load_hil_config(o.cfg_path, o.sets);
  Plan p;
  p.frontend = cfg.loop.frontend();
  p.rotation = cfg.model.rotation;
  const double fe_period_us = 1e6 / cfg.frontend.loop_rate_Hz;
  if (p.frontend && o.period_us > 0 && std::abs(o.period_us - fe_period_us) > 1e-6 * fe_period_us)
    throw std::invalid_argument("--period-us " + std::to_string(o.period_us) + ": front-end mode runs at "
                                "1/frontend.loop_rate_Hz = " + std::to_string(fe_period_us) +
                                " us (change frontend.loop_rate_Hz instead)");
  p.period_us = p.frontend ? fe_period_us : (o.period_us > 0 ? o.period_us : 100);
  p.seconds = o.seconds > 0 ? o.seconds : (p.frontend ? 60 : 5);
  p.scale = p.frontend ? 1.0 : 1.0 / (cfg.loop.control_rate_Hz * p.period_us * 1e-6);
  p.cyclictest_with = o.cyclictest.empty() ? p.frontend : o.cyclictest == "with";
  const std::vector<std::uint16_t> ports = free_udp_ports(2);
  if (p.frontend) {  // no ringing start: the board integrates the plant from rest anyway
    p.sets = o.sets;
    p.sets.push_back(ports_set(ports));
    p.sets.push_back("bus.transport=udp");
  } else {
    p.sets = two_node_sets(o.sets, ports);
  }
  p.sets.push_back("loop.mode=realtime");  // [loop]: read by both processes
  p.sets.push_back("loop.time_scale=" + std::to_string(p.scale));
  load_hil_config(o.cfg_path, p.sets);
  return p;
}

// Debian's cyclictest at the period, in the background; its output goes to cyclictest.json.
pid_t start_cyclictest(const Plan& p, const fs::path& out) {
  std::fprintf(stderr, "latency: cyclictest at %.0f us for %.1f s%s ...\n", p.period_us, p.seconds,
               p.cyclictest_with ? ", beside the pair" : "");
  return spawn({"/bin/bash", (fs::path(GYRO_HIL_SOURCE_DIR) / "tools/latency/run-cyclictest.sh").string(), "-i",
                std::to_string(static_cast<int>(std::lround(p.period_us))), "-d", std::to_string(p.seconds)},
               out / "cyclictest.json");
}

json finish_cyclictest(pid_t ct, const Plan& p, const fs::path& out, Codes& rc) {
  rc.ct = wait_for(ct, p.seconds + 60);
  json ctj = last_json_line(out / "cyclictest.json");
  return ctj.is_discarded() ? json::object() : ctj;  // could not run: reported empty
}

// Emulator and runner in realtime mode at the period, side by side, for p.seconds; then
// (or meanwhile) cyclictest.
json run_all(const LatencyOptions& o, const Plan& p, const fs::path& out, Codes& rc) {
  const std::vector<std::string> run = config_args(o.cfg_path, p.sets);
  std::fprintf(stderr, "latency: emulator + runner in realtime (%s) at %.0f us (time scale %.3g) for %.1f s ...\n",
               p.frontend ? "front end" : "sample mode", p.period_us, p.scale, p.seconds);
  remove_stale_reports(out);  // a run that writes none must not read an earlier one
  const pid_t emu = spawn(command(emulator_binary(), run, {"--stats-json", (out / "emulator.json").string(),
                                                           "--fifo", "80"}),
                          out / "emulator.out");
  const pid_t rt = spawn(command(runner_binary(), run, {"--json", (out / "runner.json").string(),
                                                        "--start", "--fifo", "80"}),
                         out / "runner.out");
  const pid_t ct_with = p.cyclictest_with ? start_cyclictest(p, out) : -1;
  std::this_thread::sleep_for(std::chrono::duration<double>(p.seconds));
  rc.rt = stop_process(rt, SIGTERM, 30);
  rc.emu = stop_process(emu, SIGTERM, 30);
  return finish_cyclictest(p.cyclictest_with ? ct_with : start_cyclictest(p, out), p, out, rc);
}

json side(const json& j, const json& loop) {
  return {{"latency_us", loop.value("latency_us", json::object())}, {"overruns", loop.value("overruns", 0)},
          {"periods", loop.value("periods", 0)}, {"sched", loop.value("sched", "")},
          {"cpu_s_per_device_s", loop.value("cpu_s_per_device_s", j.value("cpu_s_per_device_s", 0.0))}};
}

// The runner's OPERATE in the run: its states, and its angle against -int Omega dt.
json runner_operate(const json& rj, const Plan& p) {
  json states = rj.value("states", json::array());
  const std::string last = states.empty() ? "" : states.back().get<std::string>();
  const json op = rj.value("operate", json::object());
  const double t0 = op.value("start_device_s", -1.0), t1 = op.value("end_device_s", 0.0);
  json r = {{"states", states}, {"final_state", last}, {"fault", rj.value("fault", "")},
            {"operated", last == "OPERATE" && rj.value("fault", "") == "none" && t0 >= 0},
            {"operate_start_device_s", t0}, {"operate_end_device_s", t1}};
  if (t0 >= 0 && t1 > t0) {
    const double ideal = p.rotation.ideal_angle(t1) - p.rotation.ideal_angle(t0), phi = op.value("phi_rad", 0.0);
    r["operate_s"] = t1 - t0;
    r["ideal_deg"] = rad2deg(ideal);
    r["phi_deg"] = rad2deg(phi);
    r["angle_err_pct"] = 100 * std::abs(phi - ideal) / std::max(1e-12, std::abs(ideal));
  }
  return r;
}

json make_report(const Plan& p, const json& rj, const json& ej, const json& ctj, const Codes& rc) {
  json report;
  report["link"] = p.frontend ? "frontend" : "sample";
  report["period_us"] = p.period_us;
  report["time_scale"] = p.scale;
  report["duration_s"] = p.seconds;
  report["cyclictest_when"] = p.cyclictest_with ? "with the pair" : "after the pair";
  report["runner"] = side(rj, rj.value("loop", json::object()));
  report["runner"]["operate"] = runner_operate(rj, p);
  report["emulator"] = side(ej, ej);
  const double wall = ej.value("wall_time_s", 0.0);
  report["emulator"]["device_s_per_wall_s"] = wall > 0 ? ej.value("device_time_s", 0.0) / wall : 0.0;
  report["cyclictest"] = ctj;
  report["exit_codes"] = {{"runner", rc.rt}, {"emulator", rc.emu}, {"cyclictest", rc.ct}};
  return report;
}

void print_table(const json& report) {
  auto row = [](const char* name, const json& l, const std::string& extra) {
    std::printf("%-14s %9.1f %8.1f %8.1f %8.1f %9.1f   %s\n", name, l.value("min", NAN), l.value("avg", NAN),
                l.value("p50", NAN), l.value("p99", NAN), l.value("max", NAN), extra.c_str());
  };
  std::printf("wake-up latency at a %.0f us period, %.0f s, time scale %g (us); cyclictest %s\n",
              report["period_us"].get<double>(), report["duration_s"].get<double>(),
              report["time_scale"].get<double>(), report["cyclictest_when"].get<std::string>().c_str());
  std::printf("%-14s %9s %8s %8s %8s %9s   %s\n", "", "min", "avg", "p50", "p99", "max", "periods, misses");
  for (const char* who : {"runner", "emulator"}) {
    const json& r = report[who];
    row(who == std::string("runner") ? "gyro-rt" : "gyro-emulator", r["latency_us"],
        std::to_string(r["periods"].get<long>()) + " periods, " + std::to_string(r["overruns"].get<long>()) +
            " overruns, " + r["sched"].get<std::string>());
  }
  const json& ctj = report["cyclictest"];
  const json lat = ctj.value("latency_us", json::object());
  row("cyclictest", lat.is_object() ? lat : json::object(),
      ctj.value("rt_priority", json()).is_number()
          ? std::to_string(ctj.value("samples", 0L)) + " loops, SCHED_FIFO " + std::to_string(ctj.value("rt_priority", 0))
          : "");
  const json& e = report["emulator"];
  std::printf("gyro-emulator: %.4f s CPU per device second (%.1f %% of a core), %.4f device s per wall s\n",
              e["cpu_s_per_device_s"].get<double>(), 100 * e["cpu_s_per_device_s"].get<double>(),
              e["device_s_per_wall_s"].get<double>());
  std::printf("gyro-rt: %.4f s CPU per device second\n", report["runner"]["cpu_s_per_device_s"].get<double>());
  const json& op = report["runner"]["operate"];
  std::printf("gyro-rt: states %s, final %s%s", op["states"].dump().c_str(), op["final_state"].get<std::string>().c_str(),
              op["operated"].get<bool>() ? ", operated" : ", did not operate");
  if (op.contains("angle_err_pct"))
    std::printf(" %.2f s: phi %.2f deg against -int Omega dt %.2f deg (%.4f %%)", op["operate_s"].get<double>(),
                op["phi_deg"].get<double>(), op["ideal_deg"].get<double>(), op["angle_err_pct"].get<double>());
  std::printf("\n");
}

}  // namespace

// Exit 0 when the runner ends cleanly, the emulator exits 0, cyclictest ran or was not
// permitted here (3), and both loops ran; else 1.  Sample mode: the runner may also end
// with a fault latched (3: the realtime run is for latency, and a deadline fault on a
// loaded machine is what it measures).  Front-end mode: the runner must end in OPERATE
// with no fault, and the emulator use at most o.max_cpu_per_device_s.
int cmd_latency(const LatencyOptions& o) {
  const fs::path out(o.out_dir);
  fs::create_directories(out);
  const Plan p = make_plan(o);
  Codes rc;
  const json ctj = run_all(o, p, out, rc);
  const json rj = read_json(out / "runner.json"), ej = read_json(out / "emulator.json");
  json report = make_report(p, rj, ej, ctj, rc);
  print_table(report);
  const double cpu = report["emulator"]["cpu_s_per_device_s"].get<double>();
  bool ok = (rc.rt == 0 || (!p.frontend && rc.rt == 3)) && rc.emu == 0 && (rc.ct == 0 || rc.ct == 3) &&
            report["runner"]["periods"].get<long>() > 0 && report["emulator"]["periods"].get<long>() > 0;
  if (p.frontend) {
    const bool cpu_ok = cpu > 0 && cpu <= o.max_cpu_per_device_s;
    std::printf("latency: emulator CPU %.4f s per device s %s %g\n", cpu, cpu_ok ? "<=" : "NOT <=",
                o.max_cpu_per_device_s);
    ok = ok && cpu_ok && report["runner"]["operate"]["operated"].get<bool>();
  }
  report["pass"] = ok;
  std::ofstream(out / "report.json") << report.dump(2) << "\n";
  if (!o.json_path.empty()) std::ofstream(o.json_path) << report.dump(2) << "\n";
  std::printf("latency: %s (exit codes runner %d, emulator %d, cyclictest %d)\n", ok ? "PASS" : "FAIL", rc.rt,
              rc.emu, rc.ct);
  return ok ? 0 : 1;
}

}  // namespace gyro::hil
