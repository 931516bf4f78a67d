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

// gyro-hil latency (tools/gyro-hil/latency.cpp).  0 and "": the mode's default.
struct LatencyOptions {
  std::string cfg_path;
  Sets sets;
  double period_us = 0;     // sample mode: 100 us; front end: 1/frontend.loop_rate_Hz (the only one)
  double seconds = 0;       // sample mode: 5 s; front end: 60 s
  std::string cyclictest;   // "with" the pair or "after" it; sample mode: after, front end: with
  double max_cpu_per_device_s = 0.5;  // front end: the emulator's CPU per device second
  std::string out_dir = "out/latency";
  std::string json_path;
};

// gyro-hil accuracy (tools/gyro-hil/accuracy.cpp): the runs are in process, in lockstep.
struct AccuracyOptions {
  std::string cfg_path;
  Sets sets;
  std::string profile = "realistic";  // realistic: 1000 deg/s + 200 deg/s at 10 Hz; config: [rotation]
  double operate_s = 1.0;             // device seconds of OPERATE after the angle's reference
  double perturb_h_rel = 0.01, perturb_alpha_deg = 30, perturb_at_s = 0.5;  // Fig. 11's 1 %
  double drift_s = 10;                // front end: the drift's length (0: no drift runs)
  double drift_h_rel_per_s = 0.001;   // ... h/kn grows at this rate (1 % over 10 s) ...
  double drift_from_s = 0.2;          // ... from this time after the reference
  bool skip_sample = false;
  bool strict_sample = false;         // count the sample mode's max |phi - truth| check
  double max_angle_err_pct = 0.1;     // front end: |phi - ideal| at the end, % of the angle
  double max_truth_err_deg = 0.2;     // max |phi - truth| after 10 ms
  double max_drift_ratio = 0.2;       // u_Q's 2theta part at the drift's end: re-trim / no re-trim
  std::string out_dir = "out/accuracy";
  std::string json_path;
  std::string frames_csv;             // front end: the operate run's ticks as CSV (AccuracyCase)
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
int cmd_accuracy(const AccuracyOptions& o);

}  // namespace gyro::hil
