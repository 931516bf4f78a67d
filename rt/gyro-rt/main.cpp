// gyro-rt: the HIL runner process.  A thin main: configuration, transport, and the pacing
// policy around Runner::cycle().
//   lockstep (default): wait for the next frame (bounded by the sample deadline), cycle.
//   realtime: absolute deadlines on CLOCK_MONOTONIC (clock_nanosleep TIMER_ABSTIME,
//             next += period), wake-up latency and overruns measured.
//   gyro-rt --config FILE [--set table.key=value]... [--mode lockstep|realtime] [--start] [--json FILE]
//   gyro-rt --print-config [--markdown]
#include <CLI/CLI.hpp>
#include <sched.h>
#include <sys/mman.h>
#include <time.h>

#include <cerrno>
#include <cmath>
#include <cstring>

#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <iostream>
#include <vector>

#include "gyro/bus/socketcan.hpp"
#include "gyro/bus/bitrate.hpp"
#include "gyro/bus/udp_bus.hpp"
#include "gyro/runner/runner.hpp"
#include "gyro/runner/runner_config.hpp"

using namespace gyro;
using json = nlohmann::json;

namespace {
std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

double mono_s() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// One line gyro-hil soak reads (tools/gyro-hil/soak.cpp, read_progress).
void print_progress(const RunnerCounters& c) {
  std::fprintf(stderr, "gyro-rt: progress: samples %llu periods %llu lost %llu bad %llu stale %llu resends %llu\n",
               static_cast<unsigned long long>(c.samples), static_cast<unsigned long long>(c.periods),
               static_cast<unsigned long long>(c.samples_lost), static_cast<unsigned long long>(c.bad_frames),
               static_cast<unsigned long long>(c.stale_samples), static_cast<unsigned long long>(c.drive_resends));
}

struct Loaded {
  RunnerConfig rc;
  bus::BusConfig bc;
  std::string mode = "lockstep";
  std::size_t node = 0;
  double time_scale = 1.0;
};

Loaded load(const std::string& path, const std::vector<std::string>& sets) {
  const RunnerSetup s = load_runner_setup(path, params::parse_overrides(sets));
  Loaded L;
  L.rc = s.runner;
  L.bc = s.bus;
  L.mode = s.loop.mode;
  L.node = s.runner.node;
  L.time_scale = s.loop.time_scale;
  return L;
}

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(p * static_cast<double>(v.size())))];
}
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gyro-rt: the gyro-hil real-time runner"};
  std::string cfg_path, json_path, mode;
  bool start = false;
  long max_periods = 0, progress_every = 0;
  int fifo = 0;
  std::vector<std::string> sets;
  bool print_config = false, markdown = false;
  app.add_option("--config", cfg_path, "TOML configuration");
  app.add_option("--set", sets, "table.key=value: override one configuration key (repeatable)");
  app.add_flag("--print-config", print_config, "print every key of the configuration with its default, unit, range and meaning");
  app.add_flag("--markdown", markdown, "with --print-config: as a markdown table");
  app.add_option("--mode", mode, "lockstep | realtime (overrides [loop].mode)");
  app.add_flag("--start", start, "start a calibration at once (else wait for the command)");
  app.add_option("--json", json_path, "write the statistics and results as JSON at exit");
  app.add_option("--max-periods", max_periods, "stop after N periods with a sample (0: no limit)");
  app.add_option("--progress-every", progress_every, "print a progress line to stderr every N samples (0: none)");
  app.add_option("--fifo", fifo, "realtime: SCHED_FIFO priority 1..99 and mlockall, when permitted")
      ->check(CLI::Range(0, 99));
  CLI11_PARSE(app, argc, argv);
  if (print_config) {
    if (markdown) params::print_markdown(std::cout, runner_tables());
    else params::print_toml(std::cout, runner_tables(), "gyro-rt configuration (gyro-rt --print-config)");
    return 0;
  }
  if (cfg_path.empty()) {
    std::fprintf(stderr, "gyro-rt: error: --config FILE is required\n");
    return 2;
  }
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  try {
    Loaded L = load(cfg_path, sets);
    if (!mode.empty()) L.mode = mode;
    L.rc.lockstep = L.mode == "lockstep";
    std::string err;
    std::unique_ptr<bus::Transport> bus_;
    if (L.bc.transport == "udp") {
      bus_ = bus::UdpBus::open(L.bc, L.node, err);
    } else if (L.bc.transport == "socketcan") {
      // The runner listens to samples and commands only (the kernel filters the rest).
      bus_ = bus::SocketCanBus::open(L.bc.interface, {L.bc.ids.sample, L.bc.ids.command}, err, L.bc.extended_ids);
    } else {
      err = "unknown transport \"" + L.bc.transport + "\" (udp | socketcan)";
    }
    if (!bus_) throw std::runtime_error(err);
    const bus::FrameCodec codec(L.bc);
    Runner run(L.rc, codec, *bus_);
    // What a physical CAN FD bus would need: a sample and a drive frame every period.
    const double frames_per_s = 2.0 * L.rc.control_rate_Hz * L.time_scale;
    const double load = bus::canfd_bus_load(frames_per_s, bus::kSampleLen);
    const double max_rate_Hz = 1.0 / (2.0 * bus::canfd_frame_time_s(bus::kSampleLen));
    if (load > 0.7)
      std::fprintf(stderr,
                   "gyro-rt: warning: %.0f frames/s of 48 bytes need %.1fx a 1/8 Mbit/s CAN FD bus; only vcan or the "
                   "UDP bus can carry this (a physical bus holds a control rate of at most %.0f Hz)\n",
                   frames_per_s, load, 0.7 * max_rate_Hz);
    std::string sched = "other";
    if (fifo > 0 && !L.rc.lockstep) {
      sched_param sp{};
      sp.sched_priority = fifo;
      if (sched_setscheduler(0, SCHED_FIFO, &sp) == 0) sched = "fifo:" + std::to_string(fifo);
      else std::fprintf(stderr, "gyro-rt: SCHED_FIFO not permitted (%s); running SCHED_OTHER\n", std::strerror(errno));
      if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) sched += "+mlockall";
    }
    if (start) run.command(bus::CommandCode::StartCalibration);
    const double period = 1.0 / (L.rc.control_rate_Hz * L.time_scale);
    std::vector<double> lat_us;
    lat_us.reserve(1 << 20);
    long overruns = 0, resyncs = 0;
    const double t_start = mono_s();
    timespec next;
    clock_gettime(CLOCK_MONOTONIC, &next);
    double t_first = -1;  // the loop's rate is counted from the first sample on
    long next_progress = progress_every;

    while (!g_stop && !run.stop_requested() &&
           (max_periods == 0 || static_cast<long>(run.counters().samples) < max_periods)) {
      if (t_first < 0 && run.counters().samples > 0) {
        t_first = mono_s();

      }
      if (progress_every > 0 && static_cast<long>(run.counters().samples) >= next_progress) {
        print_progress(run.counters());
        next_progress += progress_every;
      }
      if (L.rc.lockstep) {
        // Lockstep pacing: the device time advances only when we answer, so wait (bounded,
        // to stay responsive to signals and to the sample deadline) for the next frame.
        run.cycle(mono_s(), std::chrono::milliseconds(2));
      } else {
        next.tv_nsec += static_cast<long>(period * 1e9);
        while (next.tv_nsec >= 1'000'000'000) {
          next.tv_nsec -= 1'000'000'000;
          ++next.tv_sec;
        }
        if (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr) == EINTR) continue;  // a signal
        timespec now;
        clock_gettime(CLOCK_MONOTONIC, &now);
        const double late = (now.tv_sec - next.tv_sec) * 1e6 + (now.tv_nsec - next.tv_nsec) * 1e-3;
        if (lat_us.size() < lat_us.capacity()) lat_us.push_back(late);
        if (late > period * 1e6) ++overruns;
        run.cycle(mono_s());
        if (late > 100 * period * 1e6) {  // hopelessly behind: start afresh from now
          clock_gettime(CLOCK_MONOTONIC, &next);
          ++resyncs;
        }
      }
    }
    const double t_end = mono_s();
    // The last progress line marks the end of the loop: what follows (reports, JSON) is
    // shutdown, which gyro-hil soak leaves out of its memory reading.
    if (progress_every > 0) print_progress(run.counters());
    const double wall = t_end - t_start;
    const double loop_wall = t_first > 0 ? t_end - t_first : wall;
    (void)wall;
    const auto& n = run.counters();
    const auto& r = run.results();
    json out;
    json states = json::array();
    for (auto s : r.states) states.push_back(std::string(bus::to_string(s)));
    out["states"] = states;
    out["fault"] = to_string(run.fault());
    if (r.identified)
      out["identified"] = {{"h_rel_pct", 100 * r.id.h_rel()}, {"alpha_deg", rad2deg(r.id.alpha_rad)},
                           {"kn_N_per_m", r.id.kn_N_per_m}, {"Q", r.id.Q}};
    if (r.trimmed)
      out["trim"] = {{"vdc_V", r.trim.v.V_DC}, {"v_xx_V", r.trim.v.v_xx}, {"v_yy_V", r.trim.v.v_yy},
                     {"v_q_V", r.trim.v.v_q}, {"k_tuned_N_per_m", r.trim.k_tuned_N_per_m},
                     {"residual_h_rel_pct", 100 * r.verify.h_rel()}};
    if (!r.record_x_m.empty())  // the identification record, for plots and re-analysis
      out["identification_record"] = {{"fs_Hz", L.rc.control_rate_Hz}, {"x_m", r.record_x_m}, {"y_m", r.record_y_m}};
    out["operate"] = {{"start_device_s", r.operate_start_device_s}, {"end_device_s", run.device_time_s()},
                      {"phi_rad", r.phi_rad}, {"a_m", r.a_m}, {"b_m", r.b_m}};
    const auto ts = bus_->stats();
    out["bus"] = {{"frames_sent", ts.frames_sent}, {"frames_received", n.frames_received},
                  {"frames_lost", n.samples_lost}, {"bad_frames", n.bad_frames},
                  {"stale_samples", n.stale_samples}, {"foreign_frames", n.foreign_frames},
                  {"commands", n.commands}, {"commands_refused", n.commands_refused},
                  {"voltage_clamps", n.voltage_clamps}};
    json bad_by = json::object();  // every RunnerCounters field, for the fault matrix
    for (std::size_t k = 1; k < n.bad_by_status.size(); ++k)
      bad_by[std::string(bus::to_string(static_cast<bus::CodecStatus>(k)))] = n.bad_by_status[k];
    out["counters"] = {{"periods", n.periods}, {"samples", n.samples}, {"frames_received", n.frames_received},
                       {"bad_frames", n.bad_frames}, {"bad_by_status", bad_by}, {"foreign_frames", n.foreign_frames},
                       {"stale_samples", n.stale_samples}, {"sequence_errors", n.sequence_errors},
                       {"samples_lost", n.samples_lost}, {"periods_without_sample", n.periods_without_sample},
                       {"commands", n.commands}, {"commands_refused", n.commands_refused},
                       {"error_frames", n.error_frames}, {"bus_off", n.bus_off}, {"drive_resends", n.drive_resends},
                       {"voltage_clamps", n.voltage_clamps}, {"frames_sent", n.frames_sent},
                       {"send_errors", n.send_errors}, {"faults", n.faults},
                       {"transport_datagrams_lost", ts.datagrams_lost}, {"transport_rx_overflow", ts.rx_overflow}};
    double avg = 0;
    for (double v : lat_us) avg += v;
    if (!lat_us.empty()) avg /= static_cast<double>(lat_us.size());
    out["can_fd_bus"] = {{"frames_per_s", frames_per_s}, {"load_at_1_8_Mbit_s", load},
                         {"max_control_rate_Hz_at_70pct_load", 0.7 * max_rate_Hz},
                         {"bit_rate_needed_Mbit_s", frames_per_s * bus::canfd_frame_bits(bus::kSampleLen) * 1e-6}};
    out["loop"] = {{"mode", L.mode}, {"sched", sched}, {"periods", n.periods}, {"periods_per_s", static_cast<double>(n.samples) / std::max(loop_wall, 1e-9)},  // answered samples
                   {"samples", n.samples},
                   {"overruns", overruns}, {"resyncs", resyncs},
                   {"latency_us", {{"min", lat_us.empty() ? 0 : *std::min_element(lat_us.begin(), lat_us.end())},
                                   {"avg", avg}, {"p99", percentile(lat_us, 0.99)},
                                   {"max", lat_us.empty() ? 0 : *std::max_element(lat_us.begin(), lat_us.end())}}}};
    std::printf("%s\n", out.dump(2).c_str());
    if (!json_path.empty()) std::ofstream(json_path) << out.dump(2) << "\n";
    return run.fault() == FaultCode::None ? 0 : 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gyro-rt: error: %s\n", e.what());
    return 2;
  }
}
