// gyro-hil demo: the emulator and the runner as two processes on one bus, with this
// process as a third node that sends the commands, records a candump -L log of
// everything, and reports.
//   transport "socketcan": the three on a SocketCAN interface (vcan0 or a real bus); this
//     node's socket has no ID filter (it sees every frame, as candump does) and receives
//     its own commands back, so bus.log holds the kernel's timestamps and order for all.
//   transport "udp": the UDP bus (cannelloni v2 framing) on loopback, free ports.
//   transport "auto": socketcan when the interface exists, opens and carries CAN FD,
//     else udp.
#include <signal.h>

#include <chrono>
#include <cstdlib>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <utility>
#include <vector>

#include "gyro/bus/candump.hpp"
#include "gyro/bus/codec.hpp"
#include "gyro/model/config.hpp"
#include "commands.hpp"
#include "demo_bus.hpp"
#include "procs.hpp"

namespace gyro::hil {

using json = nlohmann::json;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

// The run as this node follows it: commands sent, frames seen, the angle written.
class Session {
 public:
  Session(const DemoOptions& d, double record_s, const Monitor& m, const bus::FrameCodec& codec,
          const ModelConfig& mc, const std::string& log_iface, const fs::path& out)
      : d_(d), record_s_(record_s), m_(m), codec_(codec), mc_(mc), log_iface_(log_iface), logf_(out / "bus.log"), log_(logf_),
        angle_csv_(out / "angle.csv") {
    angle_csv_ << "t_s,phi_rad,ideal_rad,a_m,b_m\n";  // ideal: -int Omega dt since the first angle frame
  }
  // Until OPERATE has lasted operate_s (or record_s of device time, a FAULT, the time limit).
  void run();
  void send(bus::CommandCode c, double a0 = 0, double a1 = 0);
  void drain_tail();  // the tail of the run still queued for us (our Stop on SocketCAN, the last frames)
  void close() {
    log_.flush();
    angle_csv_.close();  // complete before the plots read it
  }

  std::vector<std::string> states;
  std::vector<std::pair<std::uint64_t, double>> angles;  // the runner's AngleOutput: device time, phi
  std::map<std::uint64_t, double> truths;                 // the emulator's DeviceTruth: device time, theta
  double t_dev = 0, t_perturb = -1;
  bool perturbed = false;
  int kernel_fdf = -1;  // see BusLog
  std::size_t log_lines() const { return log_.lines(); }

 private:
  bool receive_one();
  void on_message(const bus::Message& m);
  void on_angle(const bus::AngleOutput& a);
  bool step_commands();  // true: stop

  const DemoOptions& d_;  // [demo]: operate_s, the perturbation, limit_s
  double record_s_;        // > 0: `gyro-hil record`
  const Monitor& m_;
  const bus::FrameCodec& codec_;
  const ModelConfig& mc_;
  std::string log_iface_;
  std::ofstream logf_;
  BusLog log_;
  std::ofstream angle_csv_;
  bus::RunState state_ = bus::RunState::Idle;
  bool started_ = false, stopping_ = false;
  double t_op0_ = -1, angle_phi0_ = 0;
  std::uint8_t cmd_seq_ = 0;
  std::uint64_t frames_ = 0;
  Clock::time_point last_start_ = Clock::now();
};

void Session::send(bus::CommandCode c, double a0, double a1) {
  bus::Command cmd;
  cmd.seq = cmd_seq_++;
  cmd.code = c;
  cmd.arg = {a0, a1, 0};
  bus::CanFrame f;
  codec_.encode(cmd, f);
  if (m_.me->send(f) != bus::IoStatus::Ok)
    std::fprintf(stderr, "demo: sending a command failed: %s\n", m_.me->last_error().c_str());
  if (m_.own_echo) return;  // logged when it comes back, with the kernel's timestamp
  const auto now = std::chrono::system_clock::now().time_since_epoch();
  log_.write(std::chrono::duration_cast<std::chrono::microseconds>(now).count(), log_iface_, f);
}

void Session::on_angle(const bus::AngleOutput& a) {
  const double t = static_cast<double>(a.device_time_ns) * 1e-9;
  if (t_op0_ < 0) {
    t_op0_ = t;
    angle_phi0_ = a.phi_rad;
  }
  angle_csv_ << t << "," << a.phi_rad << "," << angle_phi0_ - (mc_.rotation.integral(t) - mc_.rotation.integral(t_op0_))
             << "," << a.a_m << "," << a.b_m << "\n";
}

void Session::on_message(const bus::Message& m) {
  if (const auto* s = std::get_if<bus::StatusReport>(&m)) {
    if (states.empty() || s->state != state_) states.push_back(std::string(bus::to_string(s->state)));
    state_ = s->state;
    if (state_ == bus::RunState::Fault) {
      std::fprintf(stderr, "runner reports FAULT (code %u)\n", s->fault_code);
      stopping_ = true;
    }
  } else if (const auto* a = std::get_if<bus::AngleOutput>(&m)) {
    on_angle(*a);
    angles.emplace_back(a->device_time_ns, a->phi_rad);
  } else if (const auto* t = std::get_if<bus::DeviceTruth>(&m)) {
    truths[t->device_time_ns] = t->theta_true_rad;
  } else if (const auto* c = std::get_if<bus::CapacitanceSample>(&m)) {
    t_dev = static_cast<double>(c->device_time_ns) * 1e-9;
  }
}

// One receive (20 ms at most); logs and decodes what came.  false: nothing came.
bool Session::receive_one() {
  bus::CanFrame f;
  std::int64_t rx_ns = 0;
  bool may_receive = true;
  if (kernel_fdf < 0 && m_.sc_fd >= 0) {  // until the first FD frame: look before taking
    const int k = peek_kernel_fdf(m_.sc_fd, 20);
    if (k >= 0) log_.set_fdf((kernel_fdf = k) == 1);
    may_receive = k != -2;  // nothing there yet: look again next time round
  }
  if (!may_receive || m_.me->receive(f, std::chrono::milliseconds(20), &rx_ns) != bus::IoStatus::Ok) return false;
  ++frames_;
  log_.write(rx_ns / 1000, log_iface_, f);
  bus::Message msg;
  if (codec_.decode(f, msg) == bus::CodecStatus::Ok) on_message(msg);
  return true;
}

bool Session::step_commands() {
  // Start once the runner is on the bus (its first Status frame), and again if a
  // command got lost while it was still binding.
  if (!states.empty() && state_ == bus::RunState::Idle &&
      (!started_ || Clock::now() - last_start_ > std::chrono::seconds(1))) {
    send(bus::CommandCode::StartCalibration);
    started_ = true;
    last_start_ = Clock::now();
  }
  if (t_op0_ >= 0 && !perturbed && t_dev >= t_op0_ + d_.perturb_at * d_.operate_s) {
    send(bus::CommandCode::AddPerturbation, d_.perturb_h_rel, deg2rad(d_.perturb_alpha_deg));
    t_perturb = t_dev;
    perturbed = true;
  }
  if (t_op0_ >= 0 && t_dev >= t_op0_ + d_.operate_s) stopping_ = true;
  if (record_s_ > 0 && t_dev >= record_s_) stopping_ = true;
  return stopping_;
}

void Session::run() {
  const auto t_begin = Clock::now();
  const double limit_s = d_.limit_s;
  auto last_progress = Clock::now();
  for (;;) {
    receive_one();
    if (step_commands()) return;
    if (Clock::now() - last_progress > std::chrono::seconds(2)) {
      std::fprintf(stderr, "  device time %.1f ms, state %s, %llu frames\n", 1e3 * t_dev,
                   bus::to_string(state_).data(), static_cast<unsigned long long>(frames_));
      last_progress = Clock::now();
    }
    if (std::chrono::duration<double>(Clock::now() - t_begin).count() > limit_s) {
      std::fprintf(stderr, "demo: no OPERATE within %.0f s\n", limit_s);
      return;
    }
  }
}

void Session::drain_tail() {
  bus::CanFrame f;
  std::int64_t rx_ns = 0;
  while (m_.me->receive(f, std::chrono::milliseconds(0), &rx_ns) == bus::IoStatus::Ok)
    log_.write(rx_ns / 1000, log_iface_, f);
}

// The runner's angle frames against the emulator's truth frames of the same device time,
// from 10 ms after the release (both count from x: the only offset is the truth's branch,
// a multiple of pi, taken at the first pair).
json angle_against_truth(const Session& s, double t_release_s) {
  std::size_t n = 0, matched = 0;
  double worst = 0, worst_t = -1, branch = NAN;
  for (const auto& [ns, phi] : s.angles) {
    const double t = 1e-9 * static_cast<double>(ns);
    const auto it = s.truths.find(ns);
    if (it == s.truths.end()) continue;
    if (std::isnan(branch)) branch = kPi * std::round((it->second - phi) / kPi);
    if (t_release_s < 0 || t < t_release_s + 10e-3) continue;
    ++matched;
    const double err = std::abs(phi - (it->second - branch));
    if (err > worst) worst = err, worst_t = t;
  }
  for (const auto& a : s.angles)
    if (t_release_s >= 0 && 1e-9 * static_cast<double>(a.first) >= t_release_s + 10e-3) ++n;
  return {{"angle_frames_after_10ms", n}, {"with_truth_frame", matched}, {"truth_frames", s.truths.size()},
          {"max_abs_phi_minus_truth_deg", matched ? rad2deg(worst) : NAN},
          {"at_device_s", worst_t}};
}

// The report from both processes' JSON and what this node saw.
json report_json(const Monitor& m, const Session& s, const ModelConfig& mc, const Codes& rc, const json& rj,
                 const json& ej) {
  json report;
  report["transport"] = m.use;
  report["interface"] = m.where;
  report["states"] = rj.value("states", json::array());
  report["identified"] = rj.value("identified", json::object());
  report["truth"] = {{"h_rel_pct", 100 * mc.device.h_N_per_m / mc.device.kn_N_per_m},
                     {"alpha_deg", rad2deg(mc.device.alpha_rad)}, {"kn_N_per_m", mc.device.kn_N_per_m}};
  report["trim"] = rj.value("trim", json::object());
  const json op = rj.value("operate", json::object());
  // The runner's angle refers to phi_device_s (its read-out window's centre).
  const double t0 = op.value("start_device_s", -1.0), t1 = op.value("phi_device_s", op.value("end_device_s", 0.0));
  const double ideal = -(mc.rotation.integral(t1) - mc.rotation.integral(t0));
  const double phi = op.value("phi_rad", 0.0);
  report["operate"] = {{"duration_s", t1 - t0}, {"ideal_angle_deg", rad2deg(ideal)}, {"angle_deg", rad2deg(phi)},
                       {"angle_error_deg", rad2deg(phi - ideal)},
                       {"angle_error_rel", ideal != 0 ? (phi - ideal) / ideal : 0.0},
                       {"perturbation_added", s.perturbed}, {"perturbation_device_s", s.t_perturb},
                       {"start_device_s", t0}, {"against_truth", angle_against_truth(s, t0)}};
  const json rb = rj.value("bus", json::object());
  const char* fd_flags = m.use == "socketcan" && s.kernel_fdf == 1 ? "kernel sets FDF" : "BRS/ESI";
  report["bus"] = {{"frames_sent", rb.value("frames_sent", 0)}, {"frames_received", rb.value("frames_received", 0)},
                   {"frames_lost", rb.value("frames_lost", 0)}, {"bad_frames", rb.value("bad_frames", 0)},
                   {"log_lines", s.log_lines()}, {"monitor_dropped", m.me->stats().rx_overflow},
                   {"log_fd_flags", fd_flags}};
  report["loop"] = rj.value("loop", json::object());
  report["emulator"] = ej;
  report["exit_codes"] = {{"runner", rc.rt}, {"emulator", rc.emu}};
  return report;
}

void print_report(const json& report, const Monitor& m) {
  std::printf("\nstates: ");
  for (const auto& s : report["states"]) std::printf("%s ", s.get<std::string>().c_str());
  std::printf("\n%-12s %12s %12s %14s\n", "", "h/kn (%)", "alpha (deg)", "kn (N/m)");
  auto row = [](const char* n, const json& j) {
    std::printf("%-12s %12.4f %12.4f %14.6f\n", n, j.value("h_rel_pct", NAN), j.value("alpha_deg", NAN),
                j.value("kn_N_per_m", NAN));
  };
  row("truth", report["truth"]);
  row("identified", report["identified"]);
  const json& tr = report["trim"];
  std::printf("trim: V_DC %.3f V, v_xx %.3f V, v_yy %.3f V, v_q %.3f V, residual h/k %.4f %%\n",
              tr.value("vdc_V", NAN), tr.value("v_xx_V", NAN), tr.value("v_yy_V", NAN), tr.value("v_q_V", NAN),
              tr.value("residual_h_rel_pct", NAN));
  const json& op = report["operate"];
  std::printf("operate: %.1f ms, angle %.2f deg against -int Omega dt = %.2f deg: error %.3f %% "
              "(1 %% perturbation added half way)\n",
              1e3 * op["duration_s"].get<double>(), op["angle_deg"].get<double>(),
              op["ideal_angle_deg"].get<double>(), 100 * op["angle_error_rel"].get<double>());
  const json& at = op["against_truth"];
  std::printf("angle frames against the emulator's DeviceTruth: max |phi - truth| %.4f deg over %zu of %zu frames "
              "after 10 ms of OPERATE\n",
              at["max_abs_phi_minus_truth_deg"].is_number() ? at["max_abs_phi_minus_truth_deg"].get<double>() : NAN,
              at["with_truth_frame"].get<std::size_t>(), at["angle_frames_after_10ms"].get<std::size_t>());
  const json& rb = report["bus"];
  std::printf("bus: %llu frames logged, lost %d, bad %d; loop %.0f periods/s\n",
              static_cast<unsigned long long>(rb["log_lines"].get<std::size_t>()), rb.value("frames_lost", -1),
              rb.value("bad_frames", -1), report["loop"].value("periods_per_s", 0.0));
  if (m.use == "socketcan")
    std::printf("monitor: %llu frames dropped by the kernel (receive queue full)\n",
                static_cast<unsigned long long>(m.me->stats().rx_overflow));
}

// The pass criteria ([demo] pass_*; by default h within 0.05 % (of k_n) and alpha within
// 0.05 deg of the truth, the angle within 1 % of -int Omega dt), both processes exiting 0.
int judge(json& report, const DemoOptions& d, const Codes& rc) {
  const json& idj = report["identified"];
  const double dh = idj.value("h_rel_pct", NAN) - report["truth"]["h_rel_pct"].get<double>();
  const double da = idj.value("alpha_deg", NAN) - report["truth"]["alpha_deg"].get<double>();
  const double rel = report["operate"]["angle_error_rel"].get<double>();
  const bool id_ok = std::abs(dh) <= d.pass_h_rel_pct && std::abs(da) <= d.pass_alpha_deg;
  const bool angle_ok = report["operate"]["start_device_s"].get<double>() > 0 && std::abs(rel) < d.pass_angle_rel;
  const bool exit_ok = rc.rt == 0 && rc.emu == 0;
  report["pass"] = {{"identified", id_ok}, {"angle", angle_ok}, {"runner_exit", rc.rt == 0},
                    {"emulator_exit", rc.emu == 0}};
  const bool ok = exit_ok && id_ok && angle_ok;
  std::printf("%s: identification %s (h %+.4f %%, alpha %+.4f deg; limits %g, %g), angle %s (%.3f %%; limit %g %%), "
              "runner exit %d, emulator exit %d\n", ok ? "PASS" : "FAIL", id_ok ? "ok" : "OUT", dh, da,
              d.pass_h_rel_pct, d.pass_alpha_deg, angle_ok ? "ok" : "OUT", 100 * rel, 100 * d.pass_angle_rel, rc.rt,
              rc.emu);
  return ok ? 0 : 1;
}

// `gyro-hil record`: pass when both exit 0 and the log reaches record_s of device time.
int record_verdict(double record_s, const Session& s, const Codes& rc, const fs::path& out) {
  std::printf("recorded %llu frames up to device time %.4f s (states:", static_cast<unsigned long long>(s.log_lines()),
              s.t_dev);
  for (const auto& st : s.states) std::printf(" %s", st.c_str());
  std::printf(") in %s; runner exit %d, emulator exit %d\n", (out / "bus.log").c_str(), rc.rt, rc.emu);
  return (rc.rt == 0 && rc.emu == 0 && s.t_dev >= record_s) ? 0 : 1;
}

}  // namespace

// o.record_s > 0: `gyro-hil record`: the same run, stopped once the device time reaches
// record_s (the calibration's settle, deflection and ring-down), leaving bus.log.
int cmd_demo(const DemoCommandOptions& o) {
  // [demo] and [bus] as given (the file and --set): a bad file or --set fails here, before
  // any process.  The children get the same --set plus the monitor's.
  const HilConfig given = load_hil_config(o.cfg_path, o.sets);
  if (given.loop.frontend()) {
    if (o.record_s > 0) throw std::runtime_error("record: loop.link = \"frontend\" has no sample stream to record; "
                                                 "use demo (its bus.log) instead");
    return cmd_demo_frontend(o);
  }
  const DemoOptions& d = given.demo;
  const fs::path out(o.out_dir);
  fs::create_directories(out);
  const Monitor m = open_bus(d, given.bus.interface);
  std::vector<std::string> run_sets = o.sets;
  run_sets.insert(run_sets.end(), m.sets.begin(), m.sets.end());
  const HilConfig run = load_hil_config(o.cfg_path, run_sets);  // what the children will read
  const ModelConfig& mc = run.model;
  const bus::BusConfig& bc = run.bus;
  const std::vector<std::string> run_args = config_args(o.cfg_path, run_sets);
  const bus::FrameCodec codec(bc);
  std::printf("device: h/kn = %.1f %%, alpha = %.1f deg, Q = %.0f; rotation %.0f rad/s; log %s\n",
              100 * mc.device.h_N_per_m / mc.device.kn_N_per_m, rad2deg(mc.device.alpha_rad), mc.device.Q(),
              mc.rotation.rate(0), (out / "bus.log").c_str());
  remove_stale_reports(out);  // a run that writes none must not read an earlier one
  const pid_t emu = spawn(command(emulator_binary(), run_args, {"--stats-json", (out / "emulator.json").string()}),
                          out / "emulator.out");
  const pid_t rt = spawn(command(runner_binary(), run_args, {"--json", (out / "runner.json").string()}),
                         out / "runner.out");
  // The log names the interface as candump does; on UDP the configured name.
  Session s(d, o.record_s, m, codec, mc, bc.interface, out);
  s.run();
  s.send(bus::CommandCode::Stop);
  Codes rc;
  rc.rt = wait_for(rt, 30);
  rc.emu = wait_for(emu, 30);
  s.drain_tail();
  s.close();
  if (o.record_s > 0) return record_verdict(o.record_s, s, rc, out);
  json report = report_json(m, s, mc, rc, read_json(out / "runner.json"), read_json(out / "emulator.json"));
  print_report(report, m);
  const int verdict = judge(report, d, rc);
  std::ofstream(out / "report.json") << report.dump(2) << "\n";
  run_plots(out, "demo_plots.py", (out / "demo_identification.png").string() + ", demo_voltages.png, demo_angle.png");
  if (!o.json_path.empty()) std::ofstream(o.json_path) << report.dump(2) << "\n";
  return verdict;
}

}  // namespace gyro::hil
