// gyro-hil: hardware-in-the-loop runs of the gyro emulator and runner.
// Every subcommand: [--config FILE (config/gyro-hil.toml)] [--set table.key=value]...
// (passed on to the processes it starts) [--print-config [--markdown]].
//   gyro-hil demo [--out DIR] [--json FILE]
//   gyro-hil bench --transport udp|socketcan --periods N [--json FILE]
//   gyro-hil latency [--period-us P] [--seconds S] [--cyclictest with|after] [--json FILE]
//                    (--set loop.link=frontend: true real time at the front end's loop period)
//   gyro-hil soak --periods N [--out DIR] [--json FILE]
//   gyro-hil accuracy [--operate-s S] [--drift-s S] [--skip-sample] [--json FILE] [--frames CSV]   in process
//   gyro-hil record --config FILE --seconds T [--out DIR]   calibration's ring-down as bus.log
// Exit codes: 0 pass, 1 a run that failed its checks (or a process that exited badly),
// 2 an error before or around the run.
#include <CLI/CLI.hpp>
#include <signal.h>

#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "commands.hpp"
#include "procs.hpp"

using namespace gyro::hil;

namespace {

// What every subcommand takes besides its own options.
struct Common {
  bool print_config = false, markdown = false;
};

void add_common(CLI::App* sub, std::string& cfg_path, Sets& sets, Common& c) {
  sub->add_option("--set", sets, "table.key=value: override one configuration key, here and in the processes started (repeatable)");
  sub->add_flag("--print-config", c.print_config, "print every key of the configuration with its default, unit, range and meaning");
  sub->add_flag("--markdown", c.markdown, "with --print-config: as a markdown table (README.md's)");
  cfg_path = default_config();
}

// The demo's and record's own options are [demo] and [bus] keys: given as text, they
// become overrides placed before the command line's --set.
struct DemoFlags {
  std::string operate_s, transport, interface;
  void apply(Sets& sets) const {
    Sets s;
    if (!operate_s.empty()) s.push_back("demo.operate_s=" + operate_s);
    if (!transport.empty()) s.push_back("demo.transport=" + transport);
    if (!interface.empty()) s.push_back("bus.interface=" + interface);
    sets.insert(sets.begin(), s.begin(), s.end());
  }
};

CLI::App* add_demo(CLI::App& app, DemoCommandOptions& o, DemoFlags& f, Common& c) {
  auto* demo = app.add_subcommand("demo", "calibrate, trim and operate the emulated device over the bus");
  add_common(demo, o.cfg_path, o.sets, c);
  demo->add_option("--config", o.cfg_path, "configuration file");
  demo->add_option("--out", o.out_dir, "output folder: bus.log (candump -L), report.json, process logs");
  demo->add_option("--json", o.json_path, "write the report here too");
  demo->add_option("--operate-s", f.operate_s, "device seconds of OPERATE (--set demo.operate_s=S)");
  demo->add_option("--transport", f.transport, "auto (vcan0 when it exists, else udp) | udp | socketcan (--set demo.transport=T)")
      ->check(CLI::IsMember({"auto", "udp", "socketcan"}));
  demo->add_option("--interface", f.interface, "SocketCAN interface (--set bus.interface=I)");
  return demo;
}

CLI::App* add_record(CLI::App& app, DemoCommandOptions& o, DemoFlags& f, Common& c) {
  auto* rec = app.add_subcommand("record", "start a calibration over the bus and keep the first T device seconds "
                                           "as a candump -L log (bus.log), e.g. for gyro-analyze discrepancy");
  add_common(rec, o.cfg_path, o.sets, c);
  rec->add_option("--config", o.cfg_path, "configuration file");
  rec->add_option("--seconds", o.record_s, "device seconds to record")->check(CLI::Range(1e-3, 100.0));
  rec->add_option("--out", o.out_dir, "output folder: bus.log, process logs");
  rec->add_option("--transport", f.transport, "auto | udp | socketcan (--set demo.transport=T)")
      ->check(CLI::IsMember({"auto", "udp", "socketcan"}));
  rec->add_option("--interface", f.interface, "SocketCAN interface (--set bus.interface=I)");
  return rec;
}

CLI::App* add_latency(CLI::App& app, LatencyOptions& o, Common& c) {
  auto* lat = app.add_subcommand("latency", "realtime mode: wake-up latency of both processes beside cyclictest "
                                            "(--set loop.link=frontend: the front end in true real time)");
  add_common(lat, o.cfg_path, o.sets, c);
  lat->add_option("--config", o.cfg_path, "configuration file");
  lat->add_option("--period-us", o.period_us, "sample mode: wall-clock period of both loops (us, default 100); "
                                              "front end: 1/frontend.loop_rate_Hz only")
      ->check(CLI::Range(20.0, 100000.0));
  lat->add_option("--seconds", o.seconds, "duration (default: sample mode 5 s, front end 60 s)")
      ->check(CLI::Range(0.5, 3600.0));
  lat->add_option("--cyclictest", o.cyclictest, "with: beside the pair; after: once the pair has stopped "
                                                "(default: front end with, sample mode after)")
      ->check(CLI::IsMember({"with", "after"}));
  lat->add_option("--max-cpu", o.max_cpu_per_device_s, "front end: fail when the emulator uses more CPU seconds "
                                                        "per device second")->check(CLI::Range(0.0, 64.0));
  lat->add_option("--out", o.out_dir, "output folder");
  lat->add_option("--json", o.json_path, "write the report as JSON");
  return lat;
}

CLI::App* add_bench(CLI::App& app, BenchOptions& o, Common& c) {
  auto* bench = app.add_subcommand("bench", "lockstep throughput against a bare UDP ping-pong");
  add_common(bench, o.cfg_path, o.sets, c);
  bench->add_option("--config", o.cfg_path, "configuration file");
  bench->add_option("--transport", o.transport, "udp | socketcan")->check(CLI::IsMember({"udp", "socketcan"}));
  bench->add_option("--periods", o.periods, "lockstep periods to run")->check(CLI::Range(100L, 1000000000L));
  bench->add_option("--out", o.out_dir, "output folder");
  bench->add_option("--json", o.json_path, "write the report as JSON");
  return bench;
}

CLI::App* add_soak(CLI::App& app, SoakOptions& o, Common& c) {
  auto* soak = app.add_subcommand("soak", "long lockstep run over udp: frames lost, memory growth, loop statistics");
  add_common(soak, o.cfg_path, o.sets, c);
  soak->add_option("--config", o.cfg_path, "configuration file");
  soak->add_option("--periods", o.periods, "lockstep periods to run")->check(CLI::Range(1000L, 10000000000L));
  soak->add_option("--out", o.out_dir, "output folder");
  soak->add_option("--json", o.json_path, "write the report as JSON");
  soak->add_option("--progress-s", o.progress_s, "seconds between progress lines")->check(CLI::Range(0.2, 3600.0));
  soak->add_option("--max-rss-growth-kib", o.max_rss_growth_kib, "fail if VmRSS or VmHWM of either grows more (KiB)");
  return soak;
}

CLI::App* add_accuracy(CLI::App& app, AccuracyOptions& o, Common& c) {
  auto* acc = app.add_subcommand("accuracy", "front-end mode against sample mode in process (lockstep): the angle "
                                             "against -int Omega dt and the truth, and a slow drift of h");
  add_common(acc, o.cfg_path, o.sets, c);
  acc->add_option("--config", o.cfg_path, "configuration file");
  acc->add_option("--profile", o.profile, "realistic (1000 deg/s + 200 deg/s at 10 Hz) | config ([rotation])")
      ->check(CLI::IsMember({"realistic", "config"}));
  acc->add_option("--operate-s", o.operate_s, "device seconds of OPERATE after the angle's reference")
      ->check(CLI::Range(0.02, 100.0));
  acc->add_option("--perturb-h-rel", o.perturb_h_rel, "the in-run perturbation h2/kn (0: none)");
  acc->add_option("--perturb-at-s", o.perturb_at_s, "... added this long after the reference")->check(CLI::Range(0.0, 100.0));
  acc->add_option("--drift-s", o.drift_s, "front end: the drift's length, device s (0: no drift runs)")
      ->check(CLI::Range(0.0, 100.0));
  acc->add_option("--drift-h-rel-per-s", o.drift_h_rel_per_s, "front end: h/kn's drift rate (1/s)");
  acc->add_flag("--skip-sample", o.skip_sample, "front-end mode only");
  acc->add_flag("--strict-sample", o.strict_sample, "count the sample mode's max |phi - truth| check in the verdict");
  acc->add_option("--max-angle-err-pct", o.max_angle_err_pct, "front end: pass limit of the angle error at the end (%)");
  acc->add_option("--max-truth-err-deg", o.max_truth_err_deg, "pass limit of max |phi - truth| after 10 ms (deg)");
  acc->add_option("--max-drift-ratio", o.max_drift_ratio, "pass limit of u_Q at the drift's end, re-trim / none");
  acc->add_option("--out", o.out_dir, "output folder (accuracy.json)");
  acc->add_option("--json", o.json_path, "write the report here too");
  acc->add_option("--frames", o.frames_csv,
                  "front end: every tick's telemetry, truth and AngleRate of the operate run as CSV (offline replay)");
  return acc;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gyro-hil: hardware-in-the-loop runs of the gyro emulator and runner"};
  app.require_subcommand(1);
  Common common;
  DemoCommandOptions demo_o, rec_o;
  DemoFlags demo_f, rec_f;
  rec_o.out_dir = "out/record";
  rec_o.record_s = 0.05;
  BenchOptions bench_o;
  LatencyOptions lat_o;
  SoakOptions soak_o;
  AccuracyOptions acc_o;
  auto* demo = add_demo(app, demo_o, demo_f, common);
  auto* lat = add_latency(app, lat_o, common);
  auto* bench = add_bench(app, bench_o, common);
  auto* soak = add_soak(app, soak_o, common);
  auto* rec = add_record(app, rec_o, rec_f, common);
  auto* acc = add_accuracy(app, acc_o, common);
  CLI11_PARSE(app, argc, argv);
  signal(SIGPIPE, SIG_IGN);
  if (common.print_config) {
    if (common.markdown) gyro::params::print_markdown(std::cout, hil_tables());
    else gyro::params::print_toml(std::cout, hil_tables(), "gyro-hil configuration (gyro-hil demo --print-config)");
    return 0;
  }
  demo_f.apply(demo_o.sets);
  rec_f.apply(rec_o.sets);
  try {
    if (*demo) return cmd_demo(demo_o);
    if (*lat) return cmd_latency(lat_o);
    if (*bench) return cmd_bench(bench_o);
    if (*rec) return cmd_demo(rec_o);
    if (*soak) return cmd_soak(soak_o);
    if (*acc) return cmd_accuracy(acc_o);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gyro-hil: error: %s\n", e.what());
    return 2;
  }
  return 0;
}
