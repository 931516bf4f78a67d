#include "gyro/runner/runner_config.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <optional>
#include <stdexcept>

#include <toml++/toml.h>

namespace gyro {

namespace {
// The keys of front-end mode (docs/frontend.md §8).
void frontend_keys(params::Table<RunnerConfig>& t) {
  using R = RunnerConfig;
  using params::nonneg;
  using params::positive;
  t.real("calibrate_bias_V", &R::calibrate_bias_V, "V", nonneg(),
         "front end: CALIBRATE's DC bias on every electrode (its softening is added back to k_n)");
  t.real("transfer_gap_s", &R::transfer_gap_s, "s", positive(),
         "front end: no record segment for this long: ask for the missing blocks");
  t.integer<int>("transfer_retries", &R::transfer_retries, "", params::between(0, 100),
                 "front end: request rounds (and StartCapture repeats) before the calibration fails");
  t.real("capture_start_s", &R::capture_start_s, "s", positive(),
         "front end: the capture must show in the telemetry within this (device s), else StartCapture again");
  t.real("fe_energy_crossover_Hz", &R::fe_energy_crossover_Hz, "Hz", positive(), "front end: energy loop crossover");
  t.real("fe_quad_crossover_Hz", &R::fe_quad_crossover_Hz, "Hz", positive(), "front end: quadrature loop crossover");
  t.real("fe_loop_zero_ratio", &R::fe_loop_zero_ratio, "1", positive(),
         "front end: the loops' PI zero at crossover / this");
  t.real("fe_pll_bandwidth_Hz", &R::fe_pll_bandwidth_Hz, "Hz", positive(), "front end: the PLL's bandwidth");
  t.real("angle_bandwidth_Hz", &R::angle_bandwidth_Hz, "Hz", positive(),
         "front end: the angle and rate tracker's bandwidth (noise against lag on a changing rate)");
  t.integer<int>("angle_reference_frames", &R::angle_reference_frames, "frames", params::between(0, 100000),
                 "front end: frames the angle is tracked before phi's reference (its noise stays in phi)");
  t.integer<int>("angle_reference_fit_frames", &R::angle_reference_fit_frames, "frames", params::between(0, 64),
                 "front end: this many frames after it, phi's reference is refined from the raw angles of as many "
                 "frames either side (at most angle_reference_frames; 0: not refined)");
  t.flag("angle_predict", &R::angle_predict,
         "front end: AngleRate's phi and rate predicted to the answered telemetry's tick end (true), or at the "
         "instant the telemetry's averages describe, age_us before it (false: nothing extrapolated)");
  t.flag("retrim", &R::retrim, "front end: OPERATE moves the fitted mismatch into the trim");
  t.real("retrim_tau_s", &R::retrim_tau_s, "s", positive(), "front end: time constant of the re-trim fit");
  t.real("retrim_hold_s", &R::retrim_hold_s, "s", nonneg(),
         "front end: quadrature efforts not used this long after a re-trim");
  t.real("retrim_min_h_rel", &R::retrim_min_h_rel, "1", nonneg(), "front end: smaller re-trim corrections are not sent");
  t.real("retrim_frequency_weight", &R::retrim_frequency_weight, "1", nonneg(),
         "front end: the pattern's frequency as the re-trim fit's second measurement, one sample's weight against "
         "one quadrature effort's (0: the effort alone)");
  t.real("retrim_mean_tau_s", &R::retrim_mean_tau_s, "s", positive(),
         "front end: time constant of the re-trim's mean stiffness offset (the frequency's reference error)");
  t.real("retrim_frequency_hold_s", &R::retrim_frequency_hold_s, "s", nonneg(),
         "front end: the frequency is not used this long after a new PLL centre");
  t.real("retrim_change_sigma", &R::retrim_change_sigma, "1", nonneg(),
         "front end: the re-trim fit starts afresh when the mean of 4 innovations leaves this many standard errors "
         "(a sudden mismatch change; 0: never)");
  t.flag("retrim_amplitude_stiffness", &R::retrim_amplitude_stiffness,
         "front end: the re-trim takes the electrodes' stiffening at the pattern's amplitude (which turns with "
         "the pattern) off the frequency and the quadrature effort");
  t.flag("retrim_reset_quad", &R::retrim_reset_quad,
         "front end: each re-trim sends SetQuadLoop again, so the loop's integral does not pull against the new trim");
  t.real("fe_safe_every_s", &R::fe_safe_every_s, "s", positive(), "front end: IDLE/FAULT send SetMode Safe this often");
  t.rule([](const RunnerConfig& c, const params::Check& check) {
    // The bias softens the device isotropically by 4 eps0 t g V^2 / d^3: it must leave
    // more than the trim margin, or the calibration itself would pull the mass in.
    const ElectrodeGeometry& el = c.nominal.el;
    const double soft = 4 * el.eps0_F_per_m * el.t_m * el.g_m / (el.d_m * el.d_m * el.d_m) * c.calibrate_bias_V *
                        c.calibrate_bias_V;
    if (!(soft < c.nominal.kn_N_per_m - c.trim_margin_N_per_m))
      check.fail("calibrate_bias_V", "softens the device by " + std::to_string(soft) +
                                         " N/m, more than k_n - trim_margin_N_per_m leaves");
  });
}
}  // namespace

const params::Table<RunnerConfig>& runner_table() {
  static const auto t = [] {
    params::Table<RunnerConfig> t("runner", "gyro-rt: calibration, trim and operation of the device over the bus");
    using R = RunnerConfig;
    using params::nonneg;
    using params::positive;
    t.integer<std::size_t>("node", &R::node, "", params::between(0, 999999), "this node's index in bus.udp_ports");
    t.real("noise_m", &R::noise_m, "m", positive(), "expected sensor noise (estimator)");
    t.real("voltage_limit_V", &R::voltage_limit_V, "V", positive(), "no electrode is ever commanded beyond this");
    // A margin <= 0 would let a trim leave the tuned stiffness at or below zero (pull-in).
    t.real("trim_margin_N_per_m", &R::trim_margin_N_per_m, "N/m", positive(), "refuse trims leaving less tuned stiffness");
    t.real("sample_deadline_s", &R::sample_deadline_s, "s", positive(), "no valid sample for this long: FAULT");
    t.real("lockstep_retry_s", &R::lockstep_retry_s, "s", nonneg(),
           "lockstep: no new sample this long after our drive: send it again (0: never)");
    t.real("settle_s", &R::settle_s, "s", nonneg(), "calibration: at 0 V before anything (front-end offset)");
    t.real("deflect_x_m", &R::deflect_x_m, "m", positive(), "calibration: deflect-and-release amplitude");
    t.real("ramp_s", &R::ramp_s, "s", positive(), "calibration: quasi-static ramp of the deflecting force");
    t.real("record_s", &R::record_s, "s", positive(), "identification record (alpha std ~ T^-1/2, f ~ T^-3/2)");
    t.real("verify_deflect_m", &R::verify_deflect_m, "m", positive(), "verification deflection after the trim");
    t.real("verify_record_s", &R::verify_record_s, "s", positive(), "verification record");
    t.real("max_residual_h_rel", &R::max_residual_h_rel, "1", positive(), "verification: worse residual h/kn: FAULT");
    t.real("operate_amplitude_m", &R::operate_amplitude_m, "m", positive(), "operate: pattern amplitude");
    t.real("quiet_s", &R::quiet_s, "s", nonneg(), "operate: damp residual motion this long before exciting the pattern");
    t.real("quiet_rate_per_s", &R::quiet_rate_per_s, "1/s", nonneg(), "... at this velocity-feedback decay rate");
    t.real("energy_rate_per_s", &R::energy_rate_per_s, "1/s", nonneg(), "amplitude loop (eq. 28, sign corrected); 0: off");
    t.real("estimator_accel_noise_m_per_s2", &R::estimator_accel_noise_m_per_s2, "m/s^2", positive(),
           "estimator process noise: too low biases P under rotation, too high passes sensor noise on");
    t.real("feedback_rate_per_s", &R::feedback_rate_per_s, "1/s", positive(), "quadrature loop: ellipticity decay rate");
    t.real("quadrature_integral_rate_per_s", &R::quadrature_integral_rate_per_s, "1/s", nonneg(),
           "quadrature loop's integral term (cancels a frequency split's drag; damping sqrt(feedback_rate_per_s / (4 this))); 0: off");
    t.real("angle_window_s", &R::angle_window_s, "s", positive(),
           "angle read-out: demodulation window; AngleOutput refers to its centre, half of it back");
    t.real("v_feedback_max_V", &R::v_feedback_max_V, "V", positive(), "largest quadrature feedback voltage");
    t.flag("auto_operate", &R::auto_operate, "TRIM done: OPERATE without a command");
    t.integer<int>("status_every", &R::status_every, "periods", params::between(1, 1e9), "periods between Status frames (and on change)");
    t.integer<int>("angle_every", &R::angle_every, "periods", params::between(1, 1e9), "periods between AngleOutput frames");
    frontend_keys(t);
    t.rule([](const RunnerConfig& c, const params::Check& check) {
      // Checked before any cast: a huge record_s * rate as size_t is UB (and no record fits).
      const double rec = std::ceil(std::max(c.record_s, c.verify_record_s) * c.control_rate_Hz);
      if (!(rec >= 0 && rec <= 1e8))
        check.fail(c.record_s >= c.verify_record_s ? "record_s" : "verify_record_s",
                   "times loop.control_rate_Hz must be at most 1e8 samples");
      const double win = c.angle_window_s * c.control_rate_Hz;
      if (!(win >= 1 && win <= 1e7)) check.fail("angle_window_s", "times loop.control_rate_Hz must be 1 to 1e7 samples");
    });
    return t;
  }();
  return t;
}

void validate(const RunnerConfig& cfg) {
  cfg.nominal.validate();
  if (!(cfg.control_rate_Hz > 0 && std::isfinite(cfg.control_rate_Hz)))
    throw std::invalid_argument("loop.control_rate_Hz: must be finite and > 0");
  runner_table().validate(cfg);
  bus::frontend_table().validate(cfg.frontend);
}

std::vector<const params::TableBase*> runner_tables() {
  auto t = model_tables();
  t.push_back(&bus::bus_table());
  t.push_back(&bus::loop_table());
  t.push_back(&bus::frontend_table());
  t.push_back(&runner_table());
  return t;
}

namespace {
// The emulator's DeviceTruth rate for the bus budget: [emulator] truth_every (ticks per
// frame, 0: never) when the file or a --set has it (the last --set wins, as for the
// emulator), else docs/frontend.md §7's 100 Hz.  Read raw: the [emulator] table is the
// emulator's, the runner only looks (the emulator validates the value).
double truth_rate_Hz(const params::Document& doc, const bus::FrontEndLinkConfig& fe) {
  std::optional<std::int64_t> every = doc.root()["emulator"]["truth_every"].value<std::int64_t>();
  for (const params::Override& o : doc.overrides()) {
    if (o.table != "emulator" || o.key != "truth_every") continue;
    char* end = nullptr;
    const long long v = std::strtoll(o.value.c_str(), &end, 10);
    if (end != o.value.c_str() && *end == '\0') every = v;
  }
  if (!every) return 100.0;
  return *every > 0 ? fe.loop_rate_Hz / static_cast<double>(*every) : 0.0;
}
}  // namespace

RunnerSetup read_runner_setup(const params::Document& doc) {
  RunnerSetup s;
  const ModelConfig mc = read_model_config(doc);
  RunnerConfig& rc = s.runner;
  rc.nominal = mc.device;
  // The runner knows the nominal device only: its anisoelasticity is what it measures.
  rc.nominal.h_N_per_m = 0;
  rc.nominal.alpha_rad = 0;
  rc.nominal.perturb_h_N_per_m = 0;
  s.bus = bus::read_bus_config(doc);
  s.loop = bus::read_loop_config(doc);
  s.frontend = bus::read_frontend_config(doc);
  rc.frontend = s.frontend;
  s.truth_rate_Hz = truth_rate_Hz(doc, s.frontend);
  rc.control_rate_Hz = s.loop.control_rate_Hz;
  rc.lockstep = s.loop.lockstep();
  doc.read(runner_table(), rc);  // after the loop: its rules use the control rate
  if (s.bus.transport == "udp" && rc.node >= s.bus.udp_ports.size())
    throw ConfigError(doc.where("runner", "node") + ": runner.node: must index bus.udp_ports (" +
                      std::to_string(s.bus.udp_ports.size()) + " ports, got " + std::to_string(rc.node) + ")");
  return s;
}

namespace {
RunnerSetup read_checked(const params::Document& doc) {
  std::set<std::string> tables = kRunnerSkips;
  for (const auto* t : runner_tables()) tables.insert(t->name());
  doc.check_tables(tables);
  return read_runner_setup(doc);
}
}  // namespace

RunnerSetup parse_runner_setup(const std::string& text, const std::string& source,
                               const std::vector<params::Override>& overrides) {
  return read_checked(params::Document(text, source, overrides));
}

RunnerSetup load_runner_setup(const std::string& path, const std::vector<params::Override>& overrides) {
  return read_checked(params::Document::load(path, overrides));
}

}  // namespace gyro
