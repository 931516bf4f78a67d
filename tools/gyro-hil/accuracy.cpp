// gyro-hil accuracy: the same device and rotation in front-end mode and in sample mode,
// calibrate -> trim -> operate in lockstep in process (accuracy_runs.hpp), then OPERATE
// under the realistic profile (1000 deg/s + 200 deg/s at 10 Hz) with the paper's further
// 1 % at 30 deg half way through; and front-end mode under a slow drift of h, with and
// without the re-trim.  A table on stdout, the figures as JSON, and the checks:
//   front end: |phi - (-int Omega dt)| at the end <= max_angle_err_pct of the angle, and
//              max |phi - truth| after 10 ms <= max_truth_err_deg;
//   sample:    the same max |phi - truth| check, counted only with --strict-sample;
//   drift:     the loop's effort at the end of the drift, with the re-trim, <= 
//              max_drift_ratio of the one without.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "accuracy_runs.hpp"
#include "commands.hpp"
#include "procs.hpp"

namespace gyro::hil {

using json = nlohmann::json;
namespace fs = std::filesystem;

namespace {

AccuracySetup setup(const AccuracyOptions& o, bool frontend, const std::vector<std::string>& more = {}) {
  std::vector<std::string> sets = o.sets;
  sets.insert(sets.end(), more.begin(), more.end());
  AccuracySetup s = accuracy_setup(o.cfg_path, sets, frontend);
  if (o.profile == "realistic") s.emu.model.rotation = RotationProfile::realistic();
  return s;
}

json to_json(const AccuracyResult& r) {
  return {{"mode", r.mode}, {"states", r.states}, {"fault", r.fault}, {"fault_reason", r.fault_reason},
          {"operated", r.operated}, {"identified", {{"h_rel_pct", r.h_rel_pct}, {"alpha_deg", r.alpha_deg}}},
          {"operate_start_device_s", r.operate_start_s}, {"end_device_s", r.end_s}, {"frames", r.frames},
          {"ideal_deg", r.ideal_deg}, {"phi_deg", r.phi_deg}, {"angle_err_deg", r.angle_err_deg},
          {"angle_err_pct", r.angle_err_pct}, {"truth_minus_ideal_deg", r.truth_err_deg},
          {"max_truth_err_deg", r.max_err_deg}, {"max_truth_err_at_s", r.max_err_at_s},
          {"frames_per_s", r.frames_per_s}, {"bus_load", r.bus_load}, {"retrims", r.retrims},
          {"u_Q_rms_start_V_per_m", r.u_Q_rms_start}, {"u_Q_rms_end_V_per_m", r.u_Q_rms_end},
          {"u_Q_2theta_start_V_per_m", r.u_Q_amp_start}, {"u_Q_2theta_end_V_per_m", r.u_Q_amp_end},
          {"h_seen_start_pct", r.h_seen_start_pct}, {"h_seen_end_pct", r.h_seen_end_pct}, {"wall_s", r.wall_s},
          {"series", {{"t_s", r.series_t_s}, {"phi_minus_truth_deg", r.series_phi_err_deg},
                      {"truth_minus_ideal_deg", r.series_drag_deg}}}};
}

void print_modes(const AccuracyOptions& o, const AccuracyResult& fe, const AccuracyResult* sm) {
  std::printf("accuracy: %s, %g s of OPERATE, %g %% at %g deg added at %g s\n",
              o.profile == "realistic" ? "1000 deg/s + 200 deg/s at 10 Hz" : "the file's [rotation]", o.operate_s,
              100 * o.perturb_h_rel, o.perturb_alpha_deg, o.perturb_at_s);
  std::printf("%-34s %16s %16s\n", "", "front end", sm ? "sample" : "");
  auto row = [&](const char* name, auto f) {
    std::printf("%-34s %16s %16s\n", name, f(fe).c_str(), sm ? f(*sm).c_str() : "");
  };
  auto num = [](double v, const char* fmt) {
    char b[64];
    std::snprintf(b, sizeof b, fmt, v);
    return std::string(b);
  };
  row("final state", [](const AccuracyResult& r) { return r.states.empty() ? std::string("?") : r.states.back(); });
  row("fault", [](const AccuracyResult& r) { return r.fault_reason.empty() ? r.fault : r.fault_reason; });
  row("identified h/kn (%)", [&](const AccuracyResult& r) { return num(r.h_rel_pct, "%.4f"); });
  row("identified alpha (deg)", [&](const AccuracyResult& r) { return num(r.alpha_deg, "%.4f"); });
  row("-int Omega dt at the end (deg)", [&](const AccuracyResult& r) { return num(r.ideal_deg, "%.3f"); });
  row("angle error at the end (deg)", [&](const AccuracyResult& r) { return num(r.angle_err_deg, "%+.4f"); });
  row("angle error at the end (%)", [&](const AccuracyResult& r) { return num(r.angle_err_pct, "%.4f"); });
  row("max |phi - truth| after 10 ms", [&](const AccuracyResult& r) { return num(r.max_err_deg, "%.4f deg"); });
  row("  at (s from the reference)", [&](const AccuracyResult& r) { return num(r.max_err_at_s, "%.4f"); });
  row("angle frames compared", [&](const AccuracyResult& r) { return num(static_cast<double>(r.frames), "%.0f"); });
  row("frames/s on the bus (OPERATE)", [&](const AccuracyResult& r) { return num(r.frames_per_s, "%.0f"); });
  row("bus load at [bus]'s bit rates", [&](const AccuracyResult& r) { return num(100 * r.bus_load, "%.1f %%"); });
  row("wall time (s)", [&](const AccuracyResult& r) { return num(r.wall_s, "%.1f"); });
}

void print_drift(const AccuracyOptions& o, const AccuracyResult& on, const AccuracyResult& off) {
  std::printf("\ndrift (front end): h/kn grows by %g %% over %g s at %g deg, from %g s\n",
              100 * o.drift_h_rel_per_s * o.drift_s, o.drift_s, o.perturb_alpha_deg, o.drift_from_s);
  std::printf("%-34s %16s %16s\n", "", "re-trim", "no re-trim");
  auto row = [&](const char* name, double a, double b, const char* fmt) {
    char x[64], y[64];
    std::snprintf(x, sizeof x, fmt, a);
    std::snprintf(y, sizeof y, fmt, b);
    std::printf("%-34s %16s %16s\n", name, x, y);
  };
  row("rms u_Q, drift's first 0.5 s (V/m)", on.u_Q_rms_start, off.u_Q_rms_start, "%.0f");
  row("rms u_Q, drift's last 0.5 s (V/m)", on.u_Q_rms_end, off.u_Q_rms_end, "%.0f");
  row("its 2theta part, start (V/m)", on.u_Q_amp_start, off.u_Q_amp_start, "%.0f");
  row("its 2theta part, end (V/m)", on.u_Q_amp_end, off.u_Q_amp_end, "%.0f");
  row("  the mismatch it balances, start", on.h_seen_start_pct, off.h_seen_start_pct, "%.4f %%");
  row("  the mismatch it balances, end", on.h_seen_end_pct, off.h_seen_end_pct, "%.4f %%");
  row("re-trims", static_cast<double>(on.retrims), static_cast<double>(off.retrims), "%.0f");
  row("angle error at the end (%)", on.angle_err_pct, off.angle_err_pct, "%.4f");
  row("max |phi - truth| (deg)", on.max_err_deg, off.max_err_deg, "%.4f");
  row("wall time (s)", on.wall_s, off.wall_s, "%.1f");
}

struct Checks {
  json list = json::array();
  bool ok = true;
  void add(const std::string& what, bool pass, bool counted = true) {
    list.push_back({{"check", what}, {"pass", pass}, {"counted", counted}});
    if (counted) ok = ok && pass;
    std::printf("  %-4s %s%s\n", pass ? "ok" : "FAIL", what.c_str(), counted ? "" : " (reported, not counted)");
  }
};

// f takes two doubles, or one and then nothing (the second is ignored: printf's rule).
std::string fmt(const char* f, double a, double b) {
  char s[160];
  std::snprintf(s, sizeof s, f, a, b);
  return s;
}

AccuracyCase operate_case(const AccuracyOptions& o) {
  AccuracyCase c;
  c.operate_s = o.operate_s;
  c.perturb_h_rel = o.perturb_h_rel;
  c.perturb_alpha_deg = o.perturb_alpha_deg;
  c.perturb_at_s = o.perturb_at_s;
  c.frames_csv = o.frames_csv;
  return c;
}

AccuracyCase drift_case(const AccuracyOptions& o) {
  AccuracyCase c;
  c.perturb_h_rel = 0;
  c.drift_h_rel_per_s = o.drift_h_rel_per_s;
  c.drift_alpha_deg = o.perturb_alpha_deg;
  c.drift_from_s = o.drift_from_s;
  c.drift_to_s = o.drift_from_s + o.drift_s;
  c.operate_s = c.drift_to_s;
  return c;
}

}  // namespace

// Exit 0 when every counted check holds, 1 otherwise, 2 on bad input (main).
int cmd_accuracy(const AccuracyOptions& o) {
  load_hil_config(o.cfg_path, o.sets);  // a bad file or --set fails here, before any run
  json report;
  report["profile"] = o.profile;
  const AccuracyResult fe = run_frontend_accuracy(setup(o, true), operate_case(o));
  report["frontend"] = to_json(fe);
  AccuracyResult sm;
  if (!o.skip_sample) report["sample"] = to_json(sm = run_sample_accuracy(setup(o, false), operate_case(o)));
  print_modes(o, fe, o.skip_sample ? nullptr : &sm);
  AccuracyResult on, off;
  if (o.drift_s > 0) {
    on = run_frontend_accuracy(setup(o, true), drift_case(o));
    off = run_frontend_accuracy(setup(o, true, {"runner.retrim=false"}), drift_case(o));
    report["drift"] = {{"h_rel_per_s", o.drift_h_rel_per_s}, {"seconds", o.drift_s}, {"retrim", to_json(on)},
                       {"no_retrim", to_json(off)}};
    print_drift(o, on, off);
  }
  std::printf("\nchecks:\n");
  Checks ch;
  ch.add("front end: operated to the end in OPERATE", fe.operated);
  ch.add(fmt("front end: angle error at the end %.4f %% <= %g %%", fe.angle_err_pct, o.max_angle_err_pct),
         fe.operated && fe.angle_err_pct <= o.max_angle_err_pct);
  ch.add(fmt("front end: max |phi - truth| %.4f deg <= %g deg", fe.max_err_deg, o.max_truth_err_deg),
         fe.operated && fe.frames > 0 && fe.max_err_deg <= o.max_truth_err_deg);
  if (!o.skip_sample) {
    ch.add("sample: operated to the end in OPERATE", sm.operated);
    ch.add(fmt("sample: max |phi - truth| %.4f deg <= %g deg", sm.max_err_deg, o.max_truth_err_deg),
           sm.operated && sm.frames > 0 && sm.max_err_deg <= o.max_truth_err_deg, o.strict_sample);
  }
  if (o.drift_s > 0) {
    ch.add("drift: both runs operated to the end", on.operated && off.operated);
    ch.add(fmt("drift: u_Q's 2theta part at the end with the re-trim %.0f V/m <= %g x", on.u_Q_amp_end,
               o.max_drift_ratio) + fmt(" the one without (%.0f V/m)", off.u_Q_amp_end, 0.0),
           on.operated && off.operated && on.u_Q_amp_end <= o.max_drift_ratio * off.u_Q_amp_end);
  }
  report["checks"] = ch.list;
  report["pass"] = ch.ok;
  fs::create_directories(o.out_dir);
  std::ofstream(fs::path(o.out_dir) / "accuracy.json") << report.dump(2) << "\n";
  if (!o.json_path.empty()) std::ofstream(o.json_path) << report.dump(2) << "\n";
  std::printf("accuracy: %s\n", ch.ok ? "PASS" : "FAIL");
  return ch.ok ? 0 : 1;
}

}  // namespace gyro::hil
