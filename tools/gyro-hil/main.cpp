// gyro-hil: hardware-in-the-loop runs of the gyro emulator and runner.
// Every subcommand: [--config FILE (config/gyro-hil.toml)] [--set table.key=value]...
// (passed on to the processes it starts) [--print-config [--markdown]].
//   gyro-hil demo [--out DIR] [--json FILE]
//   gyro-hil bench --transport udp|socketcan --periods N [--json FILE]
//   gyro-hil latency [--period-us P] [--seconds S] [--json FILE]
//   gyro-hil soak --periods N [--out DIR] [--json FILE]
//   gyro-hil record --config FILE --seconds T [--out DIR]   calibration's ring-down as bus.log
#include <CLI/CLI.hpp>
#include <signal.h>

#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "procs.hpp"

namespace gyro::hil {
using Sets = std::vector<std::string>;
int cmd_demo(const std::string& cfg_path, const Sets& sets, const std::string& out_dir, const std::string& json_path,
             double record_s = 0);
int cmd_latency(const std::string& cfg_path, const Sets& sets, double period_us, double seconds,
                const std::string& out_dir, const std::string& json_path);
int cmd_bench(const std::string& cfg_path, const Sets& sets, const std::string& transport, long periods,
              const std::string& out_dir, const std::string& json_path);
int cmd_soak(const std::string& cfg_path, const Sets& sets, long periods, const std::string& out_dir,
             const std::string& json_path, double progress_s, long max_rss_growth_kib);
}  // namespace gyro::hil

int main(int argc, char** argv) {
  CLI::App app{"gyro-hil: hardware-in-the-loop runs of the gyro emulator and runner"};
  app.require_subcommand(1);
  std::string cfg = gyro::hil::default_config(), out = "out/demo", json_path;
  std::vector<std::string> sets;
  bool print_config = false, markdown = false;
  std::string operate_s;
  auto* demo = app.add_subcommand("demo", "calibrate, trim and operate the emulated device over the bus");
  demo->add_option("--config", cfg, "template configuration (ports are replaced)");
  demo->add_option("--out", out, "output folder: bus.log (candump -L), report.json, process logs");
  demo->add_option("--json", json_path, "write the report here too");
  demo->add_option("--operate-s", operate_s, "device seconds of OPERATE (--set demo.operate_s=S)");
  std::string demo_transport, iface;
  demo->add_option("--transport", demo_transport, "auto (vcan0 when it exists, else udp) | udp | socketcan (--set demo.transport=T)")
      ->check(CLI::IsMember({"auto", "udp", "socketcan"}));
  demo->add_option("--interface", iface, "SocketCAN interface (--set bus.interface=I)");
  double period_us = 100, seconds = 5;
  std::string lat_out = "out/latency";
  auto* lat = app.add_subcommand("latency", "realtime mode: wake-up latency of both processes beside cyclictest");
  lat->add_option("--config", cfg, "template configuration");
  lat->add_option("--period-us", period_us, "wall-clock period of both loops (us)")->check(CLI::Range(20.0, 100000.0));
  lat->add_option("--seconds", seconds, "duration")->check(CLI::Range(0.5, 3600.0));
  lat->add_option("--out", lat_out, "output folder");
  lat->add_option("--json", json_path, "write the report as JSON");
  std::string transport = "udp", bench_out = "out/bench-hil";
  long periods = 100000;
  auto* bench = app.add_subcommand("bench", "lockstep throughput against a bare UDP ping-pong");
  bench->add_option("--config", cfg, "template configuration");
  bench->add_option("--transport", transport, "udp | socketcan")->check(CLI::IsMember({"udp", "socketcan"}));
  bench->add_option("--periods", periods, "lockstep periods to run")->check(CLI::Range(100L, 1000000000L));
  bench->add_option("--out", bench_out, "output folder");
  bench->add_option("--json", json_path, "write the report as JSON");
  long soak_periods = 10000000, soak_growth_kib = 1024;
  double soak_progress_s = 10;
  std::string soak_out = "out/soak";
  auto* soak = app.add_subcommand("soak", "long lockstep run over udp: frames lost, memory growth, loop statistics");
  soak->add_option("--config", cfg, "template configuration");
  soak->add_option("--periods", soak_periods, "lockstep periods to run")->check(CLI::Range(1000L, 10000000000L));
  soak->add_option("--out", soak_out, "output folder");
  soak->add_option("--json", json_path, "write the report as JSON");
  soak->add_option("--progress-s", soak_progress_s, "seconds between progress lines")->check(CLI::Range(0.2, 3600.0));
  soak->add_option("--max-rss-growth-kib", soak_growth_kib, "fail if VmRSS or VmHWM of either grows more (KiB)");
  double record_s = 0.05;
  std::string rec_out = "out/record";
  auto* rec = app.add_subcommand("record", "start a calibration over the bus and keep the first T device seconds "
                                           "as a candump -L log (bus.log), e.g. for gyro-analyze discrepancy");
  rec->add_option("--config", cfg, "template configuration (ports are replaced)");
  rec->add_option("--seconds", record_s, "device seconds to record")->check(CLI::Range(1e-3, 100.0));
  rec->add_option("--out", rec_out, "output folder: bus.log, process logs");
  rec->add_option("--transport", demo_transport, "auto | udp | socketcan")->check(CLI::IsMember({"auto", "udp", "socketcan"}));
  rec->add_option("--interface", iface, "SocketCAN interface");
  for (CLI::App* sub : {demo, lat, bench, soak, rec}) {
    sub->add_option("--set", sets, "table.key=value: override one configuration key, here and in the processes started (repeatable)");
    sub->add_flag("--print-config", print_config, "print every key of the configuration with its default, unit, range and meaning");
    sub->add_flag("--markdown", markdown, "with --print-config: as a markdown table (README.md's)");
  }
  CLI11_PARSE(app, argc, argv);
  signal(SIGPIPE, SIG_IGN);
  if (print_config) {
    if (markdown) gyro::params::print_markdown(std::cout, gyro::hil::hil_tables());
    else gyro::params::print_toml(std::cout, gyro::hil::hil_tables(), "gyro-hil configuration (gyro-hil demo --print-config)");
    return 0;
  }
  // The demo's own options are [demo] and [bus] keys: as overrides, before --set's.
  std::vector<std::string> demo_sets;
  if (!operate_s.empty()) demo_sets.push_back("demo.operate_s=" + operate_s);
  if (!demo_transport.empty()) demo_sets.push_back("demo.transport=" + demo_transport);
  if (!iface.empty()) demo_sets.push_back("bus.interface=" + iface);
  demo_sets.insert(demo_sets.end(), sets.begin(), sets.end());
  try {
    if (*demo) return gyro::hil::cmd_demo(cfg, demo_sets, out, json_path);
    if (*lat) return gyro::hil::cmd_latency(cfg, sets, period_us, seconds, lat_out, json_path);
    if (*bench) return gyro::hil::cmd_bench(cfg, sets, transport, periods, bench_out, json_path);
    if (*rec) return gyro::hil::cmd_demo(cfg, demo_sets, rec_out, json_path, record_s);
    if (*soak) return gyro::hil::cmd_soak(cfg, sets, soak_periods, soak_out, json_path, soak_progress_s, soak_growth_kib);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gyro-hil: error: %s\n", e.what());
    return 2;
  }
  return 0;
}
