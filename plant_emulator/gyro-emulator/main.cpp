// gyro-emulator: plays the MEMS device on the bus (docs/design.md §2, §4).
//
//   gyro-emulator --config FILE [--stats-json FILE] [--mode lockstep|realtime]
//                 [--max-periods N] [--fifo PRIO]
//
// A thin loop over a Transport around gyro::emu::Emulator (plant_emulator/include/gyro/
// emulator.hpp), which holds the protocol.  Lockstep: wait for frames with a timeout up to
// the emulator's next timer.  Realtime: absolute deadlines on CLOCK_MONOTONIC
// (clock_nanosleep TIMER_ABSTIME, next += period), draining every pending frame each
// tick, counting overruns and wake-up latency.  Exits on a Stop command, SIGINT/SIGTERM
// or --max-periods, printing its statistics as JSON (and writing them to --stats-json).
#include <sched.h>
#include <sys/mman.h>
#include <time.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "gyro/bus/udp_bus.hpp"
#include "gyro/emulator/emulator.hpp"
#include "gyro/emulator/free_run.hpp"
#include "gyro/records/record_io.hpp"
#if __has_include("gyro/bus/socketcan.hpp")
#include "gyro/bus/socketcan.hpp"
#define GYRO_HAVE_SOCKETCAN 1
#endif

using namespace gyro;
using json = nlohmann::json;

namespace {

volatile std::sig_atomic_t g_signal = 0;
void on_signal(int s) { g_signal = s; }

std::int64_t mono_ns() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000LL + ts.tv_nsec;
}
double mono_s() { return 1e-9 * static_cast<double>(mono_ns()); }
timespec to_timespec(std::int64_t ns) {
  return timespec{static_cast<time_t>(ns / 1000000000LL), static_cast<long>(ns % 1000000000LL)};
}

// The one place the transport is chosen from BusConfig::transport.
std::unique_ptr<bus::Transport> open_transport(const bus::BusConfig& cfg, std::size_t node,
                                               std::string& error) {
  if (cfg.transport == "udp") return bus::UdpBus::open(cfg, node, error);
  if (cfg.transport == "socketcan") {
#ifdef GYRO_HAVE_SOCKETCAN
    // The emulator listens to drives and commands only.
    return bus::SocketCanBus::open(cfg.interface, {cfg.ids.command, cfg.ids.drive}, error,
                                   cfg.extended_ids);
#else
    error = "socketcan transport not built";
    return nullptr;
#endif
  }
  error = "unknown transport \"" + cfg.transport + "\"";
  return nullptr;
}

struct Loop {
  Loop(emu::Emulator& e, bus::Transport& t) : emu(e), tr(t) {}
  emu::Emulator& emu;
  bus::Transport& tr;
  std::uint64_t max_periods = 0;  // 0: no limit
  std::uint64_t send_errors = 0;
  std::uint64_t receive_errors = 0;
  std::uint64_t overruns = 0;
  std::uint64_t resyncs = 0;
  emu::LatencyStats latency;     // realtime: wake-up latency
  emu::LatencyStats turnaround;  // lockstep: sample sent -> its drive received
  std::string stop_reason = "none";
  std::string last_error;

  void flush(double now) {
    bus::CanFrame f;
    while (emu.pop_output(now, f)) {
      if (tr.send(f) != bus::IoStatus::Ok) {
        if (send_errors++ == 0) last_error = tr.last_error();
      }
    }
  }
  bool done() {
    if (emu.stop_requested()) stop_reason = "stop command";
    else if (g_signal) stop_reason = g_signal == SIGINT ? "SIGINT" : "SIGTERM";
    else if (max_periods && emu.periods() >= max_periods) stop_reason = "max periods";
    else return false;
    return true;
  }
  void receive_error() {
    if (receive_errors++ == 0) last_error = tr.last_error();
    timespec ts{0, 1000000};  // do not spin on a broken socket
    nanosleep(&ts, nullptr);
  }

  void lockstep() {
    double now = mono_s();
    emu.start(now);
    double sent_at = now;
    std::uint64_t accepted = emu.stats().drives_accepted;
    bus::CanFrame f;
    for (;;) {
      const std::size_t before = emu.outbox_size();
      flush(now);
      if (before) sent_at = now;
      if (done()) return;
      const double wait = std::clamp(emu.next_event_wall_s() - now, 0.0, 0.05);
      const bus::IoStatus st =
          tr.receive(f, std::chrono::nanoseconds(static_cast<std::int64_t>(wait * 1e9)));
      now = mono_s();
      if (st == bus::IoStatus::Ok) {
        emu.on_frame(f, now);
        if (emu.stats().drives_accepted != accepted) {
          accepted = emu.stats().drives_accepted;
          turnaround.add(1e6 * (now - sent_at));
        }
      } else if (st == bus::IoStatus::Error) {
        receive_error();
      }
      emu.poll(now);
    }
  }

  void realtime() {
    const std::int64_t period = std::max<std::int64_t>(
        1000, std::llround(emu.config().emulator.period_wall_s() * 1e9));
    std::int64_t next = mono_ns();
    emu.start(1e-9 * static_cast<double>(next));
    flush(1e-9 * static_cast<double>(next));
    bus::CanFrame f;
    while (!done()) {
      next += period;
      const timespec ts = to_timespec(next);
      int rc;
      while ((rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr)) == EINTR &&
             !g_signal) {
      }
      if (g_signal) continue;  // done() reports it
      const std::int64_t wake = mono_ns();
      latency.add(1e-3 * static_cast<double>(wake - next));
      const double now = 1e-9 * static_cast<double>(wake);
      for (;;) {  // drain everything that arrived during the period
        const bus::IoStatus st = tr.receive(f, std::chrono::nanoseconds(0));
        if (st == bus::IoStatus::Ok) emu.on_frame(f, now);
        else if (st == bus::IoStatus::Error) { receive_error(); break; }
        else break;
      }
      emu.tick(now);
      flush(now);
      const std::int64_t end = mono_ns();
      if (end > next + period) {
        ++overruns;
        if (end > next + 100 * period) {  // hopelessly behind: start afresh from now
          next = end;
          ++resyncs;
        }
      }
    }
  }
};

json latency_json(const emu::LatencyStats& l) {
  return {{"count", l.count()}, {"min", l.min_us()}, {"avg", l.avg_us()},
          {"p99", l.percentile_us(99)}, {"max", l.max_us()}};
}

json stats_json(const emu::Emulator& emu, const bus::Transport& tr, const Loop& loop,
                double wall_s, const std::string& sched) {
  const emu::EmulatorStats& s = emu.stats();
  const emu::EmulatorConfig& c = emu.config();
  const bus::TransportStats ts = tr.stats();
  json bad = {{"total", s.bad_frames_total()}};
  for (std::size_t k = 1; k < s.bad_frames.size(); ++k)
    bad[std::string(bus::to_string(static_cast<bus::CodecStatus>(k)))] = s.bad_frames[k];
  const DeviceParams& d0 = c.model.device;
  const DeviceParams& d1 = emu.plant().params();
  json j;
  j["mode"] = emu::to_string(c.emulator.mode);
  j["transport"] = c.bus.transport;
  j["interface"] = tr.describe();
  j["stop_reason"] = loop.stop_reason;
  j["periods"] = emu.periods();
  j["device_time_s"] = emu.device_time_s();
  j["wall_time_s"] = wall_s;
  j["periods_per_s"] = wall_s > 0 ? static_cast<double>(emu.periods()) / wall_s : 0.0;
  j["control_rate_Hz"] = c.emulator.control_rate_Hz;
  j["time_scale"] = c.emulator.time_scale;
  j["frames_received"] = s.frames_received;
  j["frames_sent"] = ts.frames_sent;
  j["samples"] = {{"produced", s.samples_produced}, {"queued", s.samples_queued},
                  {"resends", s.resends}, {"overrange", s.overrange_samples},
                  {"outbox_overflow", s.outbox_overflow}};
  j["drives"] = {{"accepted", s.drives_accepted}, {"stale", s.stale_drives},
                 {"late", s.late_drives}, {"max_lag", s.max_drive_lag},
                 {"lost", s.drives_lost}, {"safe", s.safe_drives},
                 {"voltages_clamped", s.voltages_clamped}};
  j["stale_drives"] = s.stale_drives;
  j["bad_frames"] = bad;
  j["ignored_frames"] = s.ignored_frames;
  j["commands"] = {{"applied", s.commands_applied}, {"rejected", s.commands_rejected},
                   {"for_runner", s.commands_for_runner}};
  j["deadline"] = {{"trips", s.deadline_trips}, {"recoveries", s.deadline_recoveries},
                   {"deadline_s", c.emulator.deadline_s}};
  j["faults_injected"] = {{"commands", s.faults.commands}, {"dropped", s.faults.dropped},
                          {"corrupted", s.faults.corrupted}, {"delayed", s.faults.delayed},
                          {"silenced", s.faults.silenced}};
  j["plant"] = {{"pull_ins", s.pull_ins}, {"integrator_errors", s.integrator_errors},
                {"ideal_angle_rad", emu.ideal_angle_rad()}};
  j["overruns"] = loop.overruns;
  j["resyncs"] = loop.resyncs;
  j["sched"] = sched;
  if (c.emulator.mode == emu::Mode::Realtime) j["latency_us"] = latency_json(loop.latency);
  else j["turnaround_us"] = latency_json(loop.turnaround);
  j["transport_stats"] = {{"frames_sent", ts.frames_sent}, {"frames_received", ts.frames_received},
                          {"send_errors", ts.send_errors}, {"receive_errors", ts.receive_errors},
                          {"bad_datagrams", ts.bad_datagrams}, {"datagrams_lost", ts.datagrams_lost},
                          {"rx_overflow", ts.rx_overflow}};
  const double kn = d0.kn_N_per_m;
  j["truth"] = {{"h_rel_pct", 100 * d0.h_N_per_m / kn}, {"alpha_deg", rad2deg(d0.alpha_rad)},
                {"kn_N_per_m", kn}, {"Q", d0.Q()}, {"natural_frequency_Hz", d0.natural_frequency_Hz()}};
  j["truth_final"] = {{"h_rel_pct", 100 * d1.h_N_per_m / kn}, {"alpha_deg", rad2deg(d1.alpha_rad)},
                      {"kn_N_per_m", d1.kn_N_per_m},
                      {"perturb_h_rel_pct", 100 * d1.perturb_h_N_per_m / kn},
                      {"perturb_alpha_deg", rad2deg(d1.perturb_alpha_rad)}};
  return j;
}

// --record-csv: the emulator in process, as a bench records a ring-down (gyro/free_run.hpp).
int record_free_vibration(const std::string& config_path, const std::vector<params::Override>& sets,
                          const std::string& csv_path, double seconds) {
  try {
    const emu::EmulatorConfig cfg = emu::load_emulator_config(config_path, sets);
    const emu::FreeRun run = emu::run_free_vibration(cfg, seconds);
    MeasuredRecord r;
    r.t_s = run.t_s;
    r.x_m = run.x_m;
    r.y_m = run.y_m;
    bool rotating = false;
    for (double w : run.omega_rad_per_s) rotating = rotating || w != 0;
    if (rotating) r.omega_rad_per_s = run.omega_rad_per_s;
    std::ostringstream num;
    num.precision(17);
    const auto text = [&](double v) { num.str(""); num << v; return num.str(); };
    r.metadata["source"] = "gyro-emulator --record-csv " + config_path;
    r.metadata["sample_rate_hz"] = text(cfg.emulator.control_rate_Hz);
    r.metadata["mass_kg"] = text(cfg.model.device.m_kg);
    r.metadata["nominal_stiffness_N_per_m"] = text(cfg.model.device.kn_N_per_m);
    r.metadata["noise_m"] = text(cfg.emulator.noise_m);
    std::ofstream f(csv_path);
    if (!f) throw std::runtime_error(csv_path + ": cannot write");
    write_csv_record(f, r);
    f.close();
    if (!f) throw std::runtime_error(csv_path + ": write failed");
    std::fprintf(stderr, "gyro-emulator: recorded %zu samples (%.4f s) to %s\n", r.size(), r.t_s.back(),
                 csv_path.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gyro-emulator: error: %s\n", e.what());
    return 2;
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gyro-emulator: the MEMS whole-angle gyroscope on the bus"};
  std::string config_path, stats_path, mode;
  std::uint64_t max_periods = 0;
  int fifo = 0;
  std::vector<std::string> set_args;
  bool print_config = false, markdown = false;
  app.add_option("--config", config_path, "TOML file: [device] [electrodes] [rotation] [bus] [loop] [emulator]");
  app.add_option("--set", set_args, "table.key=value: override one configuration key (repeatable)");
  app.add_flag("--print-config", print_config, "print every key of the configuration with its default, unit, range and meaning");
  app.add_flag("--markdown", markdown, "with --print-config: as a markdown table");
  app.add_option("--stats-json", stats_path, "write the exit statistics to this file");
  app.add_option("--mode", mode, "override loop.mode")->check(CLI::IsMember({"lockstep", "realtime"}));
  app.add_option("--max-periods", max_periods, "stop after N device periods (0: no limit)");
  app.add_option("--fifo", fifo, "realtime: SCHED_FIFO priority 1..99 and mlockall, if permitted")
      ->check(CLI::Range(0, 99));
  std::string record_csv;
  double record_s = 0.1;
  app.add_option("--record-csv", record_csv,
                 "no bus: record a free ring-down from emulator.x0_m (every drive 0 V) as a CSV record "
                 "(t,x,y,omega through the codec and front end) and exit");
  app.add_option("--record-s", record_s, "device seconds for --record-csv")->check(CLI::Range(1e-4, 100.0));
  CLI11_PARSE(app, argc, argv);
  if (print_config) {
    if (markdown) params::print_markdown(std::cout, emu::emulator_tables());
    else params::print_toml(std::cout, emu::emulator_tables(), "gyro-emulator configuration (gyro-emulator --print-config)");
    return 0;
  }
  if (config_path.empty()) {
    std::fprintf(stderr, "gyro-emulator: error: --config FILE is required\n");
    return 2;
  }
  std::vector<params::Override> sets;
  try {
    sets = params::parse_overrides(set_args);
  } catch (const ConfigError& e) {
    std::fprintf(stderr, "gyro-emulator: error: %s\n", e.what());
    return 2;
  }
  if (!record_csv.empty()) return record_free_vibration(config_path, sets, record_csv, record_s);

  emu::EmulatorConfig cfg;
  try {
    cfg = emu::load_emulator_config(config_path, sets);
  } catch (const ConfigError& e) {
    std::fprintf(stderr, "gyro-emulator: error: %s\n", e.what());
    return 2;
  }
  if (mode == "lockstep") cfg.emulator.mode = emu::Mode::Lockstep;
  if (mode == "realtime") cfg.emulator.mode = emu::Mode::Realtime;

  std::string error;
  auto tr = open_transport(cfg.bus, cfg.emulator.node, error);
  if (!tr) {
    std::fprintf(stderr, "gyro-emulator: error: %s\n", error.c_str());
    return 3;
  }

  std::string sched = "other";
  if (cfg.emulator.mode == emu::Mode::Realtime) {
    if (fifo > 0) {
      sched_param sp{};
      sp.sched_priority = fifo;
      if (sched_setscheduler(0, SCHED_FIFO, &sp) == 0) sched = "fifo " + std::to_string(fifo);
      else std::fprintf(stderr, "gyro-emulator: SCHED_FIFO not permitted (%s); running SCHED_OTHER\n",
                        std::strerror(errno));
      if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) sched += ", mlockall";
    }
    if (cfg.emulator.period_wall_s() < 20e-6)
      std::fprintf(stderr,
                   "gyro-emulator: warning: realtime period %.1f us (control_rate_Hz %.0f, "
                   "time_scale %g) is below what a non-RT kernel holds; expect overruns\n",
                   cfg.emulator.period_wall_s() * 1e6, cfg.emulator.control_rate_Hz,
                   cfg.emulator.time_scale);
  }

  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);

  emu::Emulator emulator(cfg);
  emulator.set_event_sink([&](const std::string& s) {
    std::fprintf(stderr, "gyro-emulator: t = %.6f s: %s\n", emulator.device_time_s(), s.c_str());
  });
  const DeviceParams& d = cfg.model.device;
  std::fprintf(stderr,
               "gyro-emulator: %s on %s; device f_n = %.1f Hz, h = %.3g %% at %.3g deg, Q = %.4g; "
               "%.0f Hz control rate%s\n",
               emu::to_string(cfg.emulator.mode), tr->describe().c_str(), d.natural_frequency_Hz(),
               100 * d.h_N_per_m / d.kn_N_per_m, rad2deg(d.alpha_rad), d.Q(),
               cfg.emulator.control_rate_Hz,
               cfg.emulator.mode == emu::Mode::Realtime
                   ? (", time scale " + std::to_string(cfg.emulator.time_scale)).c_str()
                   : "");

  Loop loop(emulator, *tr);
  loop.max_periods = max_periods;
  const double t0 = mono_s();
  if (cfg.emulator.mode == emu::Mode::Lockstep) loop.lockstep();
  else loop.realtime();
  const double wall = mono_s() - t0;

  const json j = stats_json(emulator, *tr, loop, wall, sched);
  std::cout << j.dump(2) << std::endl;
  if (!loop.last_error.empty())
    std::fprintf(stderr, "gyro-emulator: first transport error: %s\n", loop.last_error.c_str());
  if (!stats_path.empty()) {
    std::ofstream f(stats_path);
    f << j.dump(2) << "\n";
    if (!f) {
      std::fprintf(stderr, "gyro-emulator: error: cannot write %s\n", stats_path.c_str());
      return 4;
    }
  }
  return 0;
}
