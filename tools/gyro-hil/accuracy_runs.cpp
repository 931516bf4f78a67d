#include "accuracy_runs.hpp"

#include <chrono>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <limits>
#include <map>
#include <memory>
#include <stdexcept>

#include <Eigen/Dense>

#include "gyro/bus/bitrate.hpp"
#include "gyro/bus/memory_bus.hpp"
#include "gyro/bus/message_channel.hpp"
#include "gyro/bus/record_transfer.hpp"
#include "gyro/control/frontend_loops.hpp"
#include "gyro/emulator/emulator.hpp"
#include "gyro/emulator/frontend_emulator.hpp"
#include "gyro/model/readout.hpp"
#include "gyro/runner/frontend_runner.hpp"
#include "gyro/runner/runner.hpp"

namespace gyro::hil {

namespace {

using Clock = std::chrono::steady_clock;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr auto kNoWait = std::chrono::nanoseconds(0);

double wall_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// The listener's count of OPERATE's traffic: frames and their time on a physical bus at
// [bus]'s bit rates (worst-case stuffing, as the budget of docs/frontend.md §7).
struct Traffic {
  bus::CanFdTiming timing;
  std::uint64_t frames = 0;
  double wire_s = 0;
  void add(const bus::CanFrame& f) {
    ++frames;
    wire_s += bus::frame_time_s(f.fd, f.extended, f.len, true, timing, f.brs);
  }
};

// One angle frame against the truth at its device time, both from the reference.
struct Comparison {
  double t0 = -1, truth0 = 0, ideal0 = 0;
  double next_series_s = 0;
  bool ended = false;
  void frame(const AccuracyCase& c, double t, double phi, double truth, double ideal, AccuracyResult& r) {
    if (ended || !(t0 >= 0) || t < t0 || !std::isfinite(truth)) return;
    const double err = std::abs(rad2deg(phi - (truth - truth0)));
    if (t - t0 >= next_series_s) {
      next_series_s += c.series_every_s;
      r.series_t_s.push_back(t - t0);
      r.series_phi_err_deg.push_back(rad2deg(phi - (truth - truth0)));
      r.series_drag_deg.push_back(rad2deg((truth - truth0) - (ideal - ideal0)));
    }
    if (t - t0 >= c.skip_s) {
      ++r.frames;
      if (err > r.max_err_deg) {
        r.max_err_deg = err;
        r.max_err_at_s = t - t0;
      }
    }
    if (t - t0 >= c.operate_s) {  // the figures at the end: the first frame at operate_s
      ended = true;
      r.end_s = t;
      r.ideal_deg = rad2deg(ideal - ideal0);
      r.phi_deg = rad2deg(phi);
      r.angle_err_deg = r.phi_deg - r.ideal_deg;
      r.angle_err_pct = 100 * std::abs(r.angle_err_deg) / std::max(1e-12, std::abs(r.ideal_deg));
      r.truth_err_deg = rad2deg(truth - truth0) - r.ideal_deg;
    }
  }
};

void finish(const FaultCode fault, const RunnerResults& res, AccuracyResult& r, const Traffic& tr,
            const Comparison& cmp, Clock::time_point t0) {
  for (auto s : res.states) r.states.push_back(std::string(bus::to_string(s)));
  r.fault = to_string(fault);
  r.fault_reason = res.fault_reason;
  if (res.identified) {
    r.h_rel_pct = 100 * res.id.h_rel();
    r.alpha_deg = rad2deg(res.id.alpha_rad);
  }
  r.operate_start_s = res.operate_start_device_s;
  r.operated = cmp.ended && fault == FaultCode::None && !r.states.empty() && r.states.back() == "OPERATE";
  const double span = r.end_s - cmp.t0;
  if (cmp.ended && span > 0) {
    r.frames_per_s = static_cast<double>(tr.frames) / span;
    r.bus_load = tr.wire_s / span;
  }
  r.wall_s = wall_since(t0);
}

// Either loop (FeLoop, SampleLoop): StartCalibration, then rounds until the comparison has
// its end, a fault, t_max device seconds, or limit_wall_s of wall time (checked every
// check_every rounds); then the result's common part.
template <class Loop>
void run_to_end(Loop& L, double t_max_s, std::uint64_t check_every, double limit_wall_s, Clock::time_point t_start) {
  L.run.command(bus::CommandCode::StartCalibration);
  std::uint64_t rounds = 0;
  while (!L.cmp.ended && L.run.fault() == FaultCode::None && L.t_dev() < t_max_s) {
    L.step();
    if (++rounds % check_every == 0 && wall_since(t_start) > limit_wall_s) break;
  }
  finish(L.run.fault(), L.run.results(), L.result, L.traffic, L.cmp, t_start);
}

// ---- front-end mode ---------------------------------------------------------------------

bus::IsoTpConfig record_channel_config(const RunnerConfig& rc, const bus::BusConfig& bc) {
  bus::IsoTpConfig c;  // as gyro-rt's record channel over a transport
  c.tx_id = bc.ids.isotp_fc;
  c.rx_id = bc.ids.isotp_data;
  c.extended = bc.extended_ids;
  c.brs = bc.brs;
  c.st_min_s = rc.frontend.st_min_us * 1e-6;
  c.max_message = rc.frontend.block_bytes + bus::kBlockOverheadBytes;
  return c;
}

// The runner on node 0, the board behind node 1, the listener on node 2.
struct FeLoop {
  const AccuracyCase& c;
  bus::MemoryBus mb{3};
  bus::FrameCodec codec;
  emu::FrontEndEmulator emu;
  bus::FrameIsoTpChannel records;
  FrontEndRunner run;
  const RotationProfile rot;
  double wall = 0, tick_s;
  std::uint64_t ticks = 0;
  // By tick (NaN: not seen).  The board's truth for a tick's end comes with the next
  // tick (board.hpp), so each angle frame is compared when both are in (compare()).
  std::vector<double> truth, u_Q, phi;
  std::vector<char> compared;
  std::map<std::uint64_t, bus::FeTelemetry> pending_rows;  // --frames: T rows awaiting their truth
  bool stamped = false;  // the runner's AngleRate frames carry an age (compared at once)
  Traffic traffic;
  Comparison cmp;
  bool perturbed = false;
  std::ofstream frames;  // AccuracyCase::frames_csv

  FeLoop(const AccuracySetup& s, const AccuracyCase& cs)
      : c(cs), codec(s.emu.bus), emu(s.emu), records(mb.node(0), record_channel_config(s.runner, s.emu.bus), false),
        run(s.runner, codec, mb.node(0), records), rot(s.emu.model.rotation),
        tick_s(1.0 / s.emu.frontend.loop_rate_Hz) {
    traffic.timing = bus::timing_of(s.emu.bus);
    if (!c.frames_csv.empty()) {
      frames.open(c.frames_csv);
      if (!frames) throw std::runtime_error("cannot write " + c.frames_csv);
      frames << std::setprecision(12)
             << "kind,tick,device_s,Cx_m,Sx_m,Cy_m,Sy_m,omega_rad_s,status,mode,truth_rad,ideal_rad,phi_rad,rate_rad_s,u_E_V,"
                "u_Q_V_per_m,age_s\n";
    }
    // A stamped AngleRate (runner.angle_predict false) refers to its telemetry's instant,
    // about 0.35 ms before the tick's end: its truth comes from the board's per-sample
    // history (50 ms of it).
    emu.board().enable_truth_history(static_cast<std::size_t>(0.05 * s.emu.frontend.inner_rate_Hz));
    emu.start(wall);
    note_tick();
  }
  double t_dev() const { return emu.device_time_s(); }
  void grow(std::uint64_t k) {
    if (truth.size() > k) return;
    truth.resize(k + 1, kNaN);
    u_Q.resize(k + 1, kNaN);
    phi.resize(k + 1, kNaN);
    compared.resize(k + 1, 0);
  }
  void note_tick() {
    ticks = emu.periods();
    grow(ticks);
    const auto& b = emu.board();
    const auto j = static_cast<std::uint64_t>(std::llround(b.true_pattern_time_s() / tick_s));
    if (j <= ticks) truth[j] = b.true_pattern_angle_rad();
    u_Q[ticks] = b.current_telemetry().u_Q_V_per_m;
    const double t0 = run.results().operate_start_device_s;
    const auto r = static_cast<std::uint64_t>(std::llround(std::max(0.0, t0) / tick_s));
    if (!stamped && cmp.t0 < 0 && t0 >= 0 && r <= ticks && std::isfinite(truth[r])) {  // the reference tick's truth is in
      cmp.t0 = t0;
      cmp.truth0 = truth[r];
      cmp.ideal0 = rot.ideal_angle(t0);
      for (std::uint64_t k = r; k <= j; ++k) compare(k);
    }
    if (j <= ticks) compare(j);
    flush_rows(j);
    disturb();
  }
  // Tick k's angle frame against its truth, once both are in.
  void compare(std::uint64_t k) {
    if (cmp.t0 < 0 || k >= truth.size() || compared[k] || !std::isfinite(phi[k]) || !std::isfinite(truth[k])) return;
    compared[k] = 1;
    const double t = static_cast<double>(k) * tick_s;
    cmp.frame(c, t, phi[k], truth[k], rot.ideal_angle(t), result);
  }
  // The in-run perturbation and the drift, applied between ticks (from the next one on).
  void disturb() {
    if (cmp.t0 < 0) return;
    const double t = t_dev() - cmp.t0;
    if (!perturbed && c.perturb_h_rel != 0 && t >= c.perturb_at_s) {
      perturbed = emu.board().add_perturbation(c.perturb_h_rel, deg2rad(c.perturb_alpha_deg));
      if (!perturbed) throw std::runtime_error("the perturbation was refused");
    }
    if (c.drift_h_rel_per_s != 0 && t >= c.drift_from_s && t < c.drift_to_s &&
        !emu.board().add_perturbation(c.drift_h_rel_per_s * tick_s, deg2rad(c.drift_alpha_deg)))
      throw std::runtime_error("the drift was refused");
  }
  // The tick a 16-bit sequence number names: the newest one with those low bits.
  std::uint64_t tick_of(std::uint16_t seq) const {
    return ticks - static_cast<std::uint16_t>(static_cast<std::uint16_t>(ticks) - seq);
  }
  void record_telemetry(const bus::CanFrame& f) {
    bus::FeTelemetry tm;
    if (codec.kind(f) != bus::FrameKind::Telemetry || codec.decode(f, tm) != bus::CodecStatus::Ok) return;
    pending_rows[tick_of(tm.seq)] = tm;
  }
  // The T rows up to tick j, with the truth now known (all of them at the end: j = max).
  void flush_rows(std::uint64_t j) {
    while (frames.is_open() && !pending_rows.empty() && pending_rows.begin()->first <= j) {
      write_row(pending_rows.begin()->first, pending_rows.begin()->second);
      pending_rows.erase(pending_rows.begin());
    }
  }
  void write_row(std::uint64_t k, const bus::FeTelemetry& tm) {
    frames << "T," << k << ',' << static_cast<double>(tm.device_time_ns) * 1e-9 << ',' << tm.Cx_m << ',' << tm.Sx_m
           << ',' << tm.Cy_m << ',' << tm.Sy_m << ',' << tm.omega_rad_s << ',' << tm.status << ','
           << static_cast<int>(tm.mode) << ',' << (k < truth.size() ? truth[k] : kNaN) << ','
           << rot.ideal_angle(static_cast<double>(k) * tick_s)
           << ",,," << tm.u_E_V << ',' << tm.u_Q_V_per_m << ",\n";
  }
  // --frames: an A row; a stamped one carries the truth and -int Omega dt at its instant
  // (the truth of a predicted one is in its tick's T row).
  void write_angle_row(std::uint64_t k, const bus::AngleRate& a, const double* truth, const double* ideal) {
    if (!frames.is_open()) return;
    frames << "A," << k << ',' << static_cast<double>(k) * tick_s << ",,,,,,,,";
    if (truth) frames << *truth;
    frames << ',';
    if (ideal) frames << *ideal;
    frames << ',' << a.phi_rad << ',' << a.rate_rad_s << ",,," << a.age_s << '\n';
  }
  void listen() {
    bus::CanFrame f;
    bus::AngleRate a;
    while (mb.node(2).receive(f, kNoWait) == bus::IoStatus::Ok) {
      if (cmp.t0 >= 0 && !cmp.ended) traffic.add(f);
      if (frames.is_open()) record_telemetry(f);
      if (codec.kind(f) != bus::FrameKind::AngleRate || codec.decode(f, a) != bus::CodecStatus::Ok) continue;
      const std::uint64_t k = tick_of(a.answers_seq);
      if (!(a.flags & bus::kAngleRateValid)) continue;
      const double t_k = static_cast<double>(k) * tick_s;
      if (a.age_s > 0) {
        // Stamped: phi at t_k - age, against the truth at that instant, now (the history
        // holds it: the window centred there is whole once the age exceeds its 80 us).
        stamped = true;
        const double t_m = t_k - a.age_s, truth_m = emu.board().true_pattern_angle_at_rad(t_m);
        const double ideal_m = rot.ideal_angle(t_m), t0 = run.results().operate_start_device_s;
        if (cmp.t0 < 0 && t0 >= 0 && std::llround(t0 / tick_s) == static_cast<long long>(k) && std::isfinite(truth_m)) {
          cmp.t0 = t0;  // the reference frame: phi = 0 at its instant
          cmp.truth0 = truth_m;
          cmp.ideal0 = ideal_m;
        }
        write_angle_row(k, a, &truth_m, &ideal_m);
        cmp.frame(c, t_k, a.phi_rad, truth_m, ideal_m, result);
        continue;
      }
      write_angle_row(k, a, nullptr, nullptr);
      grow(k);
      phi[k] = a.phi_rad;
      compare(k);
    }
  }
  // One round: the board's frames out, the runner's cycle, its frames in.
  void step() {
    bus::CanFrame f;
    while (emu.pop_output(wall, f)) mb.node(1).send(f);
    run.cycle(wall);
    listen();
    while (mb.node(1).receive(f, kNoWait) == bus::IoStatus::Ok) emu.on_frame(f, wall);
    emu.poll(wall);
    if (emu.periods() != ticks) note_tick();
    wall = std::max(wall + 1e-6, t_dev());
  }
  AccuracyResult result;
};

// u_Q over a window: its rms, and the amplitude of its sin 2theta / cos 2theta part (the
// mismatch's signature, G u_Q = -h sin 2(theta - alpha); the rest is the loop's noise),
// by least squares on 1, cos 2theta, sin 2theta with theta the device's pattern angle.
struct UqWindow {
  double rms = kNaN, amplitude = kNaN;
};
UqWindow fit_u_Q(const FeLoop& L, double from_s, double to_s) {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d y = Eigen::Vector3d::Zero();
  double sum2 = 0;
  std::size_t n = 0;
  for (std::size_t k = 0; k < L.u_Q.size(); ++k) {
    const double t = static_cast<double>(k) * L.tick_s - L.cmp.t0;
    if (!(t >= from_s && t < to_s) || !std::isfinite(L.u_Q[k]) || !std::isfinite(L.truth[k])) continue;
    const Eigen::Vector3d phi(1.0, std::cos(2 * L.truth[k]), std::sin(2 * L.truth[k]));
    A += phi * phi.transpose();
    y += L.u_Q[k] * phi;
    sum2 += L.u_Q[k] * L.u_Q[k];
    ++n;
  }
  UqWindow w;
  if (n < 10) return w;
  const Eigen::Vector3d x = A.ldlt().solve(y);
  w.rms = std::sqrt(sum2 / static_cast<double>(n));
  w.amplitude = std::hypot(x[1], x[2]);
  return w;
}

}  // namespace

AccuracyResult run_frontend_accuracy(const AccuracySetup& s, const AccuracyCase& c) {
  const auto t_start = Clock::now();
  auto L = std::make_unique<FeLoop>(s, c);
  AccuracyResult& r = L->result;
  r.mode = "frontend";
  // device seconds: calibration takes about 1
  run_to_end(*L, 30 + c.operate_s + c.drift_to_s, 4096, c.limit_wall_s, t_start);
  L->flush_rows(std::numeric_limits<std::uint64_t>::max());
  r.retrims = L->run.frontend().retrims;
  if (c.drift_h_rel_per_s != 0 && L->cmp.t0 >= 0) {
    const double G = mean_force_per_volt(s.runner.nominal.el, L->run.frontend().trim_now.v);
    const double kn = s.emu.model.device.kn_N_per_m;
    const UqWindow a = fit_u_Q(*L, c.drift_from_s, c.drift_from_s + c.u_Q_window_s);
    const UqWindow b = fit_u_Q(*L, c.drift_to_s - c.u_Q_window_s, c.drift_to_s);
    r.u_Q_rms_start = a.rms;
    r.u_Q_rms_end = b.rms;
    r.u_Q_amp_start = a.amplitude;
    r.u_Q_amp_end = b.amplitude;
    r.h_seen_start_pct = 100 * G * a.amplitude / kn;
    r.h_seen_end_pct = 100 * G * b.amplitude / kn;
  }
  return r;
}

namespace {

// ---- sample mode ----------------------------------------------------------------------

// The runner on node 0, the emulator behind node 1, the listener on node 2.
struct SampleLoop {
  const AccuracyCase& c;
  bus::MemoryBus mb{3};
  bus::FrameCodec codec;
  emu::Emulator emu;
  Runner run;
  const RotationProfile rot;
  const DeviceParams dev;
  double wall = 0, rate_Hz;
  std::uint64_t periods = 0;
  std::vector<double> truth;  // by period from the release (NaN before)
  PatternAngleTracker tracker;
  double omega_eff = 0;
  Traffic traffic;
  Comparison cmp;
  bool perturbed = false;
  AccuracyResult result;

  SampleLoop(const AccuracySetup& s, const AccuracyCase& cs)
      : c(cs), codec(s.emu.bus), emu(s.emu), run(s.runner, codec, mb.node(0)), rot(s.emu.model.rotation),
        dev(s.emu.model.device), rate_Hz(s.emu.emulator.control_rate_Hz) {
    traffic.timing = bus::timing_of(s.emu.bus);
    truth.reserve(static_cast<std::size_t>(rate_Hz * (c.operate_s + 0.2)));
    emu.start(wall);
  }
  double t_dev() const { return emu.device_time_s(); }
  // The plant's pattern angle now: the orbit of the state with the inertial velocity at
  // the trimmed device's mean frequency (as the board's truth), unwrapped.
  double truth_now() {
    State w = emu.state();
    const double W = rot.rate(t_dev());
    w[2] -= W * w[1];
    w[3] += W * w[0];
    return tracker.update(orbit(w, omega_eff).phi_rad);
  }
  void note_period() {
    periods = emu.periods();
    if (cmp.t0 < 0) {
      const double t0 = run.results().operate_start_device_s;
      if (!(t0 >= 0)) return;
      // The release is this period's: the pattern starts along x and phi counts from 0.
      omega_eff = std::sqrt(stiffness_at_dc(dev, run.results().trim.v) / dev.m_kg);
      tracker.reset(0.0);
      cmp.t0 = t0;
      cmp.ideal0 = rot.ideal_angle(t0);
      truth.assign(periods, kNaN);
      truth.push_back(truth_now());
      cmp.truth0 = kPi * std::round(truth.back() / kPi);
      return;
    }
    while (truth.size() < periods) truth.push_back(kNaN);
    truth.push_back(truth_now());
    if (!perturbed && c.perturb_h_rel != 0 && t_dev() - cmp.t0 >= c.perturb_at_s) {
      perturbed = emu.add_perturbation(c.perturb_h_rel, deg2rad(c.perturb_alpha_deg));
      if (!perturbed) throw std::runtime_error("the perturbation was refused");
    }
  }
  void listen() {
    bus::CanFrame f;
    bus::AngleOutput a;
    while (mb.node(2).receive(f, kNoWait) == bus::IoStatus::Ok) {
      if (cmp.t0 >= 0 && !cmp.ended) traffic.add(f);
      if (codec.kind(f) != bus::FrameKind::Angle || codec.decode(f, a) != bus::CodecStatus::Ok) continue;
      const double t = 1e-9 * static_cast<double>(a.device_time_ns);
      const auto k = static_cast<std::size_t>(std::llround(t * rate_Hz));
      cmp.frame(c, t, a.phi_rad, k < truth.size() ? truth[k] : kNaN, rot.ideal_angle(t), result);
    }
  }
  void step() {
    bus::CanFrame f;
    while (emu.pop_output(wall, f)) mb.node(1).send(f);
    run.cycle(wall);
    if (cmp.t0 < 0) note_period();  // the release is seen at the runner's cycle
    listen();
    while (mb.node(1).receive(f, kNoWait) == bus::IoStatus::Ok) emu.on_frame(f, wall);
    emu.poll(wall);
    if (emu.periods() != periods) note_period();
    wall = std::max(wall + 1e-7, t_dev());
  }
};

}  // namespace

AccuracyResult run_sample_accuracy(const AccuracySetup& s, const AccuracyCase& c) {
  const auto t_start = Clock::now();
  auto L = std::make_unique<SampleLoop>(s, c);
  AccuracyResult& r = L->result;
  r.mode = "sample";
  run_to_end(*L, 2 + c.operate_s, 65536, c.limit_wall_s, t_start);  // calibration: about 0.04 s
  return r;
}

AccuracySetup accuracy_setup(const std::string& cfg_path, const std::vector<std::string>& sets, bool frontend) {
  std::vector<std::string> all = sets;
  all.push_back(std::string("loop.link=") + (frontend ? "frontend" : "sample"));
  all.push_back("loop.mode=lockstep");
  const std::vector<params::Override> ov = params::parse_overrides(all);
  AccuracySetup s;
  s.emu = emu::load_emulator_config(cfg_path, ov);
  s.runner = load_runner_setup(cfg_path, ov).runner;
  s.runner.lockstep = true;
  return s;
}

}  // namespace gyro::hil
