#include "studies.hpp"

#include <random>
#include <stdexcept>

namespace gyro::sim {

namespace {

// The chosen integrator as one advance(): the studies' loops do not care which.
class Stepper {
 public:
  Stepper(Integration how, IntegratorOptions io) : how_(how), rkf_(io) {}
  StepStatus advance(const Plant& plant, State& u, double t0, double dt, const PlantInput& in) {
    return how_ == Integration::Rkf78 ? rkf_.advance(plant, u, t0, dt, in) : exp_.advance(plant, u, t0, dt, in);
  }
  long steps() const { return how_ == Integration::Rkf78 ? rkf_.steps() : exp_.steps(); }

 private:
  Integration how_;
  Integrator rkf_;
  ExponentialIntegrator exp_;
};

}  // namespace

Record simulate_record(const DeviceParams& p, const RecordSpec& spec, IntegratorOptions io) {
  Plant plant(p, spec.rate_rad_per_s != 0 ? RotationProfile::constant(spec.rate_rad_per_s) : RotationProfile{},
              {.full_kinematics = true, .electrostatics = spec.electrostatics});
  Stepper integ(spec.integration, io);
  const auto n = static_cast<std::size_t>(std::llround(spec.T_s * spec.fs_Hz)) + 1;
  const double dt = 1.0 / spec.fs_Hz;
  Record r;
  r.fs_Hz = spec.fs_Hz;
  r.x_m.reserve(n);
  r.y_m.reserve(n);
  State u = spec.u0;
  PlantInput in;
  in.V = electrode_voltages(spec.bias);
  for (std::size_t k = 0; k < n; ++k) {
    r.x_m.push_back(u[0]);
    r.y_m.push_back(u[1]);
    if (spec.energy) {
      in.F_ext_N = spec.energy->force(u, p.m_kg);
      r.F_N.push_back(in.F_ext_N);
    }
    if (k + 1 < n) {
      const StepStatus st = integ.advance(plant, u, static_cast<double>(k) * dt, dt, in);
      if (st != StepStatus::Ok) throw std::runtime_error(std::string("record: ") + to_string(st));
    }
  }
  return r;
}

void add_white_noise(Record& r, double sigma, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> nd(0.0, sigma);
  for (auto& v : r.x_m) v += nd(rng);
  for (auto& v : r.y_m) v += nd(rng);
}

const char* case_name(Case c) {
  static const char* n[] = {"a", "b", "c", "d", "e", "f"};
  return n[static_cast<int>(c)];
}
const char* case_title(Case c) {
  switch (c) {
    case Case::a: return "no imperfection";
    case Case::b: return "10 %/10 deg, uncompensated";
    case Case::c: return "feedback only";
    case Case::d: return "feedforward only";
    case Case::e: return "feedforward + 1 % in-run perturbation";
    case Case::f: return "dual stage + 1 % in-run perturbation";
  }
  return "?";
}

ScenarioResult run_scenario(const ScenarioSpec& s, IntegratorOptions io) {
  Plant plant(s.device, s.rotation);
  Stepper integ(s.integration, io);
  DualStageController ctl({.el = s.device.el, .feedforward = s.feedforward, .feedback = s.feedback,
                           .quadrature = s.quadrature, .v_feedback_max_V = s.v_feedback_max_V});
  // Readout at the frequency the device actually has: sqrt(trace(K)/2m) with the bias.
  DeviceParams nominal = s.device;
  nominal.perturb_h_N_per_m = 0;
  const Eigen::Matrix2d K = nominal.K() + electrostatic_stiffness(s.device.el, s.feedforward);
  ScenarioResult res;
  res.omega_eff = std::sqrt(0.5 * K.trace() / s.device.m_kg);
  const double dt = 1.0 / s.control_rate_Hz;
  const auto n = static_cast<long>(std::llround(s.T_s * s.control_rate_Hz));
  State u = s.u0;
  PatternAngleTracker phi;
  PlantInput in;
  for (long k = 0; k <= n; ++k) {
    const double t = static_cast<double>(k) * dt;
    const Orbit o = orbit(u, res.omega_eff);
    phi.update(o.phi_rad);
    res.max_abs_b_m = std::max(res.max_abs_b_m, std::abs(o.b_m));
    if (k % s.trace_every == 0 || k == n) {
      res.trace.t_s.push_back(t);
      res.trace.x_m.push_back(u[0]);
      res.trace.y_m.push_back(u[1]);
      res.trace.phi_rad.push_back(phi.value());
      res.trace.ideal_rad.push_back(s.rotation.ideal_angle(t));
      res.trace.b_m.push_back(o.b_m);
    }
    if (k == n) break;
    DriveVoltages v;
    ctl.update(u, v);
    in.V = electrode_voltages(v);
    res.status = integ.advance(plant, u, t, dt, in);
    if (res.status != StepStatus::Ok) break;
  }
  res.phi_end_rad = phi.value();
  res.ideal_end_rad = s.rotation.ideal_angle(s.T_s);
  res.integrator_steps = integ.steps();
  return res;
}

ScenarioSpec fig11_case(Case c, const PaperSetup& ps, const TrimSolution& trim) {
  ScenarioSpec s;
  DeviceParams& p = s.device;
  if (c != Case::a) {
    p.h_N_per_m = ps.h_rel * p.kn_N_per_m;
    p.alpha_rad = deg2rad(ps.alpha_deg);
  }
  if (c == Case::e || c == Case::f) {
    p.perturb_h_N_per_m = ps.perturb_h_rel * p.kn_N_per_m;
    p.perturb_alpha_rad = deg2rad(ps.perturb_alpha_deg);
  }
  s.rotation = RotationProfile::constant(ps.rate_rad_per_s);
  // The bias is the same in every case (the paper keeps 4.20 V throughout).
  s.feedforward = DriveVoltages{.V_DC = trim.v.V_DC};
  if (c == Case::d || c == Case::e || c == Case::f) s.feedforward = trim.v;
  s.feedback = (c == Case::c || c == Case::f);
  s.quadrature = QuadratureFeedback::for_decay_rate(p.m_kg, ps.feedback_rate_per_s, s.u0[0]);
  return s;
}

}  // namespace gyro::sim
