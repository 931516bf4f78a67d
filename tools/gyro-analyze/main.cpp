// gyro-analyze: what the device model gets wrong, given measured data.
//   gyro-analyze discrepancy FILE [--config TOML] [--json OUT] [--plots DIR]
//                [--train-fraction F] [--quiet]
// FILE is a CSV record (t,x,y[,omega][,vx1..vy4]) or a candump -L log of the project's
// bus (recognised by its "(sec.usec) iface frame" lines).  The nominal device (m, kn,
// electrodes; the bus layout and rotation for logs) comes from the configuration file the
// runner and emulator use (default: the paper's device), overridden by the CSV's metadata.
// A thin main over calibration/ (gyro/discrepancy.hpp) and the bus-log reader beside it.
#include <CLI/CLI.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "bus_record.hpp"
#include "gyro/model/config.hpp"
#include "gyro/discrepancy/discrepancy.hpp"
#include "gyro/emulator/emulator.hpp"

using namespace gyro;
using json = nlohmann::json;
namespace fs = std::filesystem;

namespace {

fs::path plot_script() {
  if (const char* s = std::getenv("GYRO_HIL_SOURCE")) return fs::path(s) / "tools/plots/discrepancy_plots.py";
  return fs::path(GYRO_HIL_SOURCE_DIR) / "tools/plots/discrepancy_plots.py";
}

// JSON has no infinity: an undamped axis is null.
json num(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

// The extensions' own parameters of p (values or their sigmas), as the JSON names them.
json extension_json(const ModelParams& p, ExtensionSet ext) {
  json j = json::object();
  if (ext.has(Extension::Anisodamping)) j["theta_tau_deg"] = rad2deg(p.theta_tau_rad);
  if (ext.has(Extension::CubicStiffness)) j["k3_N_per_m3"] = p.k3_N_per_m3;
  if (ext.has(Extension::StiffnessDrift)) j["dkn_per_s"] = p.dkn_per_s;
  if (ext.has(Extension::NonlinearDamping)) j["mu_per_m2"] = p.mu_per_m2;
  if (ext.has(Extension::ReadoutOffset)) {
    j["offset_x_m"] = p.offset_x_m;
    j["offset_y_m"] = p.offset_y_m;
  }
  if (ext.has(Extension::PickoffMismatch)) {
    j["gain_y_over_x"] = p.gain_y;
    j["skew_deg"] = rad2deg(p.skew_rad);
  }
  return j;
}

// tau1 and tau2 are both given; without anisodamping they are the same (isotropic).
json params_json(const ModelParams& p, const NominalDevice& dev, ExtensionSet ext) {
  json j = {{"kn_N_per_m", p.kn_N_per_m}, {"h_rel", p.h_N_per_m / p.kn_N_per_m}, {"alpha_deg", rad2deg(p.alpha_rad)},
            {"Q", num(p.Q(dev.m_kg))}, {"tau1_s", num(p.tau1_s)}, {"tau2_s", num(p.tau2_s)}};
  j.update(extension_json(p, ext));
  return j;
}

json sigma_json(const ModelParams& s, ExtensionSet ext) {
  json j = {{"kn_N_per_m", s.kn_N_per_m}, {"h_N_per_m", s.h_N_per_m}, {"alpha_deg", rad2deg(s.alpha_rad)},
            {"tau1_s", num(s.tau1_s)}, {"tau2_s", num(s.tau2_s)}};
  j.update(extension_json(s, ext));
  return j;
}

json unexplained_json(const Unexplained& u) {
  json lines = json::array();
  for (const auto& l : u.lines)
    lines.push_back({{"frequency_Hz", l.frequency_Hz}, {"amplitude_x_m", l.amplitude_x_m}, {"amplitude_y_m", l.amplitude_y_m}});
  return {{"significant", u.significant}, {"rms_residual_m", u.rms_residual_m}, {"noise_m", u.noise_m},
          {"rms_excess_m", u.rms_excess_m}, {"lines", lines},
          {"envelope", {{"t_s", u.envelope_t_s}, {"rms_m", u.envelope_rms_m}}}, {"note", u.note}};
}

json observability_json(const std::vector<Observability>& v, ExtensionSet causes) {
  json out = json::array();
  for (const auto& o : v) {
    json j = {{"effect", to_string(o.effect)}, {"named", causes.has(o.effect)}, {"observable", o.observable},
              {"why", o.why}};
    if (o.effect == Extension::ReadoutOffset) j["sigma"] = {{"offset_x_m", num(o.sigma_a)}, {"offset_y_m", num(o.sigma_b)}};
    else j["sigma"] = {{"gain_y_over_x", num(o.sigma_a)}, {"skew_deg", num(rad2deg(o.sigma_b))}};
    out.push_back(j);
  }
  return out;
}

void write_plot_data(const fs::path& dir, const MeasuredRecord& r, const Analysis& an) {
  fs::create_directories(dir);
  {
    std::ofstream f(dir / "discrepancy_trace.csv");
    f << "t_s,x_m,y_m,x_nominal_m,y_nominal_m,x_extended_m,y_extended_m,train\n";
    f.precision(10);
    for (std::size_t k = 0; k < r.size(); ++k)
      f << r.t_s[k] << "," << r.x_m[k] << "," << r.y_m[k] << "," << an.x_nominal_m[k] << "," << an.y_nominal_m[k]
        << "," << an.x_extended_m[k] << "," << an.y_extended_m[k] << "," << (k < an.n_train ? 1 : 0) << "\n";
  }
  std::ofstream f(dir / "discrepancy_signatures.csv");
  f << "which,t_s,amplitude_m,freq_Hz,phi_rad,quadrature_m\n";
  f.precision(10);
  for (const auto& [name, s] : {std::pair{"data", &an.sig_data}, std::pair{"nominal", &an.sig_nominal},
                                std::pair{"extended", &an.sig_extended}})
    for (std::size_t k = 0; k < s->t_s.size(); ++k)
      f << name << "," << s->t_s[k] << "," << s->amplitude_m[k] << "," << s->freq_Hz[k] << "," << s->phi_rad[k]
        << "," << s->quadrature_m[k] << "\n";
  std::ofstream sp(dir / "discrepancy_residual_spectrum.csv");
  sp << "f_Hz,psd_m2_per_Hz,floor_m2_per_Hz\n";
  sp.precision(10);
  const auto& u = an.unexplained;
  for (std::size_t k = 0; k < u.psd_f_Hz.size(); ++k)
    sp << u.psd_f_Hz[k] << "," << u.psd_m2_per_Hz[k] << "," << u.floor_m2_per_Hz[k] << "\n";
}

// gyro-analyze discrepancy's options.
struct DiscrepancyOptions {
  std::string file, cfg_path, json_path, plots_dir, dump_csv;
  std::vector<std::string> sets;  // --set table.key=value overrides of the configuration
  double train_fraction = 0.5;
  bool quiet = false;
};

// The record and what is known about its device beforehand.
struct Input {
  emu::EmulatorConfig cfg;
  NominalDevice dev;
  MeasuredRecord r;
  std::string kind;
  analyze::BusLogStats ls;
};

Input read_input(const DiscrepancyOptions& o) {
  const std::string& file = o.file;
  const std::string& cfg_path = o.cfg_path;
  Input in;
  emu::EmulatorConfig& cfg = in.cfg;
  // Nominal device, bus layout and rotation from the configuration ([runner] and [demo]
  // are skipped; the device's imperfections in an emulator file are what we look for,
  // so only m, kn and the electrodes are taken from it).
  cfg.model.device = paper_device(0, 0);
  if (!cfg_path.empty() || !o.sets.empty())
    cfg = emu::load_emulator_config(cfg_path, params::parse_overrides(o.sets));
  NominalDevice& dev = in.dev;
  dev = NominalDevice{cfg.model.device.m_kg, cfg.model.device.kn_N_per_m, cfg.model.device.el,
                    cfg.emulator.voltage_limit_V};

  if (!fs::exists(file)) throw RecordError(file + ": cannot open");
  MeasuredRecord& r = in.r;
  std::string& kind = in.kind;
  analyze::BusLogStats& ls = in.ls;
  if (analyze::looks_like_candump(file)) {
    kind = "candump log";
    r = analyze::read_bus_log(file, cfg.bus, dev.el, cfg.model.rotation, ls);
  } else {
    kind = "CSV record";
    r = read_csv_record_file(file);
    dev.m_kg = r.meta_number("mass_kg", dev.m_kg);
    dev.kn_N_per_m = r.meta_number("nominal_stiffness_N_per_m", dev.kn_N_per_m);
    if (!r.has_rate() && !cfg_path.empty()) {  // the configured rotation, as for a log
      bool any = false;
      for (double t : r.t_s) any = any || cfg.model.rotation.rate(t) != 0;
      if (any)
        for (double t : r.t_s) r.omega_rad_per_s.push_back(cfg.model.rotation.rate(t));
    }
  }
  r.validate();
  if (!o.dump_csv.empty()) {  // the record as read (a bus log converted), for other tools
    std::ofstream f(o.dump_csv);
    write_csv_record(f, r);
    if (!f) throw RecordError(o.dump_csv + ": cannot write");
  }
  return in;
}

void print_input(const Input& in, const DiscrepancyOptions& o) {
  const auto& r = in.r;
  const auto& dev = in.dev;
  const auto& ls = in.ls;
  const std::string& kind = in.kind;
  const std::string& file = o.file;
  const std::string& cfg_path = o.cfg_path;
  const double fs_meta = r.meta_number("sample_rate_hz", r.meta_number("sample_rate_Hz", 0));
  std::printf("gyro-analyze discrepancy: %s (%s)\n", file.c_str(), kind.c_str());
  std::printf("  %zu samples over %.4f s at %.0f Hz%s; %s; rate %s\n", r.size(), r.t_s.back() - r.t_s.front(),
              r.mean_rate_Hz(), fs_meta > 0 && std::abs(fs_meta / r.mean_rate_Hz() - 1) > 1e-3 ? " (metadata says otherwise!)" : "",
              r.driven() ? "driven (electrode voltages applied)" : "free vibration (electrodes at 0 V)",
              r.has_rate() ? "given" : "0");
  if (kind == "candump log")
    std::printf("  log: %zu lines, %zu samples, %zu drives, %zu re-sent samples dropped, %zu undecodable, "
                "%zu periods missing, %zu samples flagged by the device\n",
                ls.lines, ls.samples, ls.drives, ls.duplicate_samples, ls.undecodable, ls.gaps, ls.flagged);
  for (const auto& w : r.warnings) std::printf("  note: %s\n", w.c_str());
  if (r.metadata.count("zero_x_m") || r.metadata.count("zero_y_m"))  // a front-end capture (docs/frontend.md §5)
    std::printf("  note: the front end subtracted its zero (%.4g nm, %.4g nm, averaged over the settle): a read-out "
                "offset is not in this record\n",
                1e9 * r.meta_number("zero_x_m", 0), 1e9 * r.meta_number("zero_y_m", 0));
  std::printf("  nominal device: m = %.4g kg, kn = %.4g N/m (f_n = %.1f Hz)%s\n", dev.m_kg, dev.kn_N_per_m,
              std::sqrt(dev.kn_N_per_m / dev.m_kg) / (2 * kPi), cfg_path.empty() ? ", the paper's" : "");
  std::fflush(stdout);

}

void print_analysis(const Analysis& an, const NominalDevice& dev, double train_fraction) {
  const auto& nf = an.nominal_full.p;
  const auto& S = an.summary;
  std::printf("\n1. The paper's model fitted to the whole record\n");
  std::printf("   kn = %.6g N/m, h/kn = %.5f %%, alpha = %.3f deg, Q = %.1f; rms residual %.3f nm\n", nf.kn_N_per_m,
              100 * nf.h_N_per_m / nf.kn_N_per_m, rad2deg(nf.alpha_rad), nf.Q(dev.m_kg), 1e9 * an.nominal_full.rms_m);
  std::printf("\n2. What it gets wrong (signatures: data | paper's model)\n");
  std::printf("   decay envelope, rms of ln A off one exponential: %9.4f | %9.4f\n", S.envelope_curvature_data,
              S.envelope_curvature_nominal);
  std::printf("   frequency against amplitude^2 (Hz/um^2):         %9.3f | %9.3f\n", S.dfreq_dA2_data, S.dfreq_dA2_nominal);
  std::printf("   frequency against time (Hz/s):                   %9.3f | %9.3f\n", S.dfreq_dt_data, S.dfreq_dt_nominal);
  std::printf("   pattern angle drift (deg/s):                     %9.3f | %9.3f\n", S.phi_rate_data_deg_per_s,
              S.phi_rate_nominal_deg_per_s);
  std::printf("   quadrature growth (nm/s):                        %9.3f | %9.3f\n", S.quad_rate_data_nm_per_s,
              S.quad_rate_nominal_nm_per_s);
  std::printf("\n3. Causes (fit on the first %.0f %%: %zu samples; predict the remaining %zu)\n",
              100 * train_fraction, an.n_train, an.n - an.n_train);
  for (const auto& l : an.log) std::printf("   %s\n", l.c_str());
  std::printf("   => causes: %s\n", an.causes.empty() ? "none (the paper's model explains the record to the noise)"
                                                      : an.causes.str().c_str());
  const auto& p = an.extended_full.p;
  const auto& sg = an.extended_full.sigma;
  if (!an.causes.empty()) {
    std::printf("   extended model on the whole record (+- 1 sigma):\n");
    std::printf("     kn = %.7g +- %.2g N/m, h/kn = %.5f %%, alpha = %.3f +- %.3f deg, Q = %.1f\n", p.kn_N_per_m,
                sg.kn_N_per_m, 100 * p.h_N_per_m / p.kn_N_per_m, rad2deg(p.alpha_rad), rad2deg(sg.alpha_rad),
                p.Q(dev.m_kg));
    if (an.causes.has(Extension::Anisodamping))
      std::printf("     anisodamping: tau1 = %.5g +- %.2g s, tau2 = %.5g +- %.2g s, theta_tau = %.2f +- %.2f deg\n",
                  p.tau1_s, sg.tau1_s, p.tau2_s, sg.tau2_s, rad2deg(p.theta_tau_rad), rad2deg(sg.theta_tau_rad));
    if (an.causes.has(Extension::CubicStiffness))
      std::printf("     cubic_stiffness: k3 = %.5g +- %.2g N/m^3\n", p.k3_N_per_m3, sg.k3_N_per_m3);
    if (an.causes.has(Extension::StiffnessDrift))
      std::printf("     stiffness_drift: dkn = %.5g +- %.2g 1/s\n", p.dkn_per_s, sg.dkn_per_s);
    if (an.causes.has(Extension::NonlinearDamping))
      std::printf("     nonlinear_damping: mu = %.5g +- %.2g 1/m^2\n", p.mu_per_m2, sg.mu_per_m2);
    if (an.causes.has(Extension::ReadoutOffset))
      std::printf("     readout_offset: offset_x = %.4g +- %.2g nm, offset_y = %.4g +- %.2g nm\n", 1e9 * p.offset_x_m,
                  1e9 * sg.offset_x_m, 1e9 * p.offset_y_m, 1e9 * sg.offset_y_m);
    if (an.causes.has(Extension::PickoffMismatch))
      std::printf("     pickoff_mismatch: gain_y/x = %.5f +- %.2g, skew = %.4f +- %.2g deg\n", p.gain_y, sg.gain_y,
                  rad2deg(p.skew_rad), rad2deg(sg.skew_rad));
  }
  for (const auto& rj : an.rejected)
    std::printf("   rejected (outside the physical bounds, not a cause): %s: %s\n", rj.ext.str().c_str(), rj.reason.c_str());
  for (const auto& c : an.caveats) std::printf("   the record cannot tell: %s\n", c.c_str());
  std::printf("   what the record can tell of the read-out chain:\n");
  for (const auto& o : an.observability)
    std::printf("     %s%s: %s\n", to_string(o.effect), an.causes.has(o.effect) ? " (named)" : "", o.why.c_str());
  std::printf("\n4. Validation on the held-out part\n");
  std::printf("   rms residual: paper's model %.3f nm, extended %.3f nm: gain %.2f x\n", 1e9 * an.nominal.rms_holdout_m,
              1e9 * an.chosen.rms_holdout_m, an.gain);
  std::printf("   BIC on the training part: paper's model %.1f, extended %.1f\n", an.nominal.train.bic,
              an.chosen.train.bic);
  std::printf("   residual of the chosen model on the whole record: %.3f nm rms (the noise, if the model is right)\n",
              1e9 * an.noise_estimate_m);
  const auto& u = an.unexplained;
  std::printf("\n5. What the chosen model leaves unexplained\n");
  std::printf("   %s\n", u.note.c_str());
  std::printf("   => %s\n", u.significant ? "significant excess (not forced onto a cause)" : "no significant excess");
  for (const auto& l : u.lines)
    std::printf("   line %10.2f Hz: x %.4g nm, y %.4g nm\n", l.frequency_Hz, 1e9 * l.amplitude_x_m, 1e9 * l.amplitude_y_m);

}

json analysis_json(const Analysis& an, const Input& in, const std::string& file, double elapsed) {
  const auto& r = in.r;
  const auto& dev = in.dev;
  const std::string& kind = in.kind;
  const auto& nf = an.nominal_full.p;
  const auto& S = an.summary;
  const auto& p = an.extended_full.p;
  const auto& sg = an.extended_full.sigma;
  json out;
  out["causes"] = an.causes.names();
  out["parameters"] = params_json(p, dev, an.causes);
  out["uncertainty"] = sigma_json(sg, an.causes);
  out["validation"] = {{"rms_nominal_m", an.nominal.rms_holdout_m},
                       {"rms_extended_m", an.chosen.rms_holdout_m},
                       {"gain", an.gain},
                       {"criterion", {{"name", "BIC"}, {"nominal", an.nominal.train.bic}, {"extended", an.chosen.train.bic}}},
                       {"train_samples", an.n_train},
                       {"holdout_samples", an.n - an.n_train}};
  out["nominal_fit"] = params_json(nf, dev, ExtensionSet{});
  out["nominal_fit"]["rms_m"] = an.nominal_full.rms_m;
  out["record"] = {{"file", file}, {"kind", kind}, {"samples", r.size()}, {"fs_Hz", r.mean_rate_Hz()},
                   {"duration_s", r.t_s.back() - r.t_s.front()}, {"driven", r.driven()}};
  out["signatures"] = {{"envelope_curvature", {S.envelope_curvature_data, S.envelope_curvature_nominal}},
                       {"dfreq_dA2_Hz_per_um2", {S.dfreq_dA2_data, S.dfreq_dA2_nominal}},
                       {"dfreq_dt_Hz_per_s", {S.dfreq_dt_data, S.dfreq_dt_nominal}},
                       {"phi_rate_deg_per_s", {S.phi_rate_data_deg_per_s, S.phi_rate_nominal_deg_per_s}},
                       {"quadrature_rate_nm_per_s", {S.quad_rate_data_nm_per_s, S.quad_rate_nominal_nm_per_s}}};
  json cands = json::array();
  for (const auto& c : an.candidates)
    cands.push_back({{"model", c.ext.str()}, {"bic", c.train.bic}, {"rms_train_m", c.train.rms_m},
                     {"rms_holdout_m", num(c.rms_holdout_m)}, {"params", c.train.n_params},
                     {"physical", c.train.physical}, {"bound", c.train.bound}});
  out["candidates"] = cands;
  out["selection"] = an.log;
  json rej = json::array();
  for (const auto& rj : an.rejected) rej.push_back({{"model", rj.ext.str()}, {"reason", rj.reason}});
  out["rejected"] = rej;
  out["observability"] = observability_json(an.observability, an.causes);
  out["caveats"] = an.caveats;
  out["unexplained"] = unexplained_json(an.unexplained);
  out["elapsed_s"] = elapsed;
  return out;
}

int cmd_discrepancy(const DiscrepancyOptions& o) {
  const auto t_start = std::chrono::steady_clock::now();
  const Input in = read_input(o);
  print_input(in, o);
  AnalysisOptions opt;
  opt.train_fraction = o.train_fraction;
  const Progress progress = [&](double f, const std::string& what) {
    if (o.quiet) return;
    const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
    std::fprintf(stderr, "  [%3.0f %%  %5.1f s] %s\n", 100 * f, el, what.c_str());
  };
  const Analysis an = analyze_discrepancy(in.r, in.dev, opt, progress);
  print_analysis(an, in.dev, o.train_fraction);
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  const json out = analysis_json(an, in, o.file, elapsed);
  if (!o.json_path.empty()) {
    if (fs::path(o.json_path).has_parent_path()) fs::create_directories(fs::path(o.json_path).parent_path());
    std::ofstream(o.json_path) << out.dump(2) << "\n";
  }
  if (!o.plots_dir.empty()) {
    write_plot_data(o.plots_dir, in.r, an);
    std::ofstream(fs::path(o.plots_dir) / "discrepancy.json") << out.dump(2) << "\n";
    const std::string cmd = "/usr/bin/python3 '" + plot_script().string() + "' '" + o.plots_dir + "'";
    if (std::system(cmd.c_str()) != 0) std::fprintf(stderr, "gyro-analyze: the plotting script failed\n");
    else std::printf("\nplots: %s/discrepancy_*.png\n", o.plots_dir.c_str());
  }
  std::printf("analysed in %.1f s\n", elapsed);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"gyro-analyze: what the device model gets wrong, given measured data"};
  app.require_subcommand(1);
  DiscrepancyOptions o;
  auto* d = app.add_subcommand("discrepancy", "fit the paper's model, name the cause, fit the extended model, validate");
  bool print_config = false, markdown = false;
  d->add_option("file", o.file, "CSV record or candump -L log");
  d->add_option("--config", o.cfg_path, "TOML configuration ([device], [electrodes], [rotation], [bus], [loop], [emulator])");
  d->add_option("--set", o.sets, "table.key=value: override one configuration key (repeatable)");
  d->add_flag("--print-config", print_config, "print every key of the configuration with its default, unit, range and meaning");
  d->add_flag("--markdown", markdown, "with --print-config: as a markdown table");
  d->add_option("--json", o.json_path, "write the result as JSON");
  d->add_option("--plots", o.plots_dir, "write CSV data and PNG plots into this folder");
  d->add_option("--train-fraction", o.train_fraction, "fit on this first part, predict the rest")
      ->check(CLI::Range(0.2, 0.9));
  d->add_flag("--quiet", o.quiet, "no progress lines");
  d->add_option("--record-csv", o.dump_csv, "also write the record as read (e.g. a bus log converted) as CSV");
  CLI11_PARSE(app, argc, argv);
  try {
    if (*d && print_config) {
      if (markdown) params::print_markdown(std::cout, emu::emulator_tables());
      else params::print_toml(std::cout, emu::emulator_tables(), "gyro-analyze configuration (gyro-analyze discrepancy --print-config)");
      return 0;
    }
    if (*d && o.file.empty()) throw std::invalid_argument("discrepancy: a record or log file is required");
    if (*d) return cmd_discrepancy(o);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gyro-analyze: error: %s\n", e.what());
    return 2;
  }
  return 0;
}
