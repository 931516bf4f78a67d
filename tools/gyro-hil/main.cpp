// gyro-hil: hardware-in-the-loop runs of the gyro emulator and runner.
//   gyro-hil demo [--config config/demo.toml] [--out DIR] [--json FILE]
//   gyro-hil bench --transport udp|socketcan --periods N [--json FILE]
//   gyro-hil latency [--period-us P] [--seconds S] [--json FILE]
//   gyro-hil soak --periods N [--out DIR] [--json FILE]
//   gyro-hil record --config FILE --seconds T [--out DIR]   calibration's ring-down as bus.log
// Exit codes: 0 pass, 1 a run that failed its checks (or a process that exited badly),
// 2 an error before or around the run.
#include <CLI/CLI.hpp>
#include <signal.h>

#include <cstdio>
#include <string>

#include "commands.hpp"

using namespace gyro::hil;

namespace {

const std::string kDefaultConfig = std::string(GYRO_HIL_SOURCE_DIR) + "/config/demo.toml";

CLI::App* add_demo(CLI::App& app, DemoOptions& o) {
  auto* demo = app.add_subcommand("demo", "calibrate, trim and operate the emulated device over the bus");
  demo->add_option("--config", o.cfg_tmpl, "template configuration (ports are replaced)");
  demo->add_option("--out", o.out_dir, "output folder: bus.log (candump -L), report.json, process logs");
  demo->add_option("--json", o.json_path, "write the report here too");
  demo->add_option("--operate-s", o.operate_s, "device seconds of OPERATE");
  demo->add_option("--transport", o.transport, "auto (vcan0 when it exists, else udp) | udp | socketcan")
      ->check(CLI::IsMember({"auto", "udp", "socketcan"}));
  demo->add_option("--interface", o.interface, "SocketCAN interface");
  return demo;
}

CLI::App* add_record(CLI::App& app, DemoOptions& o) {
  auto* rec = app.add_subcommand("record", "start a calibration over the bus and keep the first T device seconds "
                                           "as a candump -L log (bus.log), e.g. for gyro-analyze discrepancy");
  rec->add_option("--config", o.cfg_tmpl, "template configuration (ports are replaced)");
  rec->add_option("--seconds", o.record_s, "device seconds to record")->check(CLI::Range(1e-3, 100.0));
  rec->add_option("--out", o.out_dir, "output folder: bus.log, process logs");
  rec->add_option("--transport", o.transport, "auto | udp | socketcan")->check(CLI::IsMember({"auto", "udp", "socketcan"}));
  rec->add_option("--interface", o.interface, "SocketCAN interface");
  return rec;
}

CLI::App* add_latency(CLI::App& app, LatencyOptions& o) {
  auto* lat = app.add_subcommand("latency", "realtime mode: wake-up latency of both processes beside cyclictest");
  lat->add_option("--config", o.cfg_tmpl, "template configuration");
  lat->add_option("--period-us", o.period_us, "wall-clock period of both loops (us)")->check(CLI::Range(20.0, 100000.0));
  lat->add_option("--seconds", o.seconds, "duration")->check(CLI::Range(0.5, 3600.0));
  lat->add_option("--out", o.out_dir, "output folder");
  lat->add_option("--json", o.json_path, "write the report as JSON");
  return lat;
}

CLI::App* add_bench(CLI::App& app, BenchOptions& o) {
  auto* bench = app.add_subcommand("bench", "lockstep throughput against a bare UDP ping-pong");
  bench->add_option("--config", o.cfg_tmpl, "template configuration");
  bench->add_option("--transport", o.transport, "udp | socketcan")->check(CLI::IsMember({"udp", "socketcan"}));
  bench->add_option("--periods", o.periods, "lockstep periods to run")->check(CLI::Range(100L, 1000000000L));
  bench->add_option("--out", o.out_dir, "output folder");
  bench->add_option("--json", o.json_path, "write the report as JSON");
  return bench;
}

CLI::App* add_soak(CLI::App& app, SoakOptions& o) {
  auto* soak = app.add_subcommand("soak", "long lockstep run over udp: frames lost, memory growth, loop statistics");
  soak->add_option("--config", o.cfg_tmpl, "template configuration");
  soak->add_option("--periods", o.periods, "lockstep periods to run")->check(CLI::Range(1000L, 10000000000L));
  soak->add_option("--out", o.out_dir, "output folder");
  soak->add_option("--json", o.json_path, "write the report as JSON");
  soak->add_option("--progress-s", o.progress_s, "seconds between progress lines")->check(CLI::Range(0.2, 3600.0));
  soak->add_option("--max-rss-growth-kib", o.max_rss_growth_kib, "fail if VmRSS or VmHWM of either grows more (KiB)");
  return soak;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gyro-hil: hardware-in-the-loop runs of the gyro emulator and runner"};
  app.require_subcommand(1);
  DemoOptions demo_o, rec_o;
  rec_o.out_dir = "out/record";
  rec_o.record_s = 0.05;
  BenchOptions bench_o;
  LatencyOptions lat_o;
  SoakOptions soak_o;
  demo_o.cfg_tmpl = rec_o.cfg_tmpl = bench_o.cfg_tmpl = lat_o.cfg_tmpl = soak_o.cfg_tmpl = kDefaultConfig;
  auto* demo = add_demo(app, demo_o);
  auto* lat = add_latency(app, lat_o);
  auto* bench = add_bench(app, bench_o);
  auto* soak = add_soak(app, soak_o);
  auto* rec = add_record(app, rec_o);
  CLI11_PARSE(app, argc, argv);
  signal(SIGPIPE, SIG_IGN);
  try {
    if (*demo) return cmd_demo(demo_o);
    if (*lat) return cmd_latency(lat_o);
    if (*bench) return cmd_bench(bench_o);
    if (*rec) return cmd_demo(rec_o);
    if (*soak) return cmd_soak(soak_o);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gyro-hil: error: %s\n", e.what());
    return 2;
  }
  return 0;
}
