// gyro-emulator: plays the MEMS device on the bus (docs/design.md §2, §4).
//
//   gyro-emulator --config FILE [--set table.key=value]... [--stats-json FILE]
//                 [--mode lockstep|realtime] [--max-periods N] [--fifo PRIO]
//                 [--progress-json FILE --progress-every N]
//   gyro-emulator --print-config [--markdown]
//
// A thin loop over a Transport around gyro::emu::Emulator (gyro/emulator/emulator.hpp),
// or, with loop.link = "frontend", around gyro::emu::FrontEndEmulator (the front-end board,
// gyro/emulator/frontend_emulator.hpp); they hold the protocol; the process basics (scheduling, deadline pacing, latency
// statistics, signals, the transport factory, the progress file) are gyro_process's.
// Lockstep: wait for frames with a timeout up to the emulator's next timer.  Realtime:
// absolute deadlines on CLOCK_MONOTONIC (process::Pacer, next += period), draining every
// pending frame each tick, counting overruns and wake-up latency.  Exits on a Stop
// command, SIGINT/SIGTERM or --max-periods, printing its statistics as JSON (and writing
// them to --stats-json).  --progress-json: a JSON-lines file, one object every
// --progress-every periods (front-end mode: ticks) and a last one ("final": true) when the
// loop ends.  Both carry the process's CPU time per device second (cpu_s_per_device_s).
#include <time.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "gyro/emulator/emulator.hpp"
#include "gyro/emulator/free_run.hpp"
#include "gyro/emulator/frontend_emulator.hpp"
#include "gyro/process/progress.hpp"
#include "gyro/process/realtime.hpp"
#include "gyro/process/signals.hpp"
#include "gyro/process/transport.hpp"
#include "gyro/records/record_io.hpp"

using namespace gyro;
using json = nlohmann::json;

namespace {

// What the loop and the progress lines need of either emulator.
double period_wall_s(const emu::Emulator& e) { return e.config().emulator.period_wall_s(); }
double period_wall_s(const emu::FrontEndEmulator& e) { return e.period_wall_s(); }
std::uint64_t answers(const emu::Emulator& e) { return e.stats().drives_accepted; }
std::uint64_t answers(const emu::FrontEndEmulator& e) { return e.stats().answers_accepted; }

void progress_fields(process::JsonLine& j, const emu::Emulator& e) {
  const emu::EmulatorStats& s = e.stats();
  j.add("frames_received", s.frames_received).add("samples_produced", s.samples_produced)
      .add("sample_resends", s.resends).add("drives_accepted", s.drives_accepted).add("drives_lost", s.drives_lost)
      .add("stale_drives", s.stale_drives).add("bad_frames", s.bad_frames_total())
      .add("deadline_trips", s.deadline_trips).add("true_pattern_angle_rad", e.true_pattern_angle_rad())
      .add("true_pattern_device_time_s", e.true_pattern_device_time_s()).add("ideal_angle_rad", e.ideal_angle_rad());
}
void progress_fields(process::JsonLine& j, const emu::FrontEndEmulator& e) {
  const emu::FrontEndEmulatorStats& s = e.stats();
  j.add("link", "frontend").add("frames_received", s.frames_received).add("telemetry_produced", s.telemetry_produced)
      .add("telemetry_resends", s.resends).add("answers_accepted", s.answers_accepted)
      .add("stale_answers", s.stale_answers).add("bad_frames", s.bad_frames_total())
      .add("refused", s.fe_commands_refused + s.dc_refused).add("records", s.records)
      .add("blocks_resent", s.blocks_resent).add("deadline_trips", s.deadline_trips);
}

// --progress-json lines: counters a supervisor follows while the run lasts.  Fixed
// buffers and one write(2): real-time safe.
template <class E>
class Progress {
 public:
  Progress(std::uint64_t every, double t0_s) : every_(every), t0_(t0_s), cpu0_(process::process_cpu_s()) {}
  bool open(const std::string& path, std::string& err) { return path.empty() || file_.open(path, err); }
  void maybe(const E& e) {
    if (file_.is_open() && every_.due(e.periods())) write(e, false);
  }
  void final(const E& e) {
    if (file_.is_open()) write(e, true);
  }

 private:
  void write(const E& e, bool last) {
    const double cpu = process::process_cpu_s() - cpu0_, dev = e.device_time_s();
    process::JsonLine j;
    j.add("program", "gyro-emulator").add("t_s", process::mono_s() - t0_).add("periods", e.periods())
        .add("device_time_s", dev).add("cpu_s", cpu).add("cpu_s_per_device_s", dev > 0 ? cpu / dev : 0.0);
    progress_fields(j, e);
    j.add("final", last);
    file_.write(j);
  }
  process::ProgressEvery every_;
  double t0_, cpu0_;
  process::ProgressFile file_;
};

template <class E>
struct Loop {
  Loop(E& e, bus::Transport& t, Progress<E>& p)
      : emu(e), tr(t), progress(p), pacer(std::max<std::int64_t>(1000, std::llround(period_wall_s(e) * 1e9))) {}
  E& emu;
  bus::Transport& tr;
  Progress<E>& progress;
  std::uint64_t max_periods = 0;  // 0: no limit
  std::uint64_t send_errors = 0;
  std::uint64_t receive_errors = 0;
  process::Pacer pacer;                   // realtime: deadlines, wake-up latency, overruns
  process::LatencyStats turnaround;  // lockstep: sample sent -> its drive received
  std::string stop_reason = "none";
  std::string last_error;

  // Real-time safe: the outbox is a ring and send() does not allocate (only the first
  // error's text is kept).
  void flush(double now) {
    bus::CanFrame f;
    while (emu.pop_output(now, f)) {
      if (tr.send(f) != bus::IoStatus::Ok) {
        if (send_errors++ == 0) last_error = tr.last_error();
      }
    }
  }
  bool done() {
    progress.maybe(emu);
    const int sig = process::stop_signal();
    if (emu.stop_requested()) stop_reason = "stop command";
    else if (sig) stop_reason = sig == SIGINT ? "SIGINT" : "SIGTERM";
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
    double now = process::mono_s();
    emu.start(now);
    double sent_at = now;
    std::uint64_t accepted = answers(emu);
    bus::CanFrame f;
    for (;;) {
      const std::size_t before = emu.outbox_size();
      flush(now);
      if (before) sent_at = now;
      if (done()) return;
      const double wait = std::clamp(emu.next_event_wall_s() - now, 0.0, 0.05);
      const bus::IoStatus st =
          tr.receive(f, std::chrono::nanoseconds(static_cast<std::int64_t>(wait * 1e9)));
      now = process::mono_s();
      if (st == bus::IoStatus::Ok) {
        emu.on_frame(f, now);
        if (answers(emu) != accepted) {
          accepted = answers(emu);
          turnaround.add(1e6 * (now - sent_at));
        }
      } else if (st == bus::IoStatus::Error) {
        receive_error();
      }
      emu.poll(now);
    }
  }

  void drain(double now) {  // everything that arrived during the period
    bus::CanFrame f;
    for (;;) {
      const bus::IoStatus st = tr.receive(f, std::chrono::nanoseconds(0));
      if (st == bus::IoStatus::Ok) emu.on_frame(f, now);
      else if (st == bus::IoStatus::Error) { receive_error(); break; }
      else break;
    }
  }

  void realtime() {
    const std::int64_t t0 = process::mono_ns();
    pacer.start(t0);
    emu.start(1e-9 * static_cast<double>(t0));
    flush(1e-9 * static_cast<double>(t0));
    while (!done()) {
      const std::int64_t wake = process::wait_next_period(pacer, [] { return process::stop_signal() != 0; });
      if (wake < 0 || process::stop_signal()) continue;  // done() reports it
      const double now = 1e-9 * static_cast<double>(wake);
      drain(now);
      emu.tick(now);
      flush(now);
      pacer.finished(process::mono_ns());
    }
  }
  void run() {
    const double cpu0 = process::process_cpu_s();
    if (emu.config().emulator.mode == emu::Mode::Lockstep) lockstep();
    else realtime();
    cpu_s = process::process_cpu_s() - cpu0;
    progress.final(emu);
  }
  double cpu_s = 0;  // the loop's CPU time (every thread)
};

json latency_json(const process::LatencyStats& l) {
  return {{"count", l.count()}, {"min", l.min_us()}, {"avg", l.avg_us()}, {"p50", l.percentile_us(50)},
          {"p99", l.percentile_us(99)}, {"max", l.max_us()}};
}

// The device as configured (truth) and as it ended (truth_final: after perturbations).
void add_truth(json& j, const DeviceParams& d0, const DeviceParams& d1) {
  const double kn = d0.kn_N_per_m;
  j["truth"] = {{"h_rel_pct", 100 * d0.h_N_per_m / kn}, {"alpha_deg", rad2deg(d0.alpha_rad)},
                {"kn_N_per_m", kn}, {"Q", d0.Q()}, {"natural_frequency_Hz", d0.natural_frequency_Hz()}};
  j["truth_final"] = {{"h_rel_pct", 100 * d1.h_N_per_m / kn}, {"alpha_deg", rad2deg(d1.alpha_rad)},
                      {"kn_N_per_m", d1.kn_N_per_m},
                      {"perturb_h_rel_pct", 100 * d1.perturb_h_N_per_m / kn},
                      {"perturb_alpha_deg", rad2deg(d1.perturb_alpha_rad)}};
}

// What either emulator's statistics share: the loop, its timing and CPU, the transport.
template <class E>
json loop_json(const E& emu, const bus::Transport& tr, const Loop<E>& loop, double wall_s, const std::string& sched) {
  const emu::EmulatorConfig& c = emu.config();
  const bus::TransportStats ts = tr.stats();
  json j;
  j["mode"] = emu::to_string(c.emulator.mode);
  j["transport"] = c.bus.transport;
  j["interface"] = tr.describe();
  j["stop_reason"] = loop.stop_reason;
  j["periods"] = emu.periods();
  j["device_time_s"] = emu.device_time_s();
  j["wall_time_s"] = wall_s;
  j["periods_per_s"] = wall_s > 0 ? static_cast<double>(emu.periods()) / wall_s : 0.0;
  j["time_scale"] = c.emulator.time_scale;
  j["cpu_s"] = loop.cpu_s;
  j["cpu_s_per_device_s"] = emu.device_time_s() > 0 ? loop.cpu_s / emu.device_time_s() : 0.0;
  j["overruns"] = loop.pacer.overruns();
  j["resyncs"] = loop.pacer.resyncs();
  j["sched"] = sched;
  if (c.emulator.mode == emu::Mode::Realtime) j["latency_us"] = latency_json(loop.pacer.latency());
  else j["turnaround_us"] = latency_json(loop.turnaround);
  j["transport_stats"] = {{"frames_sent", ts.frames_sent}, {"frames_received", ts.frames_received},
                          {"send_errors", ts.send_errors}, {"receive_errors", ts.receive_errors},
                          {"bad_datagrams", ts.bad_datagrams}, {"datagrams_lost", ts.datagrams_lost},
                          {"rx_overflow", ts.rx_overflow}};
  j["frames_sent"] = ts.frames_sent;
  return j;
}

json bad_frames_json(const std::array<std::uint64_t, 7>& bad_frames, std::uint64_t total) {
  json bad = {{"total", total}};
  for (std::size_t k = 1; k < bad_frames.size(); ++k)
    bad[std::string(bus::to_string(static_cast<bus::CodecStatus>(k)))] = bad_frames[k];
  return bad;
}

json stats_json(const emu::Emulator& emu, const bus::Transport& tr, const Loop<emu::Emulator>& loop,
                double wall_s, const std::string& sched) {
  const emu::EmulatorStats& s = emu.stats();
  const emu::EmulatorConfig& c = emu.config();
  json j = loop_json(emu, tr, loop, wall_s, sched);
  j["control_rate_Hz"] = c.emulator.control_rate_Hz;
  j["frames_received"] = s.frames_received;
  j["truth_frames"] = s.truth_frames;
  j["samples"] = {{"produced", s.samples_produced}, {"queued", s.samples_queued},
                  {"resends", s.resends}, {"overrange", s.overrange_samples},
                  {"outbox_overflow", s.outbox_overflow}};
  j["drives"] = {{"accepted", s.drives_accepted}, {"stale", s.stale_drives},
                 {"late", s.late_drives}, {"max_lag", s.max_drive_lag},
                 {"lost", s.drives_lost}, {"safe", s.safe_drives},
                 {"voltages_clamped", s.voltages_clamped}};
  j["stale_drives"] = s.stale_drives;
  j["bad_frames"] = bad_frames_json(s.bad_frames, s.bad_frames_total());
  j["ignored_frames"] = s.ignored_frames;
  j["commands"] = {{"applied", s.commands_applied}, {"rejected", s.commands_rejected},
                   {"for_runner", s.commands_for_runner}};
  j["deadline"] = {{"trips", s.deadline_trips}, {"recoveries", s.deadline_recoveries},
                   {"deadline_s", c.emulator.deadline_s}};
  j["faults_injected"] = {{"commands", s.faults.commands}, {"dropped", s.faults.dropped},
                          {"corrupted", s.faults.corrupted}, {"delayed", s.faults.delayed},
                          {"silenced", s.faults.silenced}};
  // The truth refers to its own device time (its one-period window's centre), the ideal
  // angle to device_time_s.
  j["plant"] = {{"pull_ins", s.pull_ins}, {"integrator_errors", s.integrator_errors},
                {"ideal_angle_rad", emu.ideal_angle_rad()},
                {"true_pattern_angle_rad", emu.true_pattern_angle_rad()},
                {"true_pattern_device_time_s", emu.true_pattern_device_time_s()},
                {"true_pattern_a_m", emu.true_pattern().a_m()}, {"true_pattern_b_m", emu.true_pattern().b_m()}};
  add_truth(j, c.model.device, emu.plant().params());
  return j;
}

// Front-end mode: the board's frames, settings, record transfer and truth.
json stats_json(const emu::FrontEndEmulator& emu, const bus::Transport& tr, const Loop<emu::FrontEndEmulator>& loop,
                double wall_s, const std::string& sched) {
  const emu::FrontEndEmulatorStats& s = emu.stats();
  const emu::EmulatorConfig& c = emu.config();
  const fe::FrontEndBoard& b = emu.board();
  json j = loop_json(emu, tr, loop, wall_s, sched);
  j["link"] = "frontend";
  j["loop_rate_Hz"] = c.frontend.loop_rate_Hz;
  j["inner_rate_Hz"] = c.frontend.inner_rate_Hz;
  j["frames_received"] = s.frames_received;
  j["telemetry"] = {{"produced", s.telemetry_produced}, {"queued", s.telemetry_queued}, {"resends", s.resends},
                    {"truth_sent", s.truth_sent}, {"outbox_overflow", s.outbox_overflow}};
  j["answers"] = {{"accepted", s.answers_accepted}, {"stale", s.stale_answers}, {"late", s.late_answers},
                  {"max_lag", s.max_answer_lag}};
  j["settings"] = {{"fe_commands_applied", s.fe_commands_applied}, {"fe_commands_refused", s.fe_commands_refused},
                   {"dc_applied", s.dc_applied}, {"dc_refused", s.dc_refused}};
  j["bad_frames"] = bad_frames_json(s.bad_frames, s.bad_frames_total());
  j["ignored_frames"] = s.ignored_frames;
  j["commands"] = {{"applied", s.commands_applied}, {"rejected", s.commands_rejected},
                   {"for_runner", s.commands_for_runner}};
  j["deadline"] = {{"trips", s.deadline_trips}, {"recoveries", s.deadline_recoveries},
                   {"deadline_s", c.emulator.deadline_s}};
  j["record"] = {{"captures", b.stats().captures}, {"records", s.records}, {"blocks_sent", s.blocks_sent},
                 {"blocks_resent", s.blocks_resent}, {"requests_refused", s.requests_refused},
                 {"segments_sent", s.segments_sent}, {"flow_controls", s.flow_controls},
                 {"block_send_failures", s.block_send_failures}};
  const emu::FaultStats& f = s.faults;
  j["faults_injected"] = {{"commands", f.commands}, {"dropped", f.dropped}, {"corrupted", f.corrupted},
                          {"delayed", f.delayed}, {"silenced", f.silenced},
                          {"segments_dropped", f.segments_dropped}, {"segments_reordered", f.segments_reordered},
                          {"segments_duplicated", f.segments_duplicated}, {"segments_corrupted", f.segments_corrupted}};
  j["board"] = {{"mode", fe::to_string(b.mode())}, {"pull_ins", b.stats().pull_ins},
                {"integrator_errors", b.stats().integrator_errors}, {"clipped_samples", b.stats().clipped_samples},
                {"voltages_clamped", b.stats().voltages_clamped}, {"refused", b.stats().refused},
                {"true_pattern_angle_rad", b.true_pattern_angle_rad()}, {"true_pattern_time_s", b.true_pattern_time_s()},
                {"ideal_angle_rad", b.true_pattern_ideal_rad()}, {"amplitude_m", b.amplitude_m()}};
  add_truth(j, c.model.device, b.plant().params());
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

struct Options {
  std::string config_path, stats_path, mode, record_csv, progress_json;
  std::uint64_t max_periods = 0, progress_every = 0;
  int fifo = 0;
  std::vector<std::string> set_args;   // --set table.key=value, as given
  std::vector<params::Override> sets;  // ... parsed (main)
  bool print_config = false, markdown = false;
  double record_s = 0.1;
};

// The command line; false (with `rc` set) when CLI11 handled it (--help, an error).
bool parse_cli(int argc, char** argv, Options& o, int& rc) {
  CLI::App app{"gyro-emulator: the MEMS whole-angle gyroscope on the bus"};
  app.add_option("--config", o.config_path, "TOML file: [device] [electrodes] [rotation] [bus] [loop] [frontend] [emulator]");
  app.add_option("--set", o.set_args, "table.key=value: override one configuration key (repeatable)");
  app.add_flag("--print-config", o.print_config, "print every key of the configuration with its default, unit, range and meaning");
  app.add_flag("--markdown", o.markdown, "with --print-config: as a markdown table");
  app.add_option("--stats-json", o.stats_path, "write the exit statistics to this file");
  app.add_option("--mode", o.mode, "override loop.mode")->check(CLI::IsMember({"lockstep", "realtime"}));
  app.add_option("--max-periods", o.max_periods, "stop after N device periods (front-end mode: ticks; 0: no limit)");
  app.add_option("--fifo", o.fifo, "realtime: SCHED_FIFO priority 1..99 and mlockall, if permitted")
      ->check(CLI::Range(0, 99));
  app.add_option("--progress-json", o.progress_json, "append progress as JSON lines to this file (the last: \"final\": true)");
  app.add_option("--progress-every", o.progress_every, "a --progress-json line every N periods (0: only the final one)");
  app.add_option("--record-csv", o.record_csv,
                 "no bus: record a free ring-down from emulator.x0_m (every drive 0 V) as a CSV record "
                 "(t,x,y,omega through the codec and front end) and exit");
  app.add_option("--record-s", o.record_s, "device seconds for --record-csv")->check(CLI::Range(1e-4, 100.0));
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    rc = app.exit(e);
    return false;
  }
  return true;
}

// --print-config; a missing --config and a malformed --set.  False with `rc` set when
// the program ends here.
bool check_config_args(Options& o, int& rc) {
  if (o.print_config) {
    if (o.markdown) params::print_markdown(std::cout, emu::emulator_tables());
    else params::print_toml(std::cout, emu::emulator_tables(), "gyro-emulator configuration (gyro-emulator --print-config)");
    rc = 0;
    return false;
  }
  if (o.config_path.empty()) {
    std::fprintf(stderr, "gyro-emulator: error: --config FILE is required\n");
    rc = 2;
    return false;
  }
  try {
    o.sets = params::parse_overrides(o.set_args);
  } catch (const ConfigError& e) {
    std::fprintf(stderr, "gyro-emulator: error: %s\n", e.what());
    rc = 2;
    return false;
  }
  return true;
}

// Scheduling for the realtime mode, and a warning for a period the kernel cannot hold.
std::string enter_realtime(const emu::EmulatorConfig& cfg, int fifo) {
  if (cfg.emulator.mode != emu::Mode::Realtime) return "other";
  const process::RealtimeSetup rt = process::enter_realtime(fifo);
  if (!rt.error.empty()) std::fprintf(stderr, "gyro-emulator: %s; running %s\n", rt.error.c_str(), rt.sched.c_str());
  if (!cfg.emulator.frontend && cfg.emulator.period_wall_s() < 20e-6)
    std::fprintf(stderr,
                 "gyro-emulator: warning: realtime period %.1f us (control_rate_Hz %.0f, "
                 "time_scale %g) is below what a non-RT kernel holds; expect overruns\n",
                 cfg.emulator.period_wall_s() * 1e6, cfg.emulator.control_rate_Hz, cfg.emulator.time_scale);
  return rt.sched;
}

void print_banner(const emu::EmulatorConfig& cfg, const bus::Transport& tr) {
  const DeviceParams& d = cfg.model.device;
  const bool rt = cfg.emulator.mode == emu::Mode::Realtime;
  std::string rate = std::to_string(static_cast<long>(cfg.emulator.control_rate_Hz)) + " Hz control rate";
  if (cfg.emulator.frontend)
    rate = "front-end mode: " + std::to_string(static_cast<long>(cfg.frontend.loop_rate_Hz)) + " Hz ticks of " +
           std::to_string(static_cast<long>(cfg.frontend.inner_rate_Hz)) + " Hz inner samples";
  std::fprintf(stderr,
               "gyro-emulator: %s on %s; device f_n = %.1f Hz, h = %.3g %% at %.3g deg, Q = %.4g; %s%s\n",
               emu::to_string(cfg.emulator.mode), tr.describe().c_str(), d.natural_frequency_Hz(),
               100 * d.h_N_per_m / d.kn_N_per_m, rad2deg(d.alpha_rad), d.Q(), rate.c_str(),
               rt ? (", time scale " + std::to_string(cfg.emulator.time_scale)).c_str() : "");
}

// The loop around either emulator, then its statistics.  Exit codes as run_on_bus's.
template <class E>
int run_emulator(const emu::EmulatorConfig& cfg, const Options& o, bus::Transport& tr, const std::string& sched) {
  E emulator(cfg);
  emulator.set_event_sink([&](const std::string& s) {
    std::fprintf(stderr, "gyro-emulator: t = %.6f s: %s\n", emulator.device_time_s(), s.c_str());
  });
  print_banner(cfg, tr);
  std::string error;
  Progress<E> progress(o.progress_every, process::mono_s());
  if (!progress.open(o.progress_json, error)) {
    std::fprintf(stderr, "gyro-emulator: error: %s\n", error.c_str());
    return 4;
  }
  Loop<E> loop(emulator, tr, progress);
  loop.max_periods = o.max_periods;
  const double t0 = process::mono_s();
  loop.run();
  const json j = stats_json(emulator, tr, loop, process::mono_s() - t0, sched);
  std::cout << j.dump(2) << std::endl;
  if (!loop.last_error.empty())
    std::fprintf(stderr, "gyro-emulator: first transport error: %s\n", loop.last_error.c_str());
  if (o.stats_path.empty()) return 0;
  std::ofstream f(o.stats_path);
  f << j.dump(2) << "\n";
  if (f) return 0;
  std::fprintf(stderr, "gyro-emulator: error: cannot write %s\n", o.stats_path.c_str());
  return 4;
}

// Exit codes: 0 a clean stop, 2 a bad configuration, 3 no transport, 4 an output file
// that cannot be written.
int run_on_bus(const Options& o) {
  emu::EmulatorConfig cfg;
  try {
    cfg = emu::load_emulator_config(o.config_path, o.sets);
  } catch (const ConfigError& e) {
    std::fprintf(stderr, "gyro-emulator: error: %s\n", e.what());
    return 2;
  }
  if (o.mode == "lockstep") cfg.emulator.mode = emu::Mode::Lockstep;
  if (o.mode == "realtime") cfg.emulator.mode = emu::Mode::Realtime;
  std::string error;
  // The emulator listens to the runner's frames and commands only (on SocketCAN the
  // kernel filters the rest).
  const auto ids = cfg.emulator.frontend ? process::frontend_emulator_ids(cfg.bus) : process::emulator_ids(cfg.bus);
  const auto tr = process::open_transport(cfg.bus, cfg.emulator.node, ids, error);
  if (!tr) {
    std::fprintf(stderr, "gyro-emulator: error: %s\n", error.c_str());
    return 3;
  }
  const std::string sched = enter_realtime(cfg, o.fifo);
  process::install_stop_signals();
  try {
    if (cfg.emulator.frontend) return run_emulator<emu::FrontEndEmulator>(cfg, o, *tr, sched);
    return run_emulator<emu::Emulator>(cfg, o, *tr, sched);
  } catch (const std::invalid_argument& e) {  // a configuration the emulator cannot run
    std::fprintf(stderr, "gyro-emulator: error: %s\n", e.what());
    return 2;
  }
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  int rc = 0;
  if (!parse_cli(argc, argv, o, rc)) return rc;
  if (!check_config_args(o, rc)) return rc;
  if (!o.record_csv.empty()) return record_free_vibration(o.config_path, o.sets, o.record_csv, o.record_s);
  return run_on_bus(o);
}
