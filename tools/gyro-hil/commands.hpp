// The gyro-hil subcommands and their options (filled by main.cpp from the command line).
// Every one runs from one configuration file (config/gyro-hil.toml by default) and the
// --set overrides it passes on to the processes it starts (no run writes a file of its
// own).  DemoOptions, the [demo] table, is procs.hpp's.
#pragma once

#include <string>
#include <vector>

namespace gyro::hil {

using Sets = std::vector<std::string>;

// gyro-hil demo and record.  --operate-s, --transport and --interface are [demo] and
// [bus] keys: main.cpp puts them in `sets` (before the command line's --set).
struct DemoCommandOptions {
  std::string cfg_path;
  Sets sets;
  std::string out_dir = "out/demo";
  std::string json_path;       // the report here too ("" none)
  double record_s = 0;         // > 0: `gyro-hil record`, stop at this device time
};

struct BenchOptions {
  std::string cfg_path;
  Sets sets;
  std::string transport = "udp";
  long periods = 100000;
  std::string out_dir = "out/bench-hil";
  std::string json_path;
};

struct LatencyOptions {
  std::string cfg_path;
  Sets sets;
  double period_us = 100;
  double seconds = 5;
  std::string out_dir = "out/latency";
  std::string json_path;
};

struct SoakOptions {
  std::string cfg_path;
  Sets sets;
  long periods = 10000000;
  std::string out_dir = "out/soak";
  std::string json_path;
  double progress_s = 10;
  long max_rss_growth_kib = 1024;
};

int cmd_demo(const DemoCommandOptions& o);
int cmd_bench(const BenchOptions& o);
int cmd_latency(const LatencyOptions& o);
int cmd_soak(const SoakOptions& o);

}  // namespace gyro::hil
