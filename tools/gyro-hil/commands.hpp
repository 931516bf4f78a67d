// The gyro-hil subcommands and their options (filled by main.cpp from the command line).
#pragma once

#include <string>

namespace gyro::hil {

struct DemoOptions {
  std::string cfg_tmpl;        // template configuration (ports are replaced)
  std::string out_dir = "out/demo";
  std::string json_path;       // the report here too ("" none)
  double operate_s = 0.1;      // device seconds of OPERATE
  std::string transport = "auto";  // auto | udp | socketcan
  std::string interface = "vcan0";
  double record_s = 0;         // > 0: `gyro-hil record`, stop at this device time
};

struct BenchOptions {
  std::string cfg_tmpl;
  std::string transport = "udp";
  long periods = 100000;
  std::string out_dir = "out/bench-hil";
  std::string json_path;
};

struct LatencyOptions {
  std::string cfg_tmpl;
  double period_us = 100;
  double seconds = 5;
  std::string out_dir = "out/latency";
  std::string json_path;
};

struct SoakOptions {
  std::string cfg_tmpl;
  long periods = 10000000;
  std::string out_dir = "out/soak";
  std::string json_path;
  double progress_s = 10;
  long max_rss_growth_kib = 1024;
};

int cmd_demo(const DemoOptions& o);
int cmd_bench(const BenchOptions& o);
int cmd_latency(const LatencyOptions& o);
int cmd_soak(const SoakOptions& o);

}  // namespace gyro::hil
