// gyro-rt: the HIL runner process.  A thin main: configuration, transport, and the pacing
// policy around the runner's cycle() (the policy and the process basics are gyro_process's).
// loop.link = "sample": Runner, one period per sample; "frontend": FrontEndRunner, one
// period per front-end tick (docs/frontend.md), its record channel the kernel's CAN_ISOTP
// socket on SocketCAN and the user-space ISO-TP over the transport otherwise.
//   lockstep (default): wait for the next frame (bounded by the sample deadline), cycle.
//   realtime: absolute deadlines on CLOCK_MONOTONIC (process::Pacer: next += period, the
//             period the control rate or the front end's loop rate, over time_scale),
//             wake-up latency and overruns measured.
//   gyro-rt --config FILE [--set table.key=value]... [--mode lockstep|realtime] [--start] [--json FILE]
//           [--max-periods N] [--progress-every N] [--progress-json FILE] [--fifo PRIO]
//   gyro-rt --print-config [--markdown]
// --progress-json: a JSON-lines file, one object every --progress-every samples and a
// last one ("final": true) when the loop ends; gyro-hil soak follows it.
#include <CLI/CLI.hpp>

#include <cmath>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <iostream>
#include <vector>

#include "gyro/bus/bitrate.hpp"
#include "gyro/bus/isotp_socket.hpp"
#include "gyro/bus/message_channel.hpp"
#include "gyro/bus/record_transfer.hpp"
#include "gyro/model/config.hpp"
#include "gyro/process/progress.hpp"
#include "gyro/process/realtime.hpp"
#include "gyro/process/signals.hpp"
#include "gyro/process/transport.hpp"
#include "gyro/runner/frontend_runner.hpp"
#include "gyro/runner/runner.hpp"
#include "gyro/runner/runner_config.hpp"

using namespace gyro;
using json = nlohmann::json;

namespace {

struct Loaded {
  RunnerConfig rc;
  bus::BusConfig bc;
  std::string mode = "lockstep";
  std::size_t node = 0;
  double time_scale = 1.0;
  bool frontend = false;     // loop.link = "frontend"
  double truth_rate_Hz = 0;  // DeviceTruth on the bus (the front-end budget)
};

Loaded load(const std::string& path, const std::vector<std::string>& sets) {
  const RunnerSetup s = load_runner_setup(path, params::parse_overrides(sets));
  Loaded L;
  L.rc = s.runner;
  L.bc = s.bus;
  L.mode = s.loop.mode;
  L.node = s.runner.node;
  L.time_scale = s.loop.time_scale;
  L.frontend = s.loop.frontend();
  L.truth_rate_Hz = s.truth_rate_Hz;
  return L;
}

struct Options {
  std::string cfg_path, json_path, mode, progress_json;
  bool start = false;
  long max_periods = 0, progress_every = 0;
  int fifo = 0;
  std::vector<std::string> sets;  // --set table.key=value
  bool print_config = false, markdown = false;
};

// The command line; false (with `rc` set) when the program ends here (--help,
// --print-config, a command-line error, no --config).
bool parse_cli(int argc, char** argv, Options& o, int& rc) {
  CLI::App app{"gyro-rt: the gyro-hil real-time runner"};
  app.add_option("--config", o.cfg_path, "TOML configuration");
  app.add_option("--set", o.sets, "table.key=value: override one configuration key (repeatable)");
  app.add_flag("--print-config", o.print_config, "print every key of the configuration with its default, unit, range and meaning");
  app.add_flag("--markdown", o.markdown, "with --print-config: as a markdown table");
  app.add_option("--mode", o.mode, "lockstep | realtime (overrides [loop].mode)")
      ->check(CLI::IsMember({"lockstep", "realtime"}));
  app.add_flag("--start", o.start, "start a calibration at once (else wait for the command)");
  app.add_option("--json", o.json_path, "write the statistics and results as JSON at exit");
  app.add_option("--max-periods", o.max_periods, "stop after N periods with a sample (0: no limit)");
  app.add_option("--progress-every", o.progress_every, "a progress line (stderr, --progress-json) every N samples (0: none)");
  app.add_option("--progress-json", o.progress_json, "append progress as JSON lines to this file (the last: \"final\": true)");
  app.add_option("--fifo", o.fifo, "realtime: SCHED_FIFO priority 1..99 and mlockall, when permitted")
      ->check(CLI::Range(0, 99));
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    rc = app.exit(e);
    return false;
  }
  if (o.print_config) {
    if (o.markdown) params::print_markdown(std::cout, runner_tables());
    else params::print_toml(std::cout, runner_tables(), "gyro-rt configuration (gyro-rt --print-config)");
    rc = 0;
    return false;
  }
  if (o.cfg_path.empty()) {
    std::fprintf(stderr, "gyro-rt: error: --config FILE is required\n");
    rc = 2;
    return false;
  }
  return true;
}

// What a physical CAN FD bus would need: a sample and a drive frame every period.
struct CanFdBudget {
  double frames_per_s, load, max_rate_Hz;
  json to_json() const {
    return {{"frames_per_s", frames_per_s}, {"load_at_1_8_Mbit_s", load},
            {"max_control_rate_Hz_at_70pct_load", 0.7 * max_rate_Hz},
            {"bit_rate_needed_Mbit_s", frames_per_s * bus::canfd_frame_bits(bus::kSampleLen) * 1e-6}};
  }
};

CanFdBudget can_fd_budget(const Loaded& L) {
  CanFdBudget b;
  b.frames_per_s = 2.0 * L.rc.control_rate_Hz * L.time_scale;
  b.load = bus::canfd_bus_load(b.frames_per_s, bus::kSampleLen);
  b.max_rate_Hz = 1.0 / (2.0 * bus::canfd_frame_time_s(bus::kSampleLen));
  if (b.load > 0.7)
    std::fprintf(stderr,
                 "gyro-rt: warning: %.0f frames/s of 48 bytes need %.1fx a 1/8 Mbit/s CAN FD bus; only vcan or the "
                 "UDP bus can carry this (a physical bus holds a control rate of at most %.0f Hz)\n",
                 b.frames_per_s, b.load, 0.7 * b.max_rate_Hz);
  return b;
}

// Progress: a human line on stderr (--progress-every) and a JSON line (--progress-json).
// Fixed buffers and one write each: fit for the loop.  The final line marks the end of
// the loop: what follows (reports, JSON) is shutdown, which gyro-hil soak leaves out of
// its memory reading.
template <class Run>
class Progress {
 public:
  Progress(long every, double t0_s) : every_(static_cast<std::uint64_t>(std::max(0L, every))), lines_(every > 0), t0_(t0_s) {}
  bool open(const std::string& path, std::string& err) { return path.empty() || file_.open(path, err); }
  void maybe(const Run& run) {  // real-time safe
    if (every_.due(run.counters().samples)) write(run, false);
  }
  void final(const Run& run) {
    if (lines_ || file_.is_open()) write(run, true);
  }

 private:
  void write(const Run& run, bool last) {
    const RunnerCounters& c = run.counters();
    if (lines_)
      std::fprintf(stderr, "gyro-rt: progress: samples %llu periods %llu lost %llu bad %llu stale %llu resends %llu\n",
                   static_cast<unsigned long long>(c.samples), static_cast<unsigned long long>(c.periods),
                   static_cast<unsigned long long>(c.samples_lost), static_cast<unsigned long long>(c.bad_frames),
                   static_cast<unsigned long long>(c.stale_samples), static_cast<unsigned long long>(c.drive_resends));
    process::JsonLine j;
    j.add("program", "gyro-rt").add("t_s", process::mono_s() - t0_).add("samples", c.samples)
        .add("periods", c.periods).add("samples_lost", c.samples_lost).add("bad_frames", c.bad_frames)
        .add("stale_samples", c.stale_samples).add("sequence_errors", c.sequence_errors)
        .add("drive_resends", c.drive_resends).add("faults", c.faults).add("fault", to_string(run.fault()))
        .add("final", last);
    file_.write(j);
  }
  process::ProgressEvery every_;
  bool lines_;
  double t0_;
  process::ProgressFile file_;
};

// The pacing policy around cycle().  Lockstep: the device time advances only when we
// answer, so wait (bounded, to stay responsive to signals and to the sample deadline) for
// the next frame.  Realtime: one cycle per absolute deadline.  Real-time safe apart from
// what cycle() itself does.
template <class Run>
struct Loop {
  Run& run;
  Progress<Run>& progress;
  bool lockstep;
  long max_periods;
  process::Pacer pacer;
  double t_first = -1;  // the loop's rate is counted from the first sample on

  bool more() const {
    return process::stop_signal() == 0 && !run.stop_requested() &&
           (max_periods == 0 || static_cast<long>(run.counters().samples) < max_periods);
  }
  void realtime_cycle() {
    if (process::wait_next_period(pacer, [] { return process::stop_signal() != 0; }) < 0) return;  // a signal
    run.cycle(process::mono_s());
    pacer.finished(process::mono_ns());
  }
  // The wall time of the loop, from the first sample on (from the start without one).
  double run_all() {
    const double t_start = process::mono_s();
    pacer.start(process::mono_ns());
    while (more()) {
      if (t_first < 0 && run.counters().samples > 0) t_first = process::mono_s();
      progress.maybe(run);
      if (lockstep) run.cycle(process::mono_s(), std::chrono::milliseconds(2));
      else realtime_cycle();
    }
    const double t_end = process::mono_s();
    progress.final(run);
    return t_first > 0 ? t_end - t_first : t_end - t_start;
  }
};

json latency_json(const process::LatencyStats& l) {
  return {{"min", l.min_us()}, {"avg", l.avg_us()}, {"p50", l.percentile_us(50)}, {"p99", l.percentile_us(99)},
          {"max", l.max_us()}, {"count", l.count()}};
}

// What the runner found: states, fault, identification, trim, the record, OPERATE.
template <class Run>
json results_json(const Run& run, const Loaded& L) {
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
    out["identification_record"] = {{"fs_Hz", r.record_fs_Hz > 0 ? r.record_fs_Hz : L.rc.control_rate_Hz},
                                    {"x_m", r.record_x_m}, {"y_m", r.record_y_m}};
  // phi refers to phi_device_s (the angle read-out's window centre), not to end_device_s.
  out["operate"] = {{"start_device_s", r.operate_start_device_s}, {"end_device_s", run.device_time_s()},
                    {"phi_rad", r.phi_rad}, {"phi_device_s", r.phi_device_s}, {"a_m", r.a_m}, {"b_m", r.b_m}};
  return out;
}

// Every RunnerCounters field (the fault matrix reads them) and the bus summary.
void add_counters(json& out, const RunnerCounters& n, const bus::TransportStats& ts) {
  out["bus"] = {{"frames_sent", ts.frames_sent}, {"frames_received", n.frames_received},
                {"frames_lost", n.samples_lost}, {"bad_frames", n.bad_frames},
                {"stale_samples", n.stale_samples}, {"foreign_frames", n.foreign_frames},
                {"commands", n.commands}, {"commands_refused", n.commands_refused},
                {"voltage_clamps", n.voltage_clamps}};
  json bad_by = json::object();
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
}

// cpu_s: the process's CPU time over the loop (every thread: the identification's worker too).
template <class Run>
json loop_json(const Loaded& L, const Loop<Run>& loop, double loop_wall_s, double cpu_s, const std::string& sched) {
  const auto& n = loop.run.counters();
  const double dev_s = loop.run.device_time_s();
  return {{"mode", L.mode}, {"sched", sched}, {"periods", n.periods}, {"wall_s", loop_wall_s}, {"cpu_s", cpu_s},
          {"device_time_s", dev_s}, {"cpu_s_per_device_s", dev_s > 0 ? cpu_s / dev_s : 0.0},
          {"periods_per_s", static_cast<double>(n.samples) / std::max(loop_wall_s, 1e-9)},  // answered samples
          {"samples", n.samples}, {"overruns", loop.pacer.overruns()}, {"resyncs", loop.pacer.resyncs()},
          {"latency_us", latency_json(loop.pacer.latency())}};
}

// Front-end mode's bus budget (docs/frontend.md §7): the worst case of OPERATE and of a
// record transfer on a physical bus at [bus]'s bit rates, stated at start; a configuration
// beyond bus.max_load is refused (exit 2), naming the numbers.
struct FrontEndBudgetReport {
  bus::FrontEndBudget b;
  double status_Hz = 0, truth_Hz = 0;
  json to_json(const bus::BusConfig& bc) const {
    auto flows = [&](const std::vector<bus::BusFlow>& fl) {
      json a = json::array();
      for (const auto& f : fl)
        a.push_back({{"frame", f.name}, {"len", f.len}, {"frames_per_s", f.frames_per_s},
                     {"load", f.frames_per_s * bus::frame_time_s(true, false, f.len, true, bus::timing_of(bc))}});
      return a;
    };
    return {{"nominal_bitrate_bps", bc.nominal_bitrate_bps}, {"data_bitrate_bps", bc.data_bitrate_bps},
            {"max_load", bc.max_load}, {"tick_load", b.tick_load}, {"operate_load", b.operate_load},
            {"transfer_load", b.transfer_load}, {"status_rate_Hz", status_Hz}, {"truth_rate_Hz", truth_Hz},
            {"operate_flows", flows(b.operate_flows)}, {"transfer_flows", flows(b.transfer_flows)}};
  }
};

FrontEndBudgetReport frontend_budget(const Loaded& L) {
  FrontEndBudgetReport r;
  r.status_Hz = L.rc.frontend.loop_rate_Hz / L.rc.status_every;
  r.truth_Hz = L.truth_rate_Hz;
  r.b = bus::frontend_bus_budget(L.rc.frontend, bus::timing_of(L.bc), r.status_Hz, r.truth_Hz);
  char line[200];
  std::snprintf(line, sizeof line, "bus load (worst case, %g Mbit/s / %g Mbit/s): operate %.1f %%, transfer %.1f %% (limit %.0f %%)",
                L.bc.nominal_bitrate_bps * 1e-6, L.bc.data_bitrate_bps * 1e-6, 100 * r.b.operate_load,
                100 * r.b.transfer_load, 100 * L.bc.max_load);
  std::fprintf(stderr, "gyro-rt: %s\n", line);
  if (r.b.worst_load() > L.bc.max_load)
    throw std::runtime_error(std::string(line) + ": above bus.max_load; lower frontend.loop_rate_Hz, raise frontend.st_min_us "
                             "or frontend.transfer_telemetry_every, or raise the bit rates");
  return r;
}

// The record channel: the kernel's CAN_ISOTP socket on SocketCAN, the user-space ISO-TP
// over the runner's own transport (fed by the runner, docs/frontend.md §6) otherwise.
std::unique_ptr<bus::MessageChannel> open_record_channel(const Loaded& L, bus::Transport& t) {
  bus::IsoTpConfig c;
  c.tx_id = L.bc.ids.isotp_fc;
  c.rx_id = L.bc.ids.isotp_data;
  c.extended = L.bc.extended_ids;
  c.brs = L.bc.brs;
  c.st_min_s = L.rc.frontend.st_min_us * 1e-6;
  c.max_message = L.rc.frontend.block_bytes + bus::kBlockOverheadBytes;
  if (L.bc.transport != "socketcan") return std::make_unique<bus::FrameIsoTpChannel>(t, c, false);
  std::string err;
  auto k = bus::KernelIsoTpChannel::open(L.bc.interface, c, err);
  if (!k) throw std::runtime_error(err);
  return k;
}

// What front-end mode did beyond the sample mode's results.
json frontend_json(const FrontEndRunner& run, const bus::MessageChannel& ch) {
  const FrontEndReport& f = run.frontend();
  const RunnerCounters& n = run.counters();
  const bus::MessageChannelStats cs = ch.stats();
  const TrimSolution& t = f.trim_now;
  return {{"calibrate_bias_V", f.calibrate_bias_V}, {"capture_V", f.capture_V}, {"verify_capture_V", f.verify_capture_V},
          {"pll_Hz", f.loops.pll_Hz}, {"pll_bandwidth_Hz", f.loops.pll_bandwidth_Hz}, {"a_ref_m", f.loops.a_ref_m},
          {"energy_loop", {{"kp_V_per_m", f.loops.energy.kp}, {"ki_V_per_m_s", f.loops.energy.ki}}},
          {"quad_loop", {{"kp_V_per_m", f.loops.quadrature.kp}, {"ki_V_per_m_s", f.loops.quadrature.ki}}},
          {"rate_rad_s", run.results().rate_rad_s}, {"a_m", f.a_m}, {"u_Q_V_per_m", f.u_Q_V_per_m},
          {"retrims", f.retrims}, {"retrim_c_N_per_m", f.retrim_c_N_per_m}, {"retrim_s_N_per_m", f.retrim_s_N_per_m},
          {"trim_now", {{"vdc_V", t.v.V_DC}, {"v_xx_V", t.v.v_xx}, {"v_yy_V", t.v.v_yy}, {"v_q_V", t.v.v_q},
                        {"k_tuned_N_per_m", t.k_tuned_N_per_m}}},
          {"record_id", f.record_id}, {"blocks", f.blocks}, {"block_request_rounds", f.block_requests},
          {"fault_reason", run.results().fault_reason},
          {"counters", {{"fe_commands_sent", n.fe_commands_sent}, {"dc_frames_sent", n.dc_frames_sent},
                        {"answer_resends", n.answer_resends}, {"block_requests", n.block_requests},
                        {"capture_repeats", n.capture_repeats}, {"isotp_frames", n.isotp_frames},
                        {"retrims", n.retrims}, {"refused_ticks", n.fe_refused_ticks}}},
          {"record_channel", {{"describe", ch.describe()}, {"messages_received", cs.messages_received},
                              {"receive_errors", cs.receive_errors}, {"rx_wrong_sequence", cs.rx_wrong_sequence},
                              {"rx_timeouts", cs.rx_timeouts}, {"frames_sent", cs.frames_sent}}}};
}

// Realtime setup, progress, the loop, and the report, for either runner.  `extra` adds the
// mode's own JSON.
template <class Run, class Extra>
int run_loop(const Options& o, const Loaded& L, Run& run, const bus::Transport& bus_, double rate_Hz, Extra&& extra) {
  std::string err;
  const process::RealtimeSetup rt = L.rc.lockstep ? process::RealtimeSetup{} : process::enter_realtime(o.fifo);
  if (!rt.error.empty()) std::fprintf(stderr, "gyro-rt: %s; running %s\n", rt.error.c_str(), rt.sched.c_str());
  Progress<Run> progress(o.progress_every, process::mono_s());
  if (!progress.open(o.progress_json, err)) throw std::runtime_error(err);
  if (o.start) run.command(bus::CommandCode::StartCalibration);
  const double period = 1.0 / (rate_Hz * L.time_scale);
  Loop<Run> loop{run, progress, L.rc.lockstep, o.max_periods, process::Pacer(std::llround(period * 1e9))};
  const double cpu0 = process::process_cpu_s();
  const double loop_wall = loop.run_all();
  const double cpu_s = process::process_cpu_s() - cpu0;

  json out = results_json(run, L);
  add_counters(out, run.counters(), bus_.stats());
  extra(out);
  out["loop"] = loop_json(L, loop, loop_wall, cpu_s, rt.sched);
  std::printf("%s\n", out.dump(2).c_str());
  if (!o.json_path.empty()) {
    std::ofstream f(o.json_path);
    f << out.dump(2) << "\n";
    if (!f) throw std::runtime_error(o.json_path + ": cannot write");
  }
  if (run.fault() != FaultCode::None && !run.results().fault_reason.empty())
    std::fprintf(stderr, "gyro-rt: fault: %s\n", run.results().fault_reason.c_str());
  return run.fault() == FaultCode::None ? 0 : 3;
}

int run_frontend(const Options& o, const Loaded& L) {
  const FrontEndBudgetReport budget = frontend_budget(L);  // refuses before anything opens
  std::string err;
  // The runner listens to telemetry and commands (on SocketCAN the kernel filters the rest).
  const std::unique_ptr<bus::Transport> bus_ =
      process::open_transport(L.bc, L.node, process::frontend_runner_ids(L.bc), err);
  if (!bus_) throw std::runtime_error(err);
  const std::unique_ptr<bus::MessageChannel> records = open_record_channel(L, *bus_);
  const bus::FrameCodec codec(L.bc);
  FrontEndRunner run(L.rc, codec, *bus_, *records);
  return run_loop(o, L, run, *bus_, L.rc.frontend.loop_rate_Hz, [&](json& out) {
    out["frontend"] = frontend_json(run, *records);
    out["frontend_bus"] = budget.to_json(L.bc);
  });
}

// The process: open, loop, report.  Throws on a configuration or transport error.
int run_process(const Options& o) {
  Loaded L = load(o.cfg_path, o.sets);
  if (!o.mode.empty()) L.mode = o.mode;
  L.rc.lockstep = L.mode == "lockstep";
  if (L.frontend) return run_frontend(o, L);
  std::string err;
  // The runner listens to samples and commands only (on SocketCAN the kernel filters the rest).
  const std::unique_ptr<bus::Transport> bus_ = process::open_transport(L.bc, L.node, process::runner_ids(L.bc), err);
  if (!bus_) throw std::runtime_error(err);
  const bus::FrameCodec codec(L.bc);
  Runner run(L.rc, codec, *bus_);
  const CanFdBudget budget = can_fd_budget(L);
  return run_loop(o, L, run, *bus_, L.rc.control_rate_Hz, [&](json& out) { out["can_fd_bus"] = budget.to_json(); });
}

}  // namespace

// Exit codes: 0 no fault latched at the end, 3 a fault latched, 2 a configuration,
// transport or output error (CLI11's own codes for a bad command line).
int main(int argc, char** argv) {
  Options o;
  int rc = 0;
  if (!parse_cli(argc, argv, o, rc)) return rc;
  process::install_stop_signals();
  try {
    return run_process(o);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gyro-rt: error: %s\n", e.what());
    return 2;
  }
}
