#include "gyro/model/config.hpp"

#include <toml++/toml.h>

namespace gyro {

namespace {

void read_device(const toml::table& t, const std::string& src, DeviceParams& p) {
  TableReader r(t, "device.", src);
  p.m_kg = r.number("m_kg", p.m_kg);
  p.kn_N_per_m = r.number("kn_N_per_m", p.kn_N_per_m);
  const bool xi_form = r.has("xi1_N_per_m") || r.has("xi2_N_per_m") || r.has("xi3_N_per_m");
  if (xi_form && (r.has("h_rel") || r.has("h_N_per_m") || r.has("alpha_deg")))
    throw ConfigError(src + ": device: give either xi1..xi4 or (kn, h, alpha), not both");
  if (xi_form) {
    p.set_xi(r.number("xi1_N_per_m", p.kn_N_per_m), r.number("xi2_N_per_m", 0),
             r.number("xi3_N_per_m", 0), r.number("xi4_N_per_m", 0));
  } else {
    if (r.has("h_rel") && r.has("h_N_per_m"))
      throw ConfigError(src + ": device: give h_rel or h_N_per_m, not both");
    p.h_N_per_m = r.has("h_rel") ? r.number("h_rel", 0) * p.kn_N_per_m
                                 : r.number("h_N_per_m", p.h_N_per_m);
    p.alpha_rad = deg2rad(r.number("alpha_deg", rad2deg(p.alpha_rad)));
    p.xi4_N_per_m = r.number("xi4_N_per_m", p.xi4_N_per_m);
  }
  p.perturb_h_N_per_m = r.number("perturb_h_rel", 0) * p.kn_N_per_m;
  p.perturb_alpha_rad = deg2rad(r.number("perturb_alpha_deg", 0));
  const bool tau_form = r.has("tau1_s") || r.has("tau2_s");
  if (tau_form && r.has("Q")) throw ConfigError(src + ": device: give Q or tau1_s/tau2_s, not both");
  if (tau_form) {
    p.tau1_s = r.number("tau1_s", kInf);
    p.tau2_s = r.number("tau2_s", kInf);
    p.theta_tau_rad = deg2rad(r.number("theta_tau_deg", 0));
  } else {
    const double Q = r.number("Q", kInf);
    if (!(Q > 0)) throw ConfigError(src + ": device.Q: must be > 0");
    if (p.m_kg > 0 && p.kn_N_per_m > 0) p.set_Q(Q);
  }
  p.k3_N_per_m3 = r.number("k3_N_per_m3", 0);
  p.dkn_per_s = r.number("dkn_per_s", 0);
  p.mu_per_m2 = r.number("mu_per_m2", 0);
  r.finish();
}

void read_electrodes(const toml::table& t, const std::string& src, ElectrodeGeometry& e) {
  TableReader r(t, "electrodes.", src);
  e.g_m = r.number("g_m", e.g_m);
  e.d_m = r.number("d_m", e.d_m);
  e.t_m = r.number("t_m", e.t_m);
  e.N = r.number("N", e.N);
  e.eps0_F_per_m = r.number("eps0_F_per_m", e.eps0_F_per_m);
  r.finish();
}

void read_rotation(const toml::table& t, const std::string& src, RotationProfile& rot) {
  TableReader r(t, "rotation.", src);
  if (r.has("rate_rad_per_s")) rot = RotationProfile::constant(r.number("rate_rad_per_s", 0));
  for (const std::string kind : {"step", "ramp", "sine"}) {
    r.mark(kind);
    const auto* n = t.get(kind);
    if (!n) continue;
    const auto* arr = n->as_array();
    if (!arr || !arr->is_array_of_tables())
      throw ConfigError(src + ":" + std::to_string(n->source().begin.line) + ": rotation." +
                        kind + ": must be an array of tables [[rotation." + kind + "]]");
    int i = 0;
    for (const auto& el : *arr) {
      TableReader e(*el.as_table(), "rotation." + kind + "[" + std::to_string(i++) + "].", src);
      RotationTerm term;
      if (kind == "step") {
        term.kind = RotationTerm::Kind::Step;
        term.a = e.number("rate_rad_per_s", 0);
        term.t0 = e.number("t_s", 0);
        term.rise = e.positive("rise_s", term.rise);
      } else if (kind == "ramp") {
        term.kind = RotationTerm::Kind::Ramp;
        term.a = e.number("slope_rad_per_s2", 0);
        term.t0 = e.number("t0_s", 0);
        term.t1 = e.number("t1_s", kInf);
      } else {
        term.kind = RotationTerm::Kind::Sine;
        term.a = e.number("amplitude_rad_per_s", 0);
        term.f = e.number("freq_Hz", 0);
        term.phase = deg2rad(e.number("phase_deg", 0));
      }
      e.finish();
      try {
        rot.add(term);
      } catch (const std::invalid_argument& ex) {
        throw ConfigError(src + ": " + ex.what());
      }
    }
  }
  r.finish();
}

}  // namespace

ModelConfig parse_model_config(const std::string& text, const std::string& source,
                               const std::set<std::string>& other_tables) {
  toml::table root;
  parse_toml(text, source, root);
  ModelConfig cfg;
  for (const auto& [k, v] : root) {
    const std::string key(k.str());
    if (key != "device" && key != "electrodes" && key != "rotation" && !other_tables.count(key))
      throw ConfigError(source + ":" + std::to_string(v.source().begin.line) + ": " + key +
                        ": unknown table or key");
  }
  if (const auto* t = config_table(root, "electrodes", source)) read_electrodes(*t, source, cfg.device.el);
  if (const auto* t = config_table(root, "device", source)) read_device(*t, source, cfg.device);
  if (const auto* t = config_table(root, "rotation", source)) read_rotation(*t, source, cfg.rotation);
  try {
    cfg.device.validate();
  } catch (const std::invalid_argument& e) {
    throw ConfigError(source + ": device: " + std::string(e.what()));
  }
  return cfg;
}

ModelConfig load_model_config(const std::string& path, const std::set<std::string>& other) {
  return parse_model_config(read_config_file(path), path, other);
}

}  // namespace gyro
