#include "lot.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>
#include <type_traits>
#include <utility>

#include "gyro/identification/identification.hpp"
#include "gyro/model/config.hpp"
#include "gyro/params/param_table.hpp"
#include "gyro/runner/runner_config.hpp"
#include "gyro/runner/trim.hpp"
#include "gyro/trim/trim.hpp"
#include "studies.hpp"

namespace gyro::lot {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kRelease_m = 0.1e-6;  // the calibration deflection (and k3_shift_rel's amplitude)

// ---- the lot file -----------------------------------------------------------------------
struct Head {
  std::string name = "lot";
  std::int64_t seed = 1;
  std::int64_t devices = 100;
  double calibration_rate_rad_per_s = 300;
};

const params::Table<Head>& head_table() {
  static const auto t = [] {
    params::Table<Head> t("lot", "the lot: its name, the seed its devices are drawn from, how many");
    t.text("name", &Head::name, {}, "the lot's name (reports and plots)");
    t.integer<std::int64_t>("seed", &Head::seed, "1", params::nonneg(), "device i is drawn from (seed, i) alone");
    t.integer<std::int64_t>("devices", &Head::devices, "1", params::between(1, 1e7), "devices in the lot");
    t.real("calibration_rate_rad_per_s", &Head::calibration_rate_rad_per_s, "rad/s", params::between(-1e4, 1e4),
           "the rate the device turns at while it is calibrated and verified (the runner's configuration: 300); "
           "at 0 a well-trimmed device's verification record shows one mode, which cannot tell a residual mismatch");
    return t;
  }();
  return t;
}

const params::Table<Spec>& spec_table() {
  static const auto t = [] {
    params::Table<Spec> t("spec", "what a device must meet to pass");
    t.real("angle_error_max_rel", &Spec::angle_error_max_rel, "1", params::positive(),
           "Fig. 11 (f), 10 ms at 300 rad/s with the 1 % in-run perturbation: |phi - ideal| / |ideal| at most this");
    t.real("residual_h_max_rel", &Spec::residual_h_max_rel, "1", params::positive(),
           "the trim's verification: residual h / kn at most this (the runner's max_residual_h_rel)");
    t.real("voltage_limit_V", &Spec::voltage_limit_V, "V", params::positive(),
           "no electrode beyond this: a trim that needs more is out of voltage range");
    return t;
  }();
  return t;
}

// A distributed parameter: its table name, meaning, unit and physical domain (lo, hi),
// open at a bound marked so.
struct DistParam {
  const char* name;
  const char* meaning;
  const char* unit;
  double lo, hi;
  bool lo_open, hi_open;
  Dist Spread::*field;
};

constexpr double kInfD = std::numeric_limits<double>::infinity();
const std::vector<DistParam>& dist_params() {
  static const std::vector<DistParam> v = {
      {"h_rel", "stiffness mismatch h / kn (2h = K1 - K2)", "1", -1, 1, true, true, &Spread::h_rel},
      {"alpha_deg", "the mismatch's principal axis", "deg", -kInfD, kInfD, false, false, &Spread::alpha_deg},
      {"Q", "isotropic-equivalent quality factor", "1", 0, kInfD, true, false, &Spread::Q},
      {"damping_mismatch", "r: the damping axes' time constants tau2/tau1 = (1 + r)/(1 - r)", "1", -1, 1, true, true,
       &Spread::damping_mismatch},
      {"theta_tau_deg", "the damping axes", "deg", -kInfD, kInfD, false, false, &Spread::theta_tau_deg},
      {"k3_shift_rel", "cubic spring as its frequency shift at 0.1 um, (3/8) k3 A^2 / kn", "1", -0.1, 0.1, true, true,
       &Spread::k3_shift_rel},
      {"gap_rel", "electrode gap d (1 + gap_rel): moves the electrostatics, so the trim", "1", -1, kInfD, true, false,
       &Spread::gap_rel},
      {"overlap_rel", "electrode overlap g (1 + overlap_rel)", "1", -1, kInfD, true, false, &Spread::overlap_rel},
      {"noise_m", "read-out noise, rms position-equivalent on x and y", "m", 0, kInfD, false, false, &Spread::noise_m},
  };
  return v;
}

bool in_domain(const DistParam& d, double v) {
  if (!std::isfinite(v)) return false;
  if (d.lo_open ? !(v > d.lo) : !(v >= d.lo)) return false;
  if (d.hi_open ? !(v < d.hi) : !(v <= d.hi)) return false;
  return true;
}

std::string domain_text(const DistParam& d) {
  std::ostringstream os;
  os << (d.lo_open || std::isinf(d.lo) ? "(" : "[") << d.lo << ", " << d.hi << (d.hi_open || std::isinf(d.hi) ? ")" : "]");
  return os.str();
}

// One table per distributed parameter, each with its own defaults (those of Spread{}, so
// that --print-config prints what a lot file without the table gets); the rule refuses a
// distribution whose range (or mean +- 3 sd) leaves the parameter's physical domain.
template <std::size_t I>
struct DistN : Dist {
  DistN() : Dist(Spread{}.*(dist_params()[I].field)) {}
};

template <std::size_t I>
const params::Table<DistN<I>>& dist_table() {
  static const auto t = [] {
    const DistParam& dp = dist_params()[I];
    params::Table<DistN<I>> t(dp.name, std::string(dp.meaning) + " (" + dp.unit + ")");
    t.text("kind", &Dist::kind, {"fixed", "uniform", "normal"}, "the distribution");
    t.real("value", &Dist::value, dp.unit, params::any(), "fixed: the value");
    t.real("lo", &Dist::lo, dp.unit, params::any(), "uniform: the lower bound");
    t.real("hi", &Dist::hi, dp.unit, params::any(), "uniform: the upper bound");
    t.real("mean", &Dist::mean, dp.unit, params::any(), "normal: the mean");
    t.real("sd", &Dist::sd, dp.unit, params::nonneg(), "normal: the standard deviation");
    t.rule([dp](const DistN<I>& d, const params::Check& c) {
      const std::string dom = std::string(dp.name) + " must stay in " + domain_text(dp);
      if (d.kind == "fixed") {
        if (!in_domain(dp, d.value)) c.fail("value", "impossible: " + dom);
      } else if (d.kind == "uniform") {
        if (!(d.lo < d.hi)) c.fail("hi", "a uniform distribution needs lo < hi");
        if (!in_domain(dp, d.lo)) c.fail("lo", "impossible: " + dom);
        if (!in_domain(dp, d.hi) && !(dp.hi_open && d.hi == dp.hi)) c.fail("hi", "impossible: " + dom);
      } else {  // normal
        if (!(d.sd > 0)) c.fail("sd", "a normal distribution needs sd > 0 (or kind = \"fixed\")");
        if (!in_domain(dp, d.mean - 3 * d.sd) || !in_domain(dp, d.mean + 3 * d.sd))
          c.fail(in_domain(dp, d.mean) ? "sd" : "mean",
                 "impossible: mean +- 3 sd leaves the physical domain (" + dom +
                     "); rarer draws outside it are counted as unphysical devices");
      }
    });
    return t;
  }();
  return t;
}

template <std::size_t... I>
std::vector<const params::TableBase*> dist_tables(std::index_sequence<I...>) {
  return {&dist_table<I>()...};
}

template <class S>
void read_dist(const params::Document& doc, const params::Table<S>& t, Dist& field) {
  S tmp;
  static_cast<Dist&>(tmp) = field;
  doc.read(t, tmp);
  field = tmp;
}

template <std::size_t... I>
void read_dists(const params::Document& doc, Spread& sp, std::index_sequence<I...>) {
  (read_dist(doc, dist_table<I>(), sp.*(dist_params()[I].field)), ...);
}

constexpr std::size_t kDistCount = 9;

std::vector<const params::TableBase*> lot_tables() {
  std::vector<const params::TableBase*> v = {&head_table(), &spec_table()};
  for (const auto* t : dist_tables(std::make_index_sequence<kDistCount>{})) v.push_back(t);
  for (const auto* t : model_tables())
    if (t->name() != "rotation") v.push_back(t);
  return v;
}

LotSpec read_lot(const params::Document& doc) {
  std::set<std::string> names;
  for (const auto* t : lot_tables()) names.insert(t->name());
  doc.check_tables(names);
  LotSpec lot;
  Head h;
  doc.read(head_table(), h);
  lot.name = h.name;
  lot.seed = static_cast<std::uint64_t>(h.seed);
  lot.devices = h.devices;
  lot.calibration_rate_rad_per_s = h.calibration_rate_rad_per_s;
  doc.read(spec_table(), lot.spec);
  read_dists(doc, lot.spread, std::make_index_sequence<kDistCount>{});
  const ModelConfig mc = read_model_config(doc);  // the nominal design: m, kn, electrodes
  lot.nominal = mc.device;
  lot.source = doc.source();
  return lot;
}

// ---- drawing ------------------------------------------------------------------------------
// Counter-based: every number is a hash of (seed, index, stream), so device i is the same
// whatever ran before it, on any machine.
std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}
std::uint64_t stream(std::uint64_t seed, std::int64_t index, std::uint64_t k) {
  return splitmix64(splitmix64(splitmix64(seed) ^ static_cast<std::uint64_t>(index)) ^ k);
}
double u01(std::uint64_t seed, std::int64_t index, std::uint64_t k) {  // (0, 1)
  return (static_cast<double>(stream(seed, index, k) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

double draw(const Dist& d, std::uint64_t seed, std::int64_t index, std::uint64_t param) {
  if (d.kind == "fixed") return d.value;
  const double u = u01(seed, index, 2 * param), v = u01(seed, index, 2 * param + 1);
  if (d.kind == "uniform") return d.lo + (d.hi - d.lo) * u;
  // Box-Muller: portable, unlike std::normal_distribution.
  return d.mean + d.sd * std::sqrt(-2 * std::log(u)) * std::cos(2 * kPi * v);
}

std::string fmt(double v) {
  std::ostringstream os;
  os << std::setprecision(4) << v;
  return os.str();
}

}  // namespace

LotSpec parse_lot(const std::string& text, const std::string& source) {
  return read_lot(params::Document(text, source));
}
LotSpec load_lot(const std::string& path, const std::vector<std::string>& sets) {
  return read_lot(params::Document::load(path, params::parse_overrides(sets)));
}

void print_lot_config(std::ostream& os) {
  params::print_toml(os, lot_tables(), "gyro-sim lot: a lot file (gyro-sim lot --print-config)");
}

const char* to_string(Reason r) {
  switch (r) {
    case Reason::Pass: return "pass";
    case Reason::Unphysical: return "unphysical";
    case Reason::IdentificationFailed: return "identification failed";
    case Reason::TrimRefused: return "trim refused";
    case Reason::VoltageRange: return "out of voltage range";
    case Reason::VerificationFailed: return "verification failed";
    case Reason::AngleError: return "angle error";
  }
  return "?";
}

Drawn draw_device(const LotSpec& lot, std::int64_t index) {
  if (index < 0 || index >= lot.devices)
    throw std::invalid_argument("device " + std::to_string(index) + " is not in the lot (0 .. " +
                                std::to_string(lot.devices - 1) + ")");
  const Spread& s = lot.spread;
  Drawn d;
  std::uint64_t k = 0;
  d.h_rel = draw(s.h_rel, lot.seed, index, k++);
  d.alpha_deg = draw(s.alpha_deg, lot.seed, index, k++);
  d.Q = draw(s.Q, lot.seed, index, k++);
  d.damping_mismatch = draw(s.damping_mismatch, lot.seed, index, k++);
  d.theta_tau_deg = draw(s.theta_tau_deg, lot.seed, index, k++);
  d.k3_shift_rel = draw(s.k3_shift_rel, lot.seed, index, k++);
  d.gap_rel = draw(s.gap_rel, lot.seed, index, k++);
  d.overlap_rel = draw(s.overlap_rel, lot.seed, index, k++);
  d.noise_m = draw(s.noise_m, lot.seed, index, k++);
  return d;
}

namespace {

// The drawn device as the plant takes it, or the reason it is not a device.
std::string unphysical(const Drawn& d) {
  const std::vector<std::pair<const char*, double>> vals = {
      {"h_rel", d.h_rel}, {"alpha_deg", d.alpha_deg}, {"Q", d.Q}, {"damping_mismatch", d.damping_mismatch},
      {"theta_tau_deg", d.theta_tau_deg}, {"k3_shift_rel", d.k3_shift_rel}, {"gap_rel", d.gap_rel},
      {"overlap_rel", d.overlap_rel}, {"noise_m", d.noise_m}};
  for (std::size_t i = 0; i < vals.size(); ++i) {
    const DistParam& dp = dist_params()[i];
    if (!in_domain(dp, vals[i].second))
      return std::string(dp.name) + " = " + fmt(vals[i].second) + " drawn outside " + domain_text(dp);
  }
  return "";
}

DeviceParams true_device(const LotSpec& lot, const Drawn& d) {
  DeviceParams p = lot.nominal;
  p.h_N_per_m = d.h_rel * p.kn_N_per_m;
  p.alpha_rad = deg2rad(d.alpha_deg);
  p.perturb_h_N_per_m = p.perturb_alpha_rad = 0;
  p.xi4_N_per_m = p.k3_N_per_m3 = p.dkn_per_s = p.mu_per_m2 = 0;
  p.set_Q(d.Q);
  if (d.damping_mismatch != 0) {
    const double lbar = p.omega_n() / d.Q, r = d.damping_mismatch;
    p.tau1_s = 2 / (lbar * (1 + r));
    p.tau2_s = 2 / (lbar * (1 - r));
    p.theta_tau_rad = deg2rad(d.theta_tau_deg);
  }
  p.k3_N_per_m3 = d.k3_shift_rel * p.kn_N_per_m * 8 / (3 * kRelease_m * kRelease_m);
  p.el.d_m *= 1 + d.gap_rel;
  p.el.g_m *= 1 + d.overlap_rel;
  return p;
}

// The runner's configuration for this lot: the nominal design and the spec's limits.
RunnerConfig runner_config(const LotSpec& lot) {
  RunnerConfig cfg;
  cfg.nominal = lot.nominal;
  cfg.voltage_limit_V = lot.spec.voltage_limit_V;
  cfg.max_residual_h_rel = lot.spec.residual_h_max_rel;
  return cfg;
}

// A record as the runner takes it (its rate, its length, released from its deflection),
// with the drawn read-out noise.
Record record_of(const DeviceParams& dev, double rate_rad_per_s, double T_s, double fs_Hz, double x0_m,
                 const DriveVoltages* bias, double noise_m, std::uint64_t noise_seed) {
  sim::RecordSpec rs;
  rs.rate_rad_per_s = rate_rad_per_s;
  rs.T_s = T_s;
  rs.fs_Hz = fs_Hz;
  rs.u0 = State(x0_m, 0, 0, 0);
  if (bias) {
    rs.electrostatics = true;
    rs.bias = *bias;
  }
  Record r = sim::simulate_record(dev, rs);
  if (noise_m > 0) sim::add_white_noise(r, noise_m, noise_seed);
  return r;
}

Identified identify(const Record& r, double m_kg, double kn_nominal) {
  PreciseOptions opt;
  opt.estimate_rate = true;  // as the runner's CALIBRATE and TRIM (gyro/runner/record_phase)
  return identify_precise(r, m_kg, kn_nominal, opt);
}

}  // namespace

namespace {

// Each step of the pipeline fills its part of `res`; false (with res.reason and res.why)
// when the device fails there.
bool fail(DeviceResult& res, Reason r, std::string why) {
  res.reason = r;
  res.why = std::move(why);
  return false;
}

// CALIBRATE: deflect, release, record, identify.
bool calibrate(const DeviceParams& dev, const RunnerConfig& cfg, double rate, std::uint64_t noise_seed,
               DeviceResult& res, Identified& id) {
  try {
    const Record r = record_of(dev, rate, cfg.record_s, cfg.control_rate_Hz, cfg.deflect_x_m, nullptr,
                               res.drawn.noise_m, noise_seed);
    id = identify(r, cfg.nominal.m_kg, cfg.nominal.kn_N_per_m);
  } catch (const std::exception& e) {
    return fail(res, Reason::IdentificationFailed, e.what());
  }
  res.id_h_rel = id.h_N_per_m / id.kn_N_per_m;
  res.id_alpha_deg = rad2deg(id.alpha_rad);
  res.id_kn_N_per_m = id.kn_N_per_m;
  res.id_Q = id.Q;
  return true;
}

// TRIM: the runner's checked trim for the identified device (nominal electrodes).
bool trim_step(const RunnerConfig& cfg, const Identified& id, DeviceResult& res, TrimSolution& trim) {
  trim.v = DriveVoltages{};
  trim.k_tuned_N_per_m = kNaN;
  trim.K_total.setZero();
  const FaultCode fc = solve_checked_trim(cfg, id, trim);
  if (std::isfinite(trim.k_tuned_N_per_m)) {
    res.V_DC = trim.v.V_DC;
    res.v_xx = trim.v.v_xx;
    res.v_yy = trim.v.v_yy;
    res.v_q = trim.v.v_q;
    res.k_tuned_N_per_m = trim.k_tuned_N_per_m;
    const ElectrodeVoltages V = electrode_voltages(trim.v);
    double vmax = 0;
    for (int k = 0; k < 4; ++k) vmax = std::max({vmax, std::abs(V.Vx[k]), std::abs(V.Vy[k])});
    res.v_max = vmax;
  }
  if (fc == FaultCode::None) return true;
  if (std::isfinite(res.v_max) && res.k_tuned_N_per_m > cfg.trim_margin_N_per_m && res.v_max > cfg.voltage_limit_V)
    return fail(res, Reason::VoltageRange,
                "an electrode needs " + fmt(res.v_max) + " V (limit " + fmt(cfg.voltage_limit_V) + " V)");
  return fail(res, Reason::TrimRefused,
              std::isfinite(res.k_tuned_N_per_m) ? "tuned stiffness " + fmt(res.k_tuned_N_per_m) + " N/m at or below the margin"
                                                 : "no trim keeps the device stable");
}

// Verification: the trimmed device (its true electrodes) deflected and released again,
// identified, its residual mismatch against the runner's limit.
bool verify(const DeviceParams& dev, const RunnerConfig& cfg, double rate, const TrimSolution& trim,
            std::uint64_t noise_seed, DeviceResult& res) {
  try {
    const Record r = record_of(dev, rate, cfg.verify_record_s, cfg.control_rate_Hz, cfg.verify_deflect_m, &trim.v,
                               res.drawn.noise_m, noise_seed + 1);
    const Identified v = identify(r, cfg.nominal.m_kg, trim.k_tuned_N_per_m);
    res.residual_h_rel = std::abs(v.h_N_per_m / v.kn_N_per_m);
  } catch (const std::exception& e) {
    return fail(res, Reason::VerificationFailed, std::string("verification record: ") + e.what());
  }
  if (res.residual_h_rel <= cfg.max_residual_h_rel) return true;
  return fail(res, Reason::VerificationFailed,
              "residual h/kn " + fmt(res.residual_h_rel) + " above " + fmt(cfg.max_residual_h_rel));
}

// OPERATE: Fig. 11 (f), dual stage with the 1 % in-run perturbation, at 300 rad/s.
bool operate(const LotSpec& lot, const DeviceParams& dev, const TrimSolution& trim, DeviceResult& res) {
  const sim::PaperSetup ps;
  sim::ScenarioSpec s;
  s.device = dev;
  s.device.perturb_h_N_per_m = ps.perturb_h_rel * dev.kn_N_per_m;
  s.device.perturb_alpha_rad = deg2rad(ps.perturb_alpha_deg);
  s.rotation = RotationProfile::constant(ps.rate_rad_per_s);
  s.feedforward = trim.v;
  s.feedback = true;
  s.quadrature = QuadratureFeedback::for_decay_rate(dev.m_kg, ps.feedback_rate_per_s, s.u0[0]);
  s.trace_every = 1 << 30;
  const sim::ScenarioResult sr = sim::run_scenario(s);
  if (sr.status != StepStatus::Ok) return fail(res, Reason::AngleError, std::string("operate: ") + gyro::to_string(sr.status));
  res.angle_error_rel = std::abs(sr.phi_end_rad - sr.ideal_end_rad) / std::abs(sr.ideal_end_rad);
  if (res.angle_error_rel <= lot.spec.angle_error_max_rel) return true;
  return fail(res, Reason::AngleError, "angle error " + fmt(100 * res.angle_error_rel) + " % above " +
                                           fmt(100 * lot.spec.angle_error_max_rel) + " %");
}

}  // namespace

DeviceResult run_device(const LotSpec& lot, std::int64_t index) {
  DeviceResult res;
  res.index = index;
  res.drawn = draw_device(lot, index);
  res.id_h_rel = res.id_alpha_deg = res.id_kn_N_per_m = res.id_Q = kNaN;
  res.V_DC = res.v_xx = res.v_yy = res.v_q = res.v_max = res.k_tuned_N_per_m = kNaN;
  res.residual_h_rel = res.angle_error_rel = kNaN;
  if (const std::string why = unphysical(res.drawn); !why.empty()) {
    fail(res, Reason::Unphysical, why);
    return res;
  }
  const DeviceParams dev = true_device(lot, res.drawn);
  const RunnerConfig cfg = runner_config(lot);
  const std::uint64_t noise_seed = stream(lot.seed, index, 1000);
  Identified id;
  TrimSolution trim;
  const double rate = lot.calibration_rate_rad_per_s;
  if (calibrate(dev, cfg, rate, noise_seed, res, id) && trim_step(cfg, id, res, trim) &&
      verify(dev, cfg, rate, trim, noise_seed, res))
    operate(lot, dev, trim, res);
  return res;
}

// ---- rows ---------------------------------------------------------------------------------
namespace {
const char* kColumns =
    "index,h_rel,alpha_deg,Q,damping_mismatch,theta_tau_deg,k3_shift_rel,gap_rel,overlap_rel,noise_m,"
    "id_h_rel,id_alpha_deg,id_kn_N_per_m,id_Q,V_DC,v_xx,v_yy,v_q,v_max,k_tuned_N_per_m,residual_h_rel,"
    "angle_error_rel,pass,reason,why";

std::string num(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  std::ostringstream os;
  os << std::setprecision(10) << v;
  return os.str();
}

std::string clean(std::string s) {  // one CSV cell without quoting
  for (char& c : s)
    if (c == ',' || c == '\n' || c == '\r' || c == '"') c = ';';
  return s;
}

double parse_num(const std::string& s, const std::string& where) {
  if (s == "nan") return kNaN;
  if (s == "inf") return kInfD;
  if (s == "-inf") return -kInfD;
  std::size_t pos = 0;
  double v = 0;
  try {
    v = std::stod(s, &pos);
  } catch (const std::exception&) {
    pos = 0;
  }
  if (pos != s.size() || s.empty()) throw std::runtime_error(where + ": '" + s + "' is not a number");
  return v;
}
}  // namespace

void write_rows_header(std::ostream& os) { os << kColumns << "\n"; }

void write_row(std::ostream& os, const DeviceResult& r) {
  const Drawn& d = r.drawn;
  os << r.index;
  for (double v : {d.h_rel, d.alpha_deg, d.Q, d.damping_mismatch, d.theta_tau_deg, d.k3_shift_rel, d.gap_rel,
                   d.overlap_rel, d.noise_m, r.id_h_rel, r.id_alpha_deg, r.id_kn_N_per_m, r.id_Q, r.V_DC, r.v_xx,
                   r.v_yy, r.v_q, r.v_max, r.k_tuned_N_per_m, r.residual_h_rel, r.angle_error_rel})
    os << "," << num(v);
  os << "," << (r.pass() ? 1 : 0) << "," << to_string(r.reason) << "," << clean(r.why) << "\n";
}

std::vector<DeviceResult> read_rows(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error(path + ": cannot open");
  std::string line;
  if (!std::getline(f, line) || line != kColumns)
    throw std::runtime_error(path + ":1: not a gyro-sim lot rows file (expected the header '" + std::string(kColumns) +
                             "')");
  std::vector<DeviceResult> out;
  for (int ln = 2; std::getline(f, line); ++ln) {
    if (line.empty()) continue;
    std::vector<std::string> c;
    std::stringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');) c.push_back(cell);
    if (!line.empty() && line.back() == ',') c.emplace_back();
    const std::string where = path + ":" + std::to_string(ln);
    if (c.size() != 25) throw std::runtime_error(where + ": " + std::to_string(c.size()) + " cells, not 25");
    DeviceResult r;
    const double idx = parse_num(c[0], where + ": index");
    if (!(idx >= 0) || std::floor(idx) != idx) throw std::runtime_error(where + ": index '" + c[0] + "'");
    r.index = static_cast<std::int64_t>(idx);
    double* f21[] = {&r.drawn.h_rel, &r.drawn.alpha_deg, &r.drawn.Q, &r.drawn.damping_mismatch,
                     &r.drawn.theta_tau_deg, &r.drawn.k3_shift_rel, &r.drawn.gap_rel, &r.drawn.overlap_rel,
                     &r.drawn.noise_m, &r.id_h_rel, &r.id_alpha_deg, &r.id_kn_N_per_m, &r.id_Q, &r.V_DC, &r.v_xx,
                     &r.v_yy, &r.v_q, &r.v_max, &r.k_tuned_N_per_m, &r.residual_h_rel, &r.angle_error_rel};
    for (int i = 0; i < 21; ++i) *f21[i] = parse_num(c[static_cast<std::size_t>(i + 1)], where);
    bool known = false;
    for (Reason rs : kAllReasons)
      if (c[23] == to_string(rs)) { r.reason = rs; known = true; }
    if (!known) throw std::runtime_error(where + ": reason '" + c[23] + "' unknown");
    if ((c[22] == "1") != r.pass()) throw std::runtime_error(where + ": pass '" + c[22] + "' against reason " + c[23]);
    r.why = c[24];
    out.push_back(std::move(r));
  }
  return out;
}

Summary summarize(const LotSpec& lot, const std::vector<DeviceResult>& rows) {
  std::vector<int> seen(static_cast<std::size_t>(lot.devices), 0);
  std::vector<std::int64_t> outside;
  for (const auto& r : rows) {
    if (r.index < 0 || r.index >= lot.devices) outside.push_back(r.index);
    else ++seen[static_cast<std::size_t>(r.index)];
  }
  std::vector<std::int64_t> missing, twice;
  for (std::int64_t i = 0; i < lot.devices; ++i) {
    if (seen[static_cast<std::size_t>(i)] == 0) missing.push_back(i);
    if (seen[static_cast<std::size_t>(i)] > 1) twice.push_back(i);
  }
  if (!missing.empty() || !twice.empty() || !outside.empty()) {
    const auto list = [](const std::vector<std::int64_t>& v) {
      std::string s;
      for (std::size_t i = 0; i < v.size() && i < 10; ++i) {
        if (i) s += ' ';
        s += std::to_string(v[i]);
      }
      if (v.size() > 10) s += " ... (" + std::to_string(v.size()) + ")";
      return s;
    };
    std::vector<std::string> parts;
    if (!missing.empty()) parts.push_back("missing " + list(missing));
    if (!twice.empty()) parts.push_back("more than once " + list(twice));
    if (!outside.empty()) parts.push_back("not in the lot " + list(outside));
    std::string m = "the rows are not the lot's " + std::to_string(lot.devices) + " devices once each: ";
    for (std::size_t i = 0; i < parts.size(); ++i) m += (i ? "; " : "") + parts[i];
    throw std::runtime_error(m);
  }
  Summary s;
  s.devices = lot.devices;
  std::map<Reason, std::int64_t> n;
  for (const auto& r : rows) ++n[r.reason];
  s.passed = n[Reason::Pass];
  for (Reason r : kAllReasons) s.by_reason.emplace_back(r, n[r]);
  const double N = static_cast<double>(s.devices), p = static_cast<double>(s.passed) / N, z = 1.959963984540054;
  s.yield = p;
  const double den = 1 + z * z / N, centre = (p + z * z / (2 * N)) / den;
  const double half = z * std::sqrt(p * (1 - p) / N + z * z / (4 * N * N)) / den;
  s.ci_lo = std::max(0.0, centre - half);
  s.ci_hi = std::min(1.0, centre + half);
  return s;
}

}  // namespace gyro::lot
