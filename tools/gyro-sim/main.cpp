// gyro-sim: offline studies on the device model.
//   gyro-sim paper [--json FILE] [--plots DIR] [--runs N]   the paper's studies (README)
//   gyro-sim scenario CONFIG [--case a..f] [--json FILE]     one Fig. 11 case on a device
//                                                             from a configuration file
//   gyro-sim lot LOT.toml --out DIR [--jobs N] [--scheduler tcp://HOST:PORT]
//                                                             trim yield over a fabrication spread
//   gyro-sim lot-summary LOT.toml --rows FILE --out DIR       the summary and plots of rows
// A thin main over tools/sim (studies) and the libraries.
#include <CLI/CLI.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "gyro/model/config.hpp"
#include "gyro/identification/spectrum.hpp"
#include "lot_cmd.hpp"
#include "studies.hpp"

using namespace gyro;
using json = nlohmann::json;
namespace fs = std::filesystem;

namespace {

double pct(double v) { return 100.0 * v; }

json id_json(const Identified& id, double kn_norm) {
  return {{"h_rel_pct", pct(id.h_N_per_m / kn_norm)},
          {"alpha_deg", rad2deg(id.alpha_rad)},
          {"kn_N_per_m", id.kn_N_per_m}};
}

void write_csv(const fs::path& p, const std::vector<std::string>& cols,
               const std::vector<const std::vector<double>*>& data) {
  std::ofstream f(p);
  for (std::size_t i = 0; i < cols.size(); ++i) f << (i ? "," : "") << cols[i];
  f << "\n";
  f.precision(10);
  const std::size_t n = data.front()->size();
  for (std::size_t k = 0; k < n; ++k) {
    for (std::size_t i = 0; i < data.size(); ++i) f << (i ? "," : "") << (*data[i])[k];
    f << "\n";
  }
}

void progress(const char* what, int i, int n) {
  std::fprintf(stderr, "\r  %s: %d/%d", what, i, n);
  if (i == n) std::fprintf(stderr, "\n");
  std::fflush(stderr);
}

// Root of the source tree (for the plotting script): next to the binary's build tree or
// given by GYRO_HIL_SOURCE.
fs::path plot_script() {
  if (const char* s = std::getenv("GYRO_HIL_SOURCE")) return fs::path(s) / "tools/plots/paper_plots.py";
  return fs::path(GYRO_HIL_SOURCE_DIR) / "tools/plots/paper_plots.py";
}

// gyro-sim paper's options and what its studies share.
struct PaperOptions {
  std::string json_path, plots_dir;
  int runs = 100;
  std::uint64_t seed = 1;
};
struct PaperContext {
  sim::PaperSetup ps;
  DeviceParams dev;
  double m = 0, kn = 0;
  sim::RecordSpec rs;
  Record rec;       // the identification record (noise-free)
  Identified idp;   // the paper's identification of it
  json out;
};

// 1. Identification on the paper's setup.
void study_identification(PaperContext& cx) {
  const auto& ps = cx.ps;
  const double m = cx.m, kn = cx.kn;
  json& out = cx.out;
  cx.rec = sim::simulate_record(cx.dev, cx.rs);
  const Record& rec = cx.rec;
  const Identified idp = identify_paper(rec, m);
  cx.idp = idp;
  const Identified id2 = identify_two_peak(rec, m);
  const Identified idq = identify_precise(rec, m, kn);
  std::printf("1. Identification (10 ms at 1 MHz, x0 = 0.1 um, h/kn = 10 %%, alpha = 10 deg, no damping)\n");
  std::printf("   %-34s %12s %12s %14s\n", "method", "h/kn (%)", "alpha (deg)", "kn (N/m)");
  std::printf("   %-34s %12.4f %12.4f %14.6f\n", "truth", pct(ps.h_rel), ps.alpha_deg, kn);
  std::printf("   %-34s %12.4f %12.4f %14.6f\n", "paper (PCA + largest FFT bin)", pct(idp.h_N_per_m / kn),
              rad2deg(idp.alpha_rad), idp.kn_N_per_m);
  std::printf("   %-34s %12.4f %12.4f %14.6f\n", "paper two-peak (eqs. 22-23)", pct(id2.h_N_per_m / kn),
              rad2deg(id2.alpha_rad), id2.kn_N_per_m);
  std::printf("   %-34s %12.6f %12.6f %14.8f\n", "precise (ML output-error fit)", pct(idq.h_rel()),
              rad2deg(idq.alpha_rad), idq.kn_N_per_m);
  std::printf("   paper reports 10.23 %% and 10.16 deg.  Paper mode divides h by the known kn (as the\n"
              "   paper evidently did; h_calc/kn_calc = %.4f %%); its errors are the 100 Hz FFT bin (1/T)\n"
              "   and the finite-record PCA bias.\n\n", pct(idp.h_rel()));
  out["identification"]["paper"] = id_json(idp, kn);
  out["identification"]["paper"]["h_over_kn_calc_pct"] = pct(idp.h_rel());
  out["identification"]["two_peak"] = id_json(id2, kn);
  out["identification"]["precise"] = {{"h_rel_pct", pct(idq.h_rel())},
                                      {"alpha_deg", rad2deg(idq.alpha_rad)},
                                      {"kn_N_per_m", idq.kn_N_per_m},
                                      {"iterations", idq.iterations}};

}

// 2. Noise study: the precise estimator against the Cramer-Rao bound.
void study_noise(PaperContext& cx, const PaperOptions& po) {
  const auto& ps = cx.ps;
  const auto& dev = cx.dev;
  const auto& rs = cx.rs;
  const auto& rec = cx.rec;
  const double m = cx.m, kn = cx.kn;
  const int runs = po.runs;
  const std::uint64_t seed = po.seed;
  json& out = cx.out;
  const double noise = 1e-9;
  double se_h = 0, se_a = 0;
  for (int i = 0; i < runs; ++i) {
    Record r = rec;
    sim::add_white_noise(r, noise, seed + static_cast<std::uint64_t>(i));
    const Identified id = identify_precise(r, m, kn);
    se_h += std::pow(id.h_rel() - ps.h_rel, 2);
    se_a += std::pow(id.alpha_rad - deg2rad(ps.alpha_deg), 2);
    progress("noise study", i + 1, runs);
  }
  const double rms_h = std::sqrt(se_h / runs), rms_a = std::sqrt(se_a / runs);
  const Crlb cb = crlb({m, kn, dev.h_N_per_m, dev.alpha_rad, kInf, rs.u0, rs.fs_Hz, rec.size(), noise, true});
  std::printf("2. Noise study: precise estimator, %d records with 1 nm rms white noise on x and y\n", runs);
  std::printf("   %-12s %16s %16s %10s\n", "", "rms error", "CRLB", "ratio");
  std::printf("   %-12s %14.6f %% %14.6f %% %10.3f\n", "h/kn", pct(rms_h), pct(cb.h_rel), rms_h / cb.h_rel);
  std::printf("   %-12s %12.6f deg %12.6f deg %10.3f\n\n", "alpha", rad2deg(rms_a), rad2deg(cb.alpha_rad),
              rms_a / cb.alpha_rad);
  out["identification"]["noise_study"] = {{"noise_m", noise},
                                          {"runs", runs},
                                          {"rms_error_h_rel_pct", pct(rms_h)},
                                          {"crlb_h_rel_pct", pct(cb.h_rel)},
                                          {"rms_error_alpha_deg", rad2deg(rms_a)},
                                          {"crlb_alpha_deg", rad2deg(cb.alpha_rad)}};

}

// 3. Low Q: Q = 50 with and without the energy-compensating controller.
void study_low_q(PaperContext& cx, const PaperOptions& po) {
  const auto& ps = cx.ps;
  const auto& dev = cx.dev;
  const auto& rs = cx.rs;
  const double m = cx.m, kn = cx.kn;
  const int runs = po.runs;
  const std::uint64_t seed = po.seed;
  const double noise = 1e-9;
  json& out = cx.out;
  {
    DeviceParams lq = dev;
    lq.set_Q(50);
    EnergyController ec{dev.omega_n(), EnergyController::energy_for_amplitude(dev.omega_n(), 0.1e-6),
                        20.0 * dev.omega_n() / 50.0};
    sim::RecordSpec with = rs, without = rs;
    with.energy = &ec;
    const Record r_with = sim::simulate_record(lq, with), r_without = sim::simulate_record(lq, without);
    const int nlq = std::max(10, runs / 5);
    struct Acc { double h = 0, a = 0; } pw, pwo, qw, qwo;
    auto acc = [&](Acc& A, const Identified& id) {
      A.h += std::pow(id.h_N_per_m / kn - ps.h_rel, 2);
      A.a += std::pow(id.alpha_rad - deg2rad(ps.alpha_deg), 2);
    };
    for (int i = 0; i < nlq; ++i) {
      Record a = r_with, b = r_without;
      sim::add_white_noise(a, noise, seed + 1000 + i);
      sim::add_white_noise(b, noise, seed + 2000 + i);
      acc(pw, identify_paper(a, m));
      acc(pwo, identify_paper(b, m));
      const Identified qa = identify_precise(a, m, kn), qb = identify_precise(b, m, kn);
      qw.h += std::pow(qa.h_rel() - ps.h_rel, 2);
      qw.a += std::pow(qa.alpha_rad - deg2rad(ps.alpha_deg), 2);
      qwo.h += std::pow(qb.h_rel() - ps.h_rel, 2);
      qwo.a += std::pow(qb.alpha_rad - deg2rad(ps.alpha_deg), 2);
      progress("Q = 50 study", i + 1, nlq);
    }
    auto rms = [&](double s) { return std::sqrt(s / nlq); };
    std::printf("3. Q = 50 device (10 ms, 1 nm noise, %d records): rms identification error\n", nlq);
    std::printf("   %-40s %14s %14s\n", "", "h/kn (%)", "alpha (deg)");
    std::printf("   %-40s %14.5f %14.5f\n", "precise, energy controller on", pct(rms(qw.h)), rad2deg(rms(qw.a)));
    std::printf("   %-40s %14.5f %14.5f\n", "precise, controller off (ring-down)", pct(rms(qwo.h)), rad2deg(rms(qwo.a)));
    std::printf("   %-40s %14.5f %14.5f\n", "paper, energy controller on", pct(rms(pw.h)), rad2deg(rms(pw.a)));
    std::printf("   %-40s %14.5f %14.5f\n\n", "paper, controller off (ring-down)", pct(rms(pwo.h)), rad2deg(rms(pwo.a)));
    out["identification"]["low_q"] = {
        {"Q", 50}, {"runs", nlq}, {"noise_m", noise},
        {"precise_with_controller", {{"rms_error_h_rel_pct", pct(rms(qw.h))}, {"rms_error_alpha_deg", rad2deg(rms(qw.a))}}},
        {"precise_without_controller", {{"rms_error_h_rel_pct", pct(rms(qwo.h))}, {"rms_error_alpha_deg", rad2deg(rms(qwo.a))}}},
        {"paper_with_controller", {{"rms_error_h_rel_pct", pct(rms(pw.h))}, {"rms_error_alpha_deg", rad2deg(rms(pw.a))}}},
        {"paper_without_controller", {{"rms_error_h_rel_pct", pct(rms(pwo.h))}, {"rms_error_alpha_deg", rad2deg(rms(pwo.a))}}}};
  }

}

// 4. Trim, verified by identifying the trimmed device with the full nonlinear electrodes.
TrimSolution study_trim(PaperContext& cx) {
  const auto& dev = cx.dev;
  const auto& rs = cx.rs;
  const double m = cx.m, kn = cx.kn;
  json& out = cx.out;
  const TrimSolution trim = solve_optimal_trim(dev);
  // Verify: identify the trimmed device with the full nonlinear electrodes on.  The trim
  // is exact for the linearised stiffness; what remains is the electrodes' cubic
  // stiffness (anisotropic, growing as amplitude^2), so the check uses a small deflection.
  std::printf("4. Trim for (10 %%, 10 deg): optimal bias maximising trace(K)\n");
  std::printf("   V_DC = %.4f V, v_xx = %.4f V, v_yy = %.4f V, v_q = %.4f V\n", trim.v.V_DC, trim.v.v_xx,
              trim.v.v_yy, trim.v.v_q);
  std::printf("   k_tuned = %.6f N/m (kn = %.3f; the bias softens it), tuned f = %.1f Hz\n",
              trim.k_tuned_N_per_m, kn, std::sqrt(trim.k_tuned_N_per_m / m) / (2 * kPi));
  std::printf("   identification (precise) on the trimmed device, full nonlinear electrodes:\n");
  std::printf("   %-16s %16s\n", "x0 (um)", "residual h/k (%)");
  double residual = 0, residual_operating = 0;
  json by_amplitude = json::array();
  for (double x0 : {0.1e-6, 0.05e-6, 0.02e-6, 0.01e-6}) {
    sim::RecordSpec vs = rs;
    vs.electrostatics = true;
    vs.bias = trim.v;
    vs.u0 = State(x0, 0, 0, 0);
    const Identified idv = identify_precise(sim::simulate_record(dev, vs), m, trim.k_tuned_N_per_m);
    std::printf("   %-16.3f %16.5f\n", x0 * 1e6, pct(idv.h_rel()));
    residual = idv.h_rel();  // the last, smallest deflection is the verification record
    if (x0 == cx.rs.u0[0]) residual_operating = idv.h_rel();  // the identification record's amplitude
    by_amplitude.push_back({{"x0_m", x0}, {"residual_h_rel_pct", pct(idv.h_rel())}});
  }
  std::printf("   (verification record: x0 = 0.01 um; the residual falls as x0^2)\n\n");
  out["trim"] = {{"vdc_opt_V", trim.v.V_DC},  {"v_xx_V", trim.v.v_xx}, {"v_yy_V", trim.v.v_yy},
                 {"v_q_V", trim.v.v_q},       {"k_tuned_N_per_m", trim.k_tuned_N_per_m},
                 {"residual_h_rel_pct", pct(std::abs(residual))},
                 {"residual_record_x0_m", 0.01e-6},
                 // At the operating amplitude the electrodes' cubic terms leave the most.
                 {"residual_operating_h_rel_pct", pct(std::abs(residual_operating))},
                 {"residual_operating_x0_m", cx.rs.u0[0]},
                 {"residual_by_amplitude", by_amplitude}};

  return trim;
}

// 5. Fig. 11: the six cases.
std::vector<sim::ScenarioResult> study_fig11(PaperContext& cx, const TrimSolution& trim) {
  const auto& ps = cx.ps;
  json& out = cx.out;
  std::printf("5. Fig. 11: precession at 10 ms, Omega = %.0f rad/s constant, V_DC = %.3f V in every case\n",
              ps.rate_rad_per_s, trim.v.V_DC);
  std::printf("   (in-run perturbation h2/kn = 1 %% at %.0f deg; feedback: ellipticity decay %.0f /s)\n",
              ps.perturb_alpha_deg, ps.feedback_rate_per_s);
  std::printf("   %-4s %-40s %12s %12s %10s\n", "case", "", "phi (deg)", "ideal (deg)", "error");
  std::vector<sim::ScenarioResult> results;
  for (auto c : {sim::Case::a, sim::Case::b, sim::Case::c, sim::Case::d, sim::Case::e, sim::Case::f}) {
    const auto r = sim::run_scenario(sim::fig11_case(c, ps, trim));
    const double err = (r.phi_end_rad - r.ideal_end_rad) / r.ideal_end_rad;
    std::printf("   (%s)  %-40s %12.3f %12.3f %9.2f%%\n", sim::case_name(c), sim::case_title(c),
                rad2deg(r.phi_end_rad), rad2deg(r.ideal_end_rad), pct(err));
    out["scenarios"][sim::case_name(c)] = {{"phi_end_deg", rad2deg(r.phi_end_rad)},
                                           {"ideal_deg", rad2deg(r.ideal_end_rad)},
                                           {"error_pct", pct(err)}};
    results.push_back(r);
  }
  out["scenarios_setup"] = {{"rate_rad_per_s", ps.rate_rad_per_s}, {"perturb_h_rel_pct", pct(ps.perturb_h_rel)},
                            {"perturb_alpha_deg", ps.perturb_alpha_deg},
                            {"feedback_decay_rate_per_s", ps.feedback_rate_per_s}};

  return results;
}

// The CSV data behind the plots, and the plots.
void write_plots(const PaperContext& cx, const std::vector<sim::ScenarioResult>& results, const std::string& plots_dir) {
  const Record& rec = cx.rec;
  const Identified& idp = cx.idp;
  const json& out = cx.out;
  {
    fs::create_directories(plots_dir);
    const fs::path d(plots_dir);
    std::vector<double> t(rec.size());
    for (std::size_t k = 0; k < t.size(); ++k) t[k] = static_cast<double>(k) / rec.fs_Hz;
    write_csv(d / "record.csv", {"t_s", "x_m", "y_m"}, {&t, &rec.x_m, &rec.y_m});
    const double c = std::cos(idp.alpha_rad), s = std::sin(idp.alpha_rad);
    std::vector<double> q1(rec.size()), q2(rec.size());
    for (std::size_t k = 0; k < rec.size(); ++k) {
      q1[k] = c * rec.x_m[k] + s * rec.y_m[k];
      q2[k] = -s * rec.x_m[k] + c * rec.y_m[k];
    }
    const Spectrum sx = amplitude_spectrum(rec.x_m, rec.fs_Hz), s1 = amplitude_spectrum(q1, rec.fs_Hz),
                   s2 = amplitude_spectrum(q2, rec.fs_Hz);
    write_csv(d / "spectra.csv", {"f_Hz", "X", "Q1", "Q2"}, {&sx.f_Hz, &sx.magnitude, &s1.magnitude, &s2.magnitude});
    for (std::size_t i = 0; i < results.size(); ++i) {
      const auto& tr = results[i].trace;
      write_csv(d / ("fig11_" + std::string(sim::case_name(static_cast<sim::Case>(i))) + ".csv"),
                {"t_s", "x_m", "y_m", "phi_rad", "ideal_rad", "b_m"},
                {&tr.t_s, &tr.x_m, &tr.y_m, &tr.phi_rad, &tr.ideal_rad, &tr.b_m});
    }
    std::ofstream(d / "report.json") << out.dump(2) << "\n";
    const std::string cmd = "/usr/bin/python3 '" + plot_script().string() + "' '" + d.string() + "'";
    if (std::system(cmd.c_str()) != 0)
      std::fprintf(stderr, "warning: plotting failed (%s); the CSV data is in %s\n", cmd.c_str(), d.c_str());
    else
      std::printf("\nplots: %s/fig8_lissajous_spectra.png, %s/fig11_cases.png\n", d.c_str(), d.c_str());
  }
}

int cmd_paper(const PaperOptions& po) {
  const auto t_start = std::chrono::steady_clock::now();
  PaperContext cx;
  cx.dev = paper_device(cx.ps.h_rel, cx.ps.alpha_deg);
  cx.m = cx.dev.m_kg;
  cx.kn = cx.dev.kn_N_per_m;
  const auto& dev = cx.dev;
  cx.out["natural_frequency_hz"] = dev.natural_frequency_Hz();
  std::printf("gyro-sim paper: Painter & Shkel 2003 on the device model\n");
  std::printf("device: m = %.3g kg, kn = %.3g N/m, f_n = %.1f Hz, electrodes g = %.0f um, d = %.0f um, "
              "t = %.0f um, N = %.0f\n\n",
              cx.m, cx.kn, dev.natural_frequency_Hz(), dev.el.g_m * 1e6, dev.el.d_m * 1e6, dev.el.t_m * 1e6, dev.el.N);
  study_identification(cx);
  study_noise(cx, po);
  study_low_q(cx, po);
  const TrimSolution trim = study_trim(cx);
  const auto results = study_fig11(cx, trim);
  if (!po.plots_dir.empty()) write_plots(cx, results, po.plots_dir);
  if (!po.json_path.empty()) {
    std::ofstream f(po.json_path);
    if (!f) {
      std::fprintf(stderr, "error: cannot write %s\n", po.json_path.c_str());
      return 1;
    }
    f << cx.out.dump(2) << "\n";
  }
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  std::printf("\n(done in %.1f s)\n", secs);
  return 0;
}

int cmd_scenario(const std::string& cfg_path, const std::vector<std::string>& sets, const std::string& case_s,
                 const std::string& json_path) {
  // The one configuration file serves every program: the tables of the others are theirs.
  const ModelConfig cfg = load_model_config(cfg_path, {"bus", "loop", "frontend", "emulator", "runner", "demo", "analyze"},
                                            params::parse_overrides(sets));
  sim::PaperSetup ps;
  ps.h_rel = cfg.device.h_N_per_m / cfg.device.kn_N_per_m;
  ps.alpha_deg = rad2deg(cfg.device.alpha_rad);
  if (case_s.size() != 1 || case_s[0] < 'a' || case_s[0] > 'f')
    throw std::invalid_argument("--case must be one of a..f");
  const auto c = static_cast<sim::Case>(case_s[0] - 'a');
  DeviceParams mech = cfg.device;
  mech.perturb_h_N_per_m = 0;
  const TrimSolution trim = solve_optimal_trim(mech);
  sim::ScenarioSpec s = sim::fig11_case(c, ps, trim);
  s.device = cfg.device;  // the configuration's device, perturbation and damping included
  if (c == sim::Case::a) {
    s.device.h_N_per_m = 0;
  }
  if (!cfg.rotation.terms().empty()) s.rotation = cfg.rotation;
  const auto r = sim::run_scenario(s);
  std::printf("case (%s) %s: phi(10 ms) = %.3f deg, ideal %.3f deg, status %s\n", case_s.c_str(),
              sim::case_title(c), rad2deg(r.phi_end_rad), rad2deg(r.ideal_end_rad), to_string(r.status));
  if (!json_path.empty())
    std::ofstream(json_path) << json{{"case", case_s},
                                     {"phi_end_deg", rad2deg(r.phi_end_rad)},
                                     {"ideal_deg", rad2deg(r.ideal_end_rad)},
                                     {"status", to_string(r.status)}}.dump(2)
                             << "\n";
  return r.status == StepStatus::Ok ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gyro-sim: offline studies of Painter & Shkel 2003 on the gyro-hil device model"};
  app.require_subcommand(1);
  std::string json_path, cfg_path, case_s = "f";
  PaperOptions po;
  auto* paper = app.add_subcommand("paper", "run the paper's studies and print the report");
  paper->add_option("--json", po.json_path, "write the report as JSON");
  paper->add_option("--plots", po.plots_dir, "write CSV data and PNG plots into this folder");
  paper->add_option("--runs", po.runs, "noisy records in the noise study")->check(CLI::Range(2, 100000));
  paper->add_option("--seed", po.seed, "noise seed");
  auto* scen = app.add_subcommand("scenario", "run one Fig. 11 case on a configured device");
  std::vector<std::string> sets;
  bool print_config = false, markdown = false;
  scen->add_option("config", cfg_path, "TOML configuration ([device], [electrodes], [rotation])");
  scen->add_option("--set", sets, "table.key=value: override one configuration key (repeatable)");
  scen->add_flag("--print-config", print_config, "print every key of [device], [electrodes], [rotation] and exit");
  scen->add_flag("--markdown", markdown, "with --print-config: as a markdown table");
  scen->add_option("--case", case_s, "a..f (default f: dual stage)");
  scen->add_option("--json", json_path, "write the result as JSON");
  LotOptions lo;
  auto* lot = app.add_subcommand("lot", "trim yield of a lot: each device drawn, identified, trimmed, verified, operated");
  lot->add_option("lot", lo.lot_path, "lot file (TOML: [lot], [spec], one table per distributed parameter)");
  lot->add_option("--out", lo.out_dir, "write devices.csv, summary.json and lot_*.png here");
  lot->add_option("--set", lo.sets, "table.key=value: override one key of the lot file (repeatable)");
  lot->add_option("--jobs", lo.jobs, "threads (default: every core)")->check(CLI::Range(1, 1024));
  lot->add_option("--first", lo.first, "with --rows-only: the first device")->check(CLI::NonNegativeNumber);
  lot->add_option("--count", lo.count, "with --rows-only: how many devices")->check(CLI::PositiveNumber);
  lot->add_flag("--rows-only", lo.rows_only, "write devices.csv only (a part of the lot, for a cluster's task)");
  lot->add_option("--device", lo.device, "run one device alone and print its row")->check(CLI::NonNegativeNumber);
  lot->add_option("--scheduler", lo.scheduler, "run on the Dask cluster of this scheduler (tcp://HOST:PORT)");
  lot->add_option("--batch", lo.batch, "with --scheduler: devices per task")->check(CLI::Range(1, 1000000));
  lot->add_flag("--quiet", lo.quiet, "no progress");
  lot->add_flag("--print-config", lo.print_config, "print every key of a lot file with its default, unit, range and meaning");
  auto* lots = app.add_subcommand("lot-summary", "the summary and plots of a lot's rows (as gyro-sim lot writes them)");
  lots->add_option("lot", lo.lot_path, "lot file");
  lots->add_option("--rows", lo.rows_path, "devices.csv of the lot");
  lots->add_option("--set", lo.sets, "table.key=value: the overrides the lot ran with");
  lots->add_option("--out", lo.out_dir, "write summary.json and lot_*.png here");
  lots->add_flag("--quiet", lo.quiet, "no progress");
  CLI11_PARSE(app, argc, argv);
  try {
    if (*lot) return cmd_lot(lo);
    if (*lots) return cmd_lot_summary(lo);
    if (*paper) return cmd_paper(po);
    if (*scen && print_config) {
      if (markdown) params::print_markdown(std::cout, model_tables());
      else params::print_toml(std::cout, model_tables(), "gyro-sim scenario configuration (gyro-sim scenario --print-config)");
      return 0;
    }
    if (*scen && cfg_path.empty()) throw std::invalid_argument("scenario: a configuration file is required");
    if (*scen) return cmd_scenario(cfg_path, sets, case_s, json_path);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gyro-sim: error: %s\n", e.what());
    return 2;
  }
  return 0;
}
