// gyro-hil demo in front-end mode (loop.link = "frontend", docs/frontend.md): the emulated
// front-end board (gyro-emulator) and gyro-rt as two processes, this process the third
// node.  It commands calibrate -> trim -> operate, adds the perturbation half way through
// OPERATE, records bus.log (candump -L), and checks the run against the emulator's truth:
//   - the identification (h/kn, alpha) against the device, the trim and its verification;
//   - the angle: phi at the end against DeviceTruth's ideal angle -int Omega dt since the
//     reference of phi, and the largest |phi - true pattern angle| over the AngleRate
//     frames after the first 10 ms of OPERATE.  Each AngleRate answers one FeTelemetry
//     (answers_seq); phi refers to that frame's device_time_ns less the AngleRate's age
//     (the averages' delay when stamped, 0 when predicted: runner.angle_predict).
//     DeviceTruth frames carry the truth at their own
//     device times (a tick's end, sent with the next tick); the demo sets
//     emulator.truth_every = 1, so every tick has its truth and the two align exactly
//     (with fewer truth frames the truth is interpolated);
//   - the bus load: gyro-rt's stated worst case of OPERATE (its JSON, computed from the
//     configuration) against tools/diag/busload.py's count of the log over the OPERATE
//     window, with and without the DeviceTruth frames (a real board sends none).  In
//     lockstep the wall clock runs at the machine's pace, not the bus's, so the count is
//     over bus-device-time.log: the same lines stamped with the device time of the tick
//     they belong to.  In realtime the wall clock is the bus's: bus.log itself is counted.
// Exit code 0 only when every check passes.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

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

constexpr double kTrackSkip_s = 0.010;  // the tracking error is taken after this much of OPERATE
// What the demo adds in front-end mode, before the command line's --set (which wins):
//   - the truth every tick, and a bus budget that has room for it: DeviceTruth at 2 kHz
//     costs 21 % of a 1/5 Mbit/s bus (32 bytes: 105.6 us a frame); the runner counts it
//     in its worst case (63.5 % with it, 42.4 % without), so bus.max_load goes to 0.7;
//   - 0.5 s of OPERATE: the re-trim moves the fitted mismatch into the trim at 10 Hz, so
//     the perturbation added half way needs a few of its rounds (the pattern drifts about
//     15 deg from -int Omega dt after it: 0.2 % of the angle over 0.5 s, 0.6 % over 0.1 s).
const std::vector<std::string> kFrontEndSets = {"emulator.truth_every=1", "bus.max_load=0.7", "demo.operate_s=0.5"};

struct TruthPoint {
  std::int64_t t_ns;
  double theta_rad, ideal_rad;
};

struct AnglePoint {
  std::int64_t t_ns;     // device time of the telemetry it answers (-1: not seen)
  std::int64_t wall_us;  // when this node received it
  double phi_rad, rate_rad_s;
  std::uint8_t flags;
  std::uint16_t answers_seq;
  std::int64_t age_ns = 0;  // phi's instant before t_ns (AngleRate's age)
  std::int64_t at_ns() const { return t_ns - age_ns; }
};

// Every frame this node saw, for the device-time log written after the run (an AngleRate
// is stamped with the time of the telemetry it answers, which may reach this node after it:
// on the UDP bus the runner's answer can overtake the emulator's datagram to us).
struct SeenFrame {
  std::int64_t wall_us, dev_ns;
  std::int64_t angle = -1;  // index into FeTrace::angles
  bus::CanFrame frame;
};

// What this node saw of the run, for the analysis after it.
struct FeTrace {
  std::vector<std::int64_t> seq_time_ns = std::vector<std::int64_t>(65536, -1);  // telemetry seq -> device time
  std::uint16_t newest_seq = 0;
  std::vector<TruthPoint> truth;
  std::vector<AnglePoint> angles;
  std::vector<std::size_t> pending;  // angles whose telemetry has not come yet
  std::vector<SeenFrame> frames;
  std::uint64_t unresolved_answers = 0, telemetry = 0;
};

// The run as this node follows it: commands sent, frames seen and logged twice (wall
// and device time).
class FeSession {
 public:
  FeSession(const DemoOptions& d, const Monitor& m, const bus::FrameCodec& codec, const std::string& iface,
            const fs::path& out)
      : d_(d), m_(m), codec_(codec), iface_(iface), out_(out), logf_(out / "bus.log"), log_(logf_) {}
  void run();
  void send(bus::CommandCode c, double a0 = 0, double a1 = 0);
  void drain_tail();
  void close();

  FeTrace trace;
  std::vector<std::string> states;
  double t_dev = 0, t_perturb = -1, t_op0 = -1;
  bool perturbed = false;
  int kernel_fdf = -1;
  std::int64_t first_dev_us = -1, first_wall_us = -1;  // the first line of each log
  std::size_t log_lines() const { return log_.lines(); }

 private:
  bool receive_one();
  void take(const bus::CanFrame& f, std::int64_t wall_us);
  void on_message(const bus::Message& msg, std::int64_t wall_us);
  void on_angle(const AnglePoint& a);
  void resolve_pending(std::uint16_t seq);
  void log_frame(std::int64_t wall_us, const bus::CanFrame& f, bool angle = false);
  bool step_commands();

  const DemoOptions& d_;
  const Monitor& m_;
  const bus::FrameCodec& codec_;
  std::string iface_;
  fs::path out_;
  std::ofstream logf_;
  BusLog log_;
  bus::RunState state_ = bus::RunState::Idle;
  bool started_ = false, stopping_ = false;
  std::int64_t dev_ns_ = 0;  // the device clock: the newest telemetry's time (or a truth's, if later)
  std::uint8_t cmd_seq_ = 0;
  std::uint64_t frames_ = 0;
  Clock::time_point last_start_ = Clock::now();
};

std::int64_t wall_now_us() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

void FeSession::log_frame(std::int64_t wall_us, const bus::CanFrame& f, bool angle) {
  if (first_wall_us < 0) first_wall_us = wall_us;
  log_.write(wall_us, iface_, f);
  trace.frames.push_back({wall_us, dev_ns_, angle ? static_cast<std::int64_t>(trace.angles.size()) - 1 : -1, f});
}

// bus-device-time.log: every frame at the device time of its tick (an AngleRate at its
// telemetry's), in the order received.
void FeSession::close() {
  log_.flush();
  std::ofstream devf(out_ / "bus-device-time.log");
  BusLog dev(devf);
  dev.set_fdf(kernel_fdf == 1);
  for (const SeenFrame& s : trace.frames) {
    std::int64_t t = s.dev_ns;
    if (s.angle >= 0 && trace.angles[static_cast<std::size_t>(s.angle)].t_ns >= 0)
      t = trace.angles[static_cast<std::size_t>(s.angle)].t_ns;
    if (first_dev_us < 0) first_dev_us = t / 1000;
    dev.write(t / 1000, iface_, s.frame);
  }
  dev.flush();
  trace.unresolved_answers = trace.pending.size();
}

void FeSession::send(bus::CommandCode c, double a0, double a1) {
  bus::Command cmd;
  cmd.seq = cmd_seq_++;
  cmd.code = c;
  cmd.arg = {a0, a1, 0};
  bus::CanFrame f;
  codec_.encode(cmd, f);
  if (m_.me->send(f) != bus::IoStatus::Ok)
    std::fprintf(stderr, "demo: sending a command failed: %s\n", m_.me->last_error().c_str());
  if (!m_.own_echo) log_frame(wall_now_us(), f);  // on SocketCAN: logged when it comes back
}

void FeSession::on_message(const bus::Message& msg, std::int64_t wall_us) {
  if (const auto* tm = std::get_if<bus::FeTelemetry>(&msg)) {
    dev_ns_ = static_cast<std::int64_t>(tm->device_time_ns);
    trace.seq_time_ns[tm->seq] = dev_ns_;
    trace.newest_seq = tm->seq;
    ++trace.telemetry;
    t_dev = 1e-9 * static_cast<double>(dev_ns_);
    resolve_pending(tm->seq);
  } else if (const auto* tr = std::get_if<bus::DeviceTruth>(&msg)) {
    // A truth describes the tick before the newest (docs/frontend.md): it does not set the
    // clock back.
    const auto t_ns = static_cast<std::int64_t>(tr->device_time_ns);
    dev_ns_ = std::max(dev_ns_, t_ns);
    trace.truth.push_back({t_ns, tr->theta_true_rad, tr->ideal_rad});
  } else if (const auto* a = std::get_if<bus::AngleRate>(&msg)) {
    // Answering the newest telemetry or an older one (a re-send): its time is known.
    // Ahead of the newest: that telemetry is still on its way to us.
    const bool ahead = trace.telemetry == 0 || static_cast<std::uint16_t>(a->answers_seq - trace.newest_seq - 1) < 0x8000;
    const std::int64_t t = ahead ? -1 : trace.seq_time_ns[a->answers_seq];
    trace.angles.push_back({t, wall_us, a->phi_rad, a->rate_rad_s, a->flags, a->answers_seq,
                            static_cast<std::int64_t>(std::llround(a->age_s * 1e9))});
    if (t < 0) trace.pending.push_back(trace.angles.size() - 1);
    else on_angle(trace.angles.back());
  } else if (const auto* s = std::get_if<bus::StatusReport>(&msg)) {
    if (states.empty() || s->state != state_) states.push_back(std::string(bus::to_string(s->state)));
    state_ = s->state;
    if (state_ == bus::RunState::Fault) {
      std::fprintf(stderr, "runner reports FAULT (code %u)\n", s->fault_code);
      stopping_ = true;
    }
  }
}

void FeSession::on_angle(const AnglePoint& a) {
  if ((a.flags & bus::kAngleRateValid) && t_op0 < 0) t_op0 = 1e-9 * static_cast<double>(a.t_ns);
}

void FeSession::resolve_pending(std::uint16_t seq) {
  std::size_t keep = 0;
  for (std::size_t i : trace.pending) {
    AnglePoint& a = trace.angles[i];
    if (a.answers_seq != seq) {
      trace.pending[keep++] = i;
      continue;
    }
    a.t_ns = trace.seq_time_ns[seq];
    on_angle(a);
  }
  trace.pending.resize(keep);
}

// A frame received: decoded (the device clock moves), then logged.
void FeSession::take(const bus::CanFrame& f, std::int64_t wall_us) {
  bus::Message msg;
  const bool ok = codec_.decode(f, msg) == bus::CodecStatus::Ok;
  if (ok) on_message(msg, wall_us);
  log_frame(wall_us, f, ok && std::holds_alternative<bus::AngleRate>(msg));
}

// One receive (20 ms at most): decoded (the device clock moves), then logged.
bool FeSession::receive_one() {
  bus::CanFrame f;
  std::int64_t rx_ns = 0;
  bool may_receive = true;
  if (kernel_fdf < 0 && m_.sc_fd >= 0) {  // until the first FD frame: look before taking
    const int k = peek_kernel_fdf(m_.sc_fd, 20);
    if (k >= 0) log_.set_fdf((kernel_fdf = k) == 1);
    may_receive = k != -2;
  }
  if (!may_receive || m_.me->receive(f, std::chrono::milliseconds(20), &rx_ns) != bus::IoStatus::Ok) return false;
  ++frames_;
  take(f, rx_ns / 1000);
  return true;
}

bool FeSession::step_commands() {
  // Start once the runner (its Status) and the front end (its telemetry) are both on the
  // bus: the runner sends its calibration bias once, on change, and the board must hear
  // it.  Again if a command got lost while the runner was still binding.
  if (!states.empty() && trace.telemetry > 0 && state_ == bus::RunState::Idle &&
      (!started_ || Clock::now() - last_start_ > std::chrono::seconds(1))) {
    send(bus::CommandCode::StartCalibration);
    started_ = true;
    last_start_ = Clock::now();
  }
  if (t_op0 >= 0 && !perturbed && t_dev >= t_op0 + d_.perturb_at * d_.operate_s) {
    send(bus::CommandCode::AddPerturbation, d_.perturb_h_rel, deg2rad(d_.perturb_alpha_deg));
    t_perturb = t_dev;
    perturbed = true;
  }
  if (t_op0 >= 0 && t_dev >= t_op0 + d_.operate_s) stopping_ = true;
  return stopping_;
}

void FeSession::run() {
  const auto t_begin = Clock::now();
  auto last_progress = Clock::now();
  for (;;) {
    receive_one();
    if (step_commands()) return;
    if (Clock::now() - last_progress > std::chrono::seconds(2)) {
      std::fprintf(stderr, "  device time %.1f ms, state %s, %llu frames\n", 1e3 * t_dev,
                   bus::to_string(state_).data(), static_cast<unsigned long long>(frames_));
      last_progress = Clock::now();
    }
    if (std::chrono::duration<double>(Clock::now() - t_begin).count() > d_.limit_s) {
      std::fprintf(stderr, "demo: no end of OPERATE within %.0f s\n", d_.limit_s);
      return;
    }
  }
}

void FeSession::drain_tail() {
  bus::CanFrame f;
  std::int64_t rx_ns = 0;
  while (m_.me->receive(f, std::chrono::milliseconds(0), &rx_ns) == bus::IoStatus::Ok) take(f, rx_ns / 1000);
}

// --- the angle -----------------------------------------------------------------------------

// The truth at device time t: exact when a frame has it, else linear between the two
// around it.  false outside the truth's span.
bool truth_at(const std::vector<TruthPoint>& tr, std::int64_t t, TruthPoint& out) {
  auto it = std::lower_bound(tr.begin(), tr.end(), t, [](const TruthPoint& p, std::int64_t v) { return p.t_ns < v; });
  if (it == tr.end()) return false;
  if (it->t_ns == t) {
    out = *it;
    return true;
  }
  if (it == tr.begin()) return false;
  const TruthPoint& a = *(it - 1);
  const double w = static_cast<double>(t - a.t_ns) / static_cast<double>(it->t_ns - a.t_ns);
  out = {t, a.theta_rad + w * (it->theta_rad - a.theta_rad), a.ideal_rad + w * (it->ideal_rad - a.ideal_rad)};
  return true;
}

// phi against the truth over OPERATE (the valid AngleRate frames); angle.csv for the plots.
json angle_analysis(const FeTrace& tr, const fs::path& csv_path) {
  std::vector<TruthPoint> truth = tr.truth;
  std::stable_sort(truth.begin(), truth.end(), [](const TruthPoint& a, const TruthPoint& b) { return a.t_ns < b.t_ns; });
  // The truth for a tick's end comes with the next tick (docs/frontend.md, DeviceTruth):
  // the frames after the last truth, one tick's, are not compared.
  const std::int64_t last_truth_ns = truth.empty() ? -1 : truth.back().t_ns;
  std::vector<const AnglePoint*> valid;
  for (const auto& a : tr.angles)
    if ((a.flags & bus::kAngleRateValid) && a.t_ns >= 0 && a.at_ns() <= last_truth_ns) valid.push_back(&a);
  // Each phi against the truth at its own instant (at_ns: stamped frames are age_ns older
  // than their telemetry), interpolated between the truth frames around it.
  TruthPoint ref{}, end{};
  if (valid.empty() || !truth_at(truth, valid.front()->at_ns(), ref) || !truth_at(truth, valid.back()->at_ns(), end))
    return {{"ok", false}, {"why", valid.empty() ? "no valid AngleRate frame" : "no truth at OPERATE's ends"}};
  std::ofstream csv(csv_path);
  csv << "t_s,phi_rad,true_rad,ideal_rad,rate_rad_s,retrim\n";  // since the reference of phi
  double max_err = 0, sum2 = 0, at_s = 0;
  std::size_t n = 0, missing = 0;
  for (const AnglePoint* a : valid) {
    TruthPoint p{};
    if (!truth_at(truth, a->at_ns(), p)) {
      ++missing;
      continue;
    }
    const double t_s = 1e-9 * static_cast<double>(a->at_ns() - ref.t_ns);
    const double truth_rad = p.theta_rad - ref.theta_rad, err = a->phi_rad - truth_rad;
    csv << t_s << ',' << a->phi_rad << ',' << truth_rad << ',' << p.ideal_rad - ref.ideal_rad << ',' << a->rate_rad_s
        << ',' << ((a->flags & bus::kAngleRateRetrim) ? 1 : 0) << '\n';
    if (t_s < kTrackSkip_s) continue;
    ++n;
    sum2 += err * err;
    if (std::abs(err) > max_err) {
      max_err = std::abs(err);
      at_s = t_s;
    }
  }
  const double phi = valid.back()->phi_rad, ideal = end.ideal_rad - ref.ideal_rad, truth_rad = end.theta_rad - ref.theta_rad;
  return {{"ok", n > 0}, {"start_device_s", 1e-9 * static_cast<double>(ref.t_ns)},
          {"end_device_s", 1e-9 * static_cast<double>(end.t_ns)},
          {"duration_s", 1e-9 * static_cast<double>(end.t_ns - ref.t_ns)}, {"angle_frames", valid.size()},
          {"angle_deg", rad2deg(phi)}, {"ideal_angle_deg", rad2deg(ideal)}, {"true_angle_deg", rad2deg(truth_rad)},
          {"angle_error_deg", rad2deg(phi - ideal)}, {"angle_error_rel", ideal != 0 ? (phi - ideal) / ideal : 0.0},
          {"pattern_drift_deg", rad2deg(truth_rad - ideal)},
          {"track", {{"after_s", kTrackSkip_s}, {"frames", n}, {"max_abs_deg", rad2deg(max_err)},
                     {"rms_deg", n ? rad2deg(std::sqrt(sum2 / static_cast<double>(n))) : 0.0}, {"at_s", at_s},
                     {"frames_without_truth", missing}}}};
}

// --- the bus load --------------------------------------------------------------------------

// busload.py over [from_s, to_s) of `log` (seconds since its first line); its JSON.
json busload(const fs::path& log, double from_s, double to_s, const bus::BusConfig& bc, const fs::path& json_out) {
  char args[256];
  std::snprintf(args, sizeof args, " --from %.6f --to %.6f --nominal-bps %.17g --data-bps %.17g --window-ms 10",
                from_s, to_s, bc.nominal_bitrate_bps, bc.data_bitrate_bps);
  const std::string cmd = "/usr/bin/python3 '" + (fs::path(GYRO_HIL_SOURCE_DIR) / "tools/diag/busload.py").string() +
                          "' '" + log.string() + "'" + args + " --json '" + json_out.string() + "' > /dev/null";
  if (std::system(cmd.c_str()) != 0) {
    std::fprintf(stderr, "demo: busload.py failed: %s\n", cmd.c_str());
    return json::object();
  }
  return read_json(json_out);
}

// One count of the log: the load with and without the DeviceTruth frames.
json counted_load(const json& b, std::uint32_t truth_id) {
  char key[16];
  std::snprintf(key, sizeof key, "0x%03X", truth_id);
  const double all = b.value("load", NAN);
  double truth = 0;
  std::uint64_t truth_frames = 0;
  if (b.contains("by_id") && b["by_id"].contains(key)) {
    truth = b["by_id"][key].value("load", 0.0);
    truth_frames = b["by_id"][key].value("frames", 0);
  }
  return {{"with_truth", all}, {"without_truth", all - truth}, {"truth", truth}, {"truth_frames", truth_frames},
          {"frames", b.value("frames", 0)}, {"span_s", b.value("span_s", 0.0)},
          {"peak_10ms_window", b.value("peak_window_load", NAN)}};
}

struct LoadInputs {
  const FeSession& s;
  const json& angle;   // angle_analysis()
  const json& rt_bus;  // runner.json frontend_bus
  bool lockstep;
};

// gyro-rt's stated worst case of OPERATE against busload.py's count over OPERATE.
json load_analysis(const LoadInputs& in, const bus::BusConfig& bc, const fs::path& out) {
  json r;
  double truth_stated = 0;
  for (const auto& f : in.rt_bus.value("operate_flows", json::array()))
    if (f.value("frame", "") == "DeviceTruth") truth_stated = f.value("load", 0.0);
  const double stated = in.rt_bus.value("operate_load", NAN);
  r["stated"] = {{"with_truth", stated}, {"without_truth", stated - truth_stated}, {"truth", truth_stated},
                 {"truth_rate_Hz", in.rt_bus.value("truth_rate_Hz", NAN)}};
  if (!in.angle.value("ok", false)) return r;
  // Device time: the ticks of [first valid answer, last valid answer).
  const double t0 = in.angle["start_device_s"], t1 = in.angle["end_device_s"];
  const double dev0 = 1e-6 * static_cast<double>(in.s.first_dev_us);
  const json dev = busload(out / "bus-device-time.log", t0 - dev0, t1 - dev0, bc, out / "busload-device.json");
  // Wall time: the same answers as this node received them.
  std::int64_t w0 = -1, w1 = -1;
  for (const auto& a : in.s.trace.angles) {
    if (!(a.flags & bus::kAngleRateValid) || a.t_ns < 0) continue;
    if (w0 < 0) w0 = a.wall_us;
    w1 = a.wall_us;
  }
  const double wall0 = 1e-6 * static_cast<double>(w0 - in.s.first_wall_us);
  const double wall1 = 1e-6 * static_cast<double>(w1 - in.s.first_wall_us);
  const json wall = busload(out / "bus.log", wall0, wall1, bc, out / "busload-wall.json");
  r["counted_device_time"] = counted_load(dev, bc.ids.truth);
  r["counted_wall_time"] = counted_load(wall, bc.ids.truth);
  r["time_base"] = in.lockstep ? "device" : "wall";
  const json& c = in.lockstep ? r["counted_device_time"] : r["counted_wall_time"];
  r["counted"] = c;
  r["rel_diff"] = {{"with_truth", c["with_truth"].get<double>() / stated - 1},
                   {"without_truth", c["without_truth"].get<double>() / (stated - truth_stated) - 1}};
  return r;
}

// --- the report ----------------------------------------------------------------------------

json fe_report(const Monitor& m, const FeSession& s, const ModelConfig& mc, const Codes& rc, const json& rj,
               const json& ej) {
  json report;
  report["transport"] = m.use;
  report["interface"] = m.where;
  report["link"] = "frontend";
  report["states"] = rj.value("states", json::array());
  report["fault"] = rj.value("fault", "missing");
  report["identified"] = rj.value("identified", json::object());
  report["truth"] = {{"h_rel_pct", 100 * mc.device.h_N_per_m / mc.device.kn_N_per_m},
                     {"alpha_deg", rad2deg(mc.device.alpha_rad)}, {"kn_N_per_m", mc.device.kn_N_per_m}};
  report["trim"] = rj.value("trim", json::object());
  const json fe = rj.value("frontend", json::object());
  report["frontend"] = {{"calibrate_bias_V", fe.value("calibrate_bias_V", NAN)}, {"capture_V", fe.value("capture_V", NAN)},
                        {"verify_capture_V", fe.value("verify_capture_V", NAN)}, {"pll_Hz", fe.value("pll_Hz", NAN)},
                        {"retrims", fe.value("retrims", 0)}, {"trim_now", fe.value("trim_now", json::object())},
                        {"blocks", fe.value("blocks", 0)}, {"block_request_rounds", fe.value("block_request_rounds", 0)},
                        {"record_channel", fe.value("record_channel", json::object())}};
  const json rb = rj.value("bus", json::object());
  const char* fd_flags = m.use == "socketcan" && s.kernel_fdf == 1 ? "kernel sets FDF" : "BRS/ESI";
  report["bus"] = {{"frames_sent", rb.value("frames_sent", 0)}, {"frames_received", rb.value("frames_received", 0)},
                   {"frames_lost", rb.value("frames_lost", 0)}, {"bad_frames", rb.value("bad_frames", 0)},
                   {"log_lines", s.log_lines()}, {"monitor_dropped", m.me->stats().rx_overflow},
                   {"log_fd_flags", fd_flags}, {"unresolved_answers", s.trace.unresolved_answers},
                   {"telemetry_resends", ej.value("telemetry", json::object()).value("resends", 0)},
                   {"answer_resends", fe.value("counters", json::object()).value("answer_resends", 0)}};
  report["loop"] = rj.value("loop", json::object());
  report["emulator"] = ej;
  report["exit_codes"] = {{"runner", rc.rt}, {"emulator", rc.emu}};
  return report;
}

void print_fe_report(const json& r) {
  std::printf("\nstates: ");
  for (const auto& s : r["states"]) std::printf("%s ", s.get<std::string>().c_str());
  std::printf("\n%-12s %12s %12s %14s\n", "", "h/kn (%)", "alpha (deg)", "kn (N/m)");
  auto row = [](const char* n, const json& j) {
    std::printf("%-12s %12.4f %12.4f %14.6f\n", n, j.value("h_rel_pct", NAN), j.value("alpha_deg", NAN),
                j.value("kn_N_per_m", NAN));
  };
  row("truth", r["truth"]);
  row("identified", r["identified"]);
  const json& tr = r["trim"];
  std::printf("trim: V_DC %.3f V, v_xx %.3f V, v_yy %.3f V, v_q %.3f V; verification residual h/k %.4f %%; "
              "%d re-trims in OPERATE\n", tr.value("vdc_V", NAN), tr.value("v_xx_V", NAN), tr.value("v_yy_V", NAN),
              tr.value("v_q_V", NAN), tr.value("residual_h_rel_pct", NAN), r["frontend"].value("retrims", 0));
  const json& op = r["operate"];
  if (op.value("ok", false))
    std::printf("operate: %.1f ms, phi %.3f deg against DeviceTruth's -int Omega dt %.3f deg: error %.4f %% "
                "(pattern %.3f deg); max |phi - true angle| after %.0f ms %.4f deg (rms %.4f deg, %zu frames)\n",
                1e3 * op["duration_s"].get<double>(), op["angle_deg"].get<double>(), op["ideal_angle_deg"].get<double>(),
                100 * op["angle_error_rel"].get<double>(), op["true_angle_deg"].get<double>(),
                1e3 * op["track"]["after_s"].get<double>(), op["track"]["max_abs_deg"].get<double>(),
                op["track"]["rms_deg"].get<double>(), op["track"]["frames"].get<std::size_t>());
  const json& L = r["bus_load"];
  if (L.contains("counted"))
    std::printf("bus load over OPERATE (%s time): gyro-rt states %.2f %% (%.2f %% without DeviceTruth), busload.py "
                "counts %.2f %% (%.2f %%); DeviceTruth %.2f %% stated, %.2f %% counted\n",
                L["time_base"].get<std::string>().c_str(), 100 * L["stated"]["with_truth"].get<double>(),
                100 * L["stated"]["without_truth"].get<double>(), 100 * L["counted"]["with_truth"].get<double>(),
                100 * L["counted"]["without_truth"].get<double>(), 100 * L["stated"]["truth"].get<double>(),
                100 * L["counted"]["truth"].get<double>());
  const json& rb = r["bus"];
  std::printf("bus: %zu frames logged, lost %d, bad %d; telemetry re-sent %d, answers re-sent %d\n",
              rb["log_lines"].get<std::size_t>(), rb.value("frames_lost", -1), rb.value("bad_frames", -1),
              rb.value("telemetry_resends", -1), rb.value("answer_resends", -1));
}

// The pass criteria ([demo] pass_*), and both processes exiting 0 without a fault.
int fe_judge(json& r, const DemoOptions& d, const Codes& rc) {
  const json& idj = r["identified"];
  const double dh = idj.value("h_rel_pct", NAN) - r["truth"]["h_rel_pct"].get<double>();
  const double da = idj.value("alpha_deg", NAN) - r["truth"]["alpha_deg"].get<double>();
  const json& op = r["operate"];
  const bool id_ok = std::abs(dh) <= d.pass_h_rel_pct && std::abs(da) <= d.pass_alpha_deg;
  const bool verify_ok = r["trim"].contains("residual_h_rel_pct");
  const double rel = op.value("angle_error_rel", NAN);
  const double track = op.value("ok", false) ? op["track"]["max_abs_deg"].get<double>() : NAN;
  const bool angle_ok = op.value("ok", false) && std::abs(rel) < d.pass_angle_rel;
  const bool track_ok = track <= d.pass_track_deg;
  const json& L = r["bus_load"];
  const double l1 = L.contains("rel_diff") ? L["rel_diff"]["with_truth"].get<double>() : NAN;
  const double l2 = L.contains("rel_diff") ? L["rel_diff"]["without_truth"].get<double>() : NAN;
  const bool load_ok = std::abs(l1) <= d.pass_load_rel && std::abs(l2) <= d.pass_load_rel;
  const bool run_ok = r["fault"] == "none" && r["perturbation_added"].get<bool>();
  r["pass"] = {{"identified", id_ok}, {"verified", verify_ok}, {"angle", angle_ok}, {"track", track_ok},
               {"bus_load", load_ok}, {"no_fault_perturbed", run_ok}, {"runner_exit", rc.rt == 0},
               {"emulator_exit", rc.emu == 0}};
  bool ok = true;
  for (const auto& [k, v] : r["pass"].items()) ok = ok && v.get<bool>();
  std::printf("%s: identification %s (h %+.4f %%, alpha %+.4f deg; limits %g, %g), verification %s, angle %s "
              "(%.4f %%; limit %g %%), tracking %s (%.4f deg; limit %g), bus load %s (%+.2f %% / %+.2f %% without "
              "truth; limit %g %%), %s, runner exit %d, emulator exit %d\n",
              ok ? "PASS" : "FAIL", id_ok ? "ok" : "OUT", dh, da, d.pass_h_rel_pct, d.pass_alpha_deg,
              verify_ok ? "ok" : "MISSING", angle_ok ? "ok" : "OUT", 100 * rel, 100 * d.pass_angle_rel,
              track_ok ? "ok" : "OUT", track, d.pass_track_deg, load_ok ? "ok" : "OUT", 100 * l1, 100 * l2,
              100 * d.pass_load_rel, run_ok ? "no fault" : "FAULT or no perturbation", rc.rt, rc.emu);
  return ok ? 0 : 1;
}

}  // namespace

int cmd_demo_frontend(const DemoCommandOptions& o) {
  std::vector<std::string> fe_sets = kFrontEndSets;
  fe_sets.insert(fe_sets.end(), o.sets.begin(), o.sets.end());
  const HilConfig given = load_hil_config(o.cfg_path, fe_sets);
  const DemoOptions& d = given.demo;
  const fs::path out(o.out_dir);
  fs::create_directories(out);
  const Monitor m = open_bus(d, given.bus.interface);
  std::vector<std::string> run_sets = fe_sets;
  run_sets.insert(run_sets.end(), m.sets.begin(), m.sets.end());
  const HilConfig run = load_hil_config(o.cfg_path, run_sets);  // what the children will read
  const ModelConfig& mc = run.model;
  const std::vector<std::string> run_args = config_args(o.cfg_path, run_sets);
  const bus::FrameCodec codec(run.bus);
  std::printf("front-end mode: device h/kn = %.1f %%, alpha = %.1f deg, Q = %.0f; rotation %.0f rad/s; %s; "
              "%.2f s of OPERATE; log %s\n", 100 * mc.device.h_N_per_m / mc.device.kn_N_per_m,
              rad2deg(mc.device.alpha_rad), mc.device.Q(), mc.rotation.rate(0), run.loop.mode.c_str(), d.operate_s,
              (out / "bus.log").c_str());
  std::printf("front-end defaults (before the command line's --set):");
  for (const auto& s : kFrontEndSets) std::printf(" %s", s.c_str());
  std::printf("\n");
  remove_stale_reports(out);
  const pid_t emu = spawn(command(emulator_binary(), run_args, {"--stats-json", (out / "emulator.json").string()}),
                          out / "emulator.out");
  const pid_t rt = spawn(command(runner_binary(), run_args, {"--json", (out / "runner.json").string()}),
                         out / "runner.out");
  FeSession s(d, m, codec, run.bus.interface, out);
  s.run();
  s.send(bus::CommandCode::Stop);
  Codes rc;
  rc.rt = wait_for(rt, 30);
  rc.emu = wait_for(emu, 30);
  s.drain_tail();
  s.close();
  const json rj = read_json(out / "runner.json");
  json report = fe_report(m, s, mc, rc, rj, read_json(out / "emulator.json"));
  report["operate"] = angle_analysis(s.trace, out / "angle.csv");
  report["operate"]["runner_start_device_s"] = rj.value("operate", json::object()).value("start_device_s", NAN);
  report["perturbation_added"] = s.perturbed;
  report["perturbation_device_s"] = s.t_perturb;
  report["bus_load"] = load_analysis({s, report["operate"], rj.value("frontend_bus", json::object()),
                                      run.loop.lockstep()}, run.bus, out);
  print_fe_report(report);
  const int verdict = fe_judge(report, d, rc);
  std::ofstream(out / "report.json") << report.dump(2) << "\n";
  run_plots(out, "demo_frontend_plots.py",
            (out / "demo_identification.png").string() + ", demo_fe_angle.png, demo_fe_load.png");
  if (!o.json_path.empty()) std::ofstream(o.json_path) << report.dump(2) << "\n";
  return verdict;
}

}  // namespace gyro::hil
