#include "gyro/model/config.hpp"

namespace gyro {

using params::any;
using params::positive;
using params::positive_or_inf;

const params::Table<DeviceKeys>& device_table() {
  static const auto t = [] {
    params::Table<DeviceKeys> t("device", "the device's mechanics (Painter & Shkel 2003, eqs. 9-11)");
    using K = DeviceKeys;
    t.real("m_kg", &K::m_kg, "kg", positive(), "modal mass");
    t.real("kn_N_per_m", &K::kn_N_per_m, "N/m", positive(), "nominal stiffness kn (f_n = sqrt(kn/m)/2 pi)");
    t.real("h_rel", &K::h_rel, "1", any(), "anisoelasticity h as a fraction of kn (2h = K1 - K2)");
    t.real("h_N_per_m", &K::h_N_per_m, "N/m", any(), "h in N/m, instead of h_rel").alternative = true;
    t.real("alpha_deg", &K::alpha_deg, "deg", any(), "principal-axis misalignment alpha");
    t.real("xi1_N_per_m", &K::xi1_N_per_m, "N/m", positive(), "eq. (10) xi1 = kn, instead of kn, h, alpha (default: kn)").alternative = true;
    t.real("xi2_N_per_m", &K::xi2_N_per_m, "N/m", any(), "xi2 = h cos 2alpha, with xi1").alternative = true;
    t.real("xi3_N_per_m", &K::xi3_N_per_m, "N/m", any(), "xi3 = h sin 2alpha, with xi1").alternative = true;
    t.real("xi4_N_per_m", &K::xi4_N_per_m, "N/m", any(), "skew-symmetric (non-conservative) stiffness, normally 0");
    t.real("Q", &K::Q, "1", positive_or_inf(), "isotropic quality factor (inf: undamped)");
    t.real("tau1_s", &K::tau1_s, "s", positive_or_inf(), "damping time constant along theta_tau, instead of Q").alternative = true;
    t.real("tau2_s", &K::tau2_s, "s", positive_or_inf(), "damping time constant across theta_tau, instead of Q").alternative = true;
    t.real("theta_tau_deg", &K::theta_tau_deg, "deg", any(), "damping axis, with tau1_s/tau2_s").alternative = true;
    t.real("perturb_h_rel", &K::perturb_h_rel, "1", any(), "in-run anisoelastic perturbation h2 as a fraction of kn");
    t.real("perturb_alpha_deg", &K::perturb_alpha_deg, "deg", any(), "axis of that perturbation");
    t.real("k3_N_per_m3", &K::k3_N_per_m3, "N/m^3", any(), "isotropic cubic spring F = -k3 r^2 q (model extension)");
    t.real("dkn_per_s", &K::dkn_per_s, "1/s", any(), "relative kn drift: kn(t) = kn (1 + dkn_per_s t)");
    t.real("mu_per_m2", &K::mu_per_m2, "1/m^2", params::nonneg(), "amplitude-dependent damping D (1 + mu r^2)");
    t.rule([](const DeviceKeys&, const params::Check& c) {
      const bool xi_form = c.given("xi1_N_per_m") || c.given("xi2_N_per_m") || c.given("xi3_N_per_m");
      for (const char* k : {"h_rel", "h_N_per_m", "alpha_deg"})
        if (xi_form && c.given(k)) c.fail(k, "give either xi1..xi4 or (kn, h, alpha), not both");
      if (c.given("h_rel") && c.given("h_N_per_m")) c.fail("h_N_per_m", "give h_rel or h_N_per_m, not both");
      if (c.given("Q") && (c.given("tau1_s") || c.given("tau2_s"))) c.fail("Q", "give Q or tau1_s/tau2_s, not both");
    });
    return t;
  }();
  return t;
}

const params::Table<ElectrodeGeometry>& electrodes_table() {
  static const auto t = [] {
    params::Table<ElectrodeGeometry> t("electrodes", "the 8-electrode parallel-plate actuator (paper §V; docs/design.md §3)");
    using E = ElectrodeGeometry;
    t.real("g_m", &E::g_m, "m", positive(), "total parallel-plate overlap g = N x0");
    t.real("d_m", &E::d_m, "m", positive(), "parallel-plate gap d");
    t.real("t_m", &E::t_m, "m", positive(), "structural thickness t (not in the paper)");
    t.real("N", &E::N, "1", positive(), "number of control electrode sets (not in the paper)");
    t.real("eps0_F_per_m", &E::eps0_F_per_m, "F/m", positive(), "permittivity");
    return t;
  }();
  return t;
}

namespace {
const params::Table<RotationStepKeys>& step_table() {
  static const auto t = [] {
    params::Table<RotationStepKeys> t("step", "");
    t.real("rate_rad_per_s", &RotationStepKeys::rate_rad_per_s, "rad/s", any(), "rate change");
    t.real("t_s", &RotationStepKeys::t_s, "s", any(), "when it starts");
    t.real("rise_s", &RotationStepKeys::rise_s, "s", positive(), "linear rise time (keeps dOmega/dt finite)");
    return t;
  }();
  return t;
}
const params::Table<RotationRampKeys>& ramp_table() {
  static const auto t = [] {
    params::Table<RotationRampKeys> t("ramp", "");
    t.real("slope_rad_per_s2", &RotationRampKeys::slope_rad_per_s2, "rad/s^2", any(), "slope");
    t.real("t0_s", &RotationRampKeys::t0_s, "s", any(), "start");
    t.real("t1_s", &RotationRampKeys::t1_s, "s", params::Limits{-kInf, kInf, false, false, true}, "end (constant afterwards)");
    return t;
  }();
  return t;
}
const params::Table<RotationSineKeys>& sine_table() {
  static const auto t = [] {
    params::Table<RotationSineKeys> t("sine", "");
    t.real("amplitude_rad_per_s", &RotationSineKeys::amplitude_rad_per_s, "rad/s", any(), "amplitude");
    t.real("freq_Hz", &RotationSineKeys::freq_Hz, "Hz", any(), "frequency");
    t.real("phase_deg", &RotationSineKeys::phase_deg, "deg", any(), "phase: a sin(2 pi f t + phase)");
    return t;
  }();
  return t;
}
}  // namespace

const params::Table<RotationKeys>& rotation_table() {
  static const auto t = [] {
    params::Table<RotationKeys> t("rotation", "the input rate Omega(t) about the sense axis: a sum of terms");
    t.real("rate_rad_per_s", &RotationKeys::rate_rad_per_s, "rad/s", any(), "constant rate");
    t.tables("step", &RotationKeys::step, step_table(), "a rate step with a linear rise.");
    t.tables("ramp", &RotationKeys::ramp, ramp_table(), "a rate ramp between t0_s and t1_s.");
    t.tables("sine", &RotationKeys::sine, sine_table(), "a sinusoidal rate.");
    return t;
  }();
  return t;
}

std::vector<const params::TableBase*> model_tables() {
  return {&device_table(), &electrodes_table(), &rotation_table()};
}

ModelConfig read_model_config(const params::Document& doc) {
  const std::string& src = doc.source();
  ModelConfig cfg;
  DeviceParams& p = cfg.device;
  doc.read(electrodes_table(), p.el);
  DeviceKeys d;
  const auto given = doc.read(device_table(), d);
  auto has = [&](const char* k) { return given.count(k) != 0; };
  p.m_kg = d.m_kg;
  p.kn_N_per_m = d.kn_N_per_m;
  if (has("xi1_N_per_m") || has("xi2_N_per_m") || has("xi3_N_per_m")) {
    p.set_xi(has("xi1_N_per_m") ? d.xi1_N_per_m : d.kn_N_per_m, d.xi2_N_per_m, d.xi3_N_per_m, d.xi4_N_per_m);
  } else {
    p.h_N_per_m = has("h_N_per_m") ? d.h_N_per_m : d.h_rel * d.kn_N_per_m;
    p.alpha_rad = deg2rad(d.alpha_deg);
    p.xi4_N_per_m = d.xi4_N_per_m;
  }
  p.perturb_h_N_per_m = d.perturb_h_rel * p.kn_N_per_m;
  p.perturb_alpha_rad = deg2rad(d.perturb_alpha_deg);
  if (has("tau1_s") || has("tau2_s")) {
    p.tau1_s = d.tau1_s;
    p.tau2_s = d.tau2_s;
    p.theta_tau_rad = deg2rad(d.theta_tau_deg);
  } else {
    p.set_Q(d.Q);
  }
  p.k3_N_per_m3 = d.k3_N_per_m3;
  p.dkn_per_s = d.dkn_per_s;
  p.mu_per_m2 = d.mu_per_m2;

  RotationKeys r;
  if (doc.read(rotation_table(), r).count("rate_rad_per_s")) cfg.rotation = RotationProfile::constant(r.rate_rad_per_s);
  auto add = [&](const RotationTerm& term) {
    try {
      cfg.rotation.add(term);
    } catch (const std::invalid_argument& ex) {
      throw ConfigError(src + ": " + ex.what());
    }
  };
  for (const auto& s : r.step) {
    RotationTerm term;
    term.kind = RotationTerm::Kind::Step;
    term.a = s.rate_rad_per_s;
    term.t0 = s.t_s;
    term.rise = s.rise_s;
    add(term);
  }
  for (const auto& s : r.ramp) {
    RotationTerm term;
    term.kind = RotationTerm::Kind::Ramp;
    term.a = s.slope_rad_per_s2;
    term.t0 = s.t0_s;
    term.t1 = s.t1_s;
    add(term);
  }
  for (const auto& s : r.sine) {
    RotationTerm term;
    term.kind = RotationTerm::Kind::Sine;
    term.a = s.amplitude_rad_per_s;
    term.f = s.freq_Hz;
    term.phase = deg2rad(s.phase_deg);
    add(term);
  }
  try {
    cfg.device.validate();
  } catch (const std::invalid_argument& e) {
    throw ConfigError(src + ": device: " + std::string(e.what()));
  }
  return cfg;
}

ModelConfig parse_model_config(const std::string& text, const std::string& source,
                               const std::set<std::string>& other_tables,
                               const std::vector<params::Override>& overrides) {
  const params::Document doc(text, source, overrides);
  std::set<std::string> tables = other_tables;
  tables.insert(kModelTables.begin(), kModelTables.end());
  doc.check_tables(tables);
  return read_model_config(doc);
}

ModelConfig load_model_config(const std::string& path, const std::set<std::string>& other,
                              const std::vector<params::Override>& overrides) {
  return parse_model_config(read_config_file(path), path, other, overrides);
}

}  // namespace gyro
