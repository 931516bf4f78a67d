#include "gyro/runner/frontend_procedures.hpp"

#include <algorithm>
#include <cmath>
#include <exception>

namespace gyro {

using bus::FeCommandCode;

// ---- CALIBRATE --------------------------------------------------------------------------

FeCalibrate::FeCalibrate(const RunnerConfig& cfg, FeCapture& capture) : cfg_(cfg), cap_(capture) {}

ProcedureStatus FeCalibrate::update(const bus::FeTelemetry* tm, double t_dev_s, double t_wall_s, FeOutbox& out) {
  switch (phase_) {
    case Phase::Entry: {
      bias_ = DriveVoltages{};
      bias_.V_DC = cfg_.calibrate_bias_V;
      softening_N_per_m_ = -0.5 * electrostatic_stiffness(cfg_.nominal.el, bias_).trace();
      out.set_mode(bus::FeMode::Hold);
      out.set_dc(bias_);
      double v = 0;
      try {  // once, at the entry; validate() keeps the bias below pull-in, so it holds
        v = capture_deflection_V(cfg_.nominal, bias_, cfg_.deflect_x_m, 0.0);
      } catch (const std::exception&) {
        return {.fault = FaultCode::CaptureFailed};
      }
      cap_.start(id_, v, 0.0, cfg_.record_s, cfg_.nominal.kn_N_per_m - softening_N_per_m_, t_dev_s, t_wall_s, out);
      phase_ = Phase::Capture;
      return {};
    }
    case Phase::Capture: {
      ProcedureStatus st = cap_.update(tm, t_dev_s, t_wall_s, out);
      if (st.finished) {
        // The record rang at the bias: k_n of the suspension is the identified one plus the
        // bias's isotropic softening.  h and alpha are the mechanical ones already.
        id_mech_ = cap_.identified();
        id_mech_.kn_N_per_m += softening_N_per_m_;
        phase_ = Phase::Done;
      }
      return st;
    }
    case Phase::Done: return {};
  }
  return {};
}

// ---- TRIM -------------------------------------------------------------------------------

FeTrim::FeTrim(const RunnerConfig& cfg, FeCapture& capture) : cfg_(cfg), cap_(capture) {}

ProcedureStatus FeTrim::enter(const Identified& id, double t_dev_s, double t_wall_s, FeOutbox& out) {
  ProcedureStatus st;
  st.fault = solve_checked_trim(cfg_, id, trim_);
  if (st.fault != FaultCode::None) return st;
  out.set_dc(trim_.v);
  st.trim_applied = true;
  double v = 0;
  try {
    v = capture_deflection_V(identified_mechanics(cfg_, id), trim_.v, cfg_.verify_deflect_m, 0.0);
  } catch (const std::exception&) {
    st.fault = FaultCode::CaptureFailed;
    return st;
  }
  cap_.start(id_, v, 0.0, cfg_.verify_record_s, trim_.k_tuned_N_per_m, t_dev_s, t_wall_s, out);
  phase_ = Phase::Verify;
  return st;
}

ProcedureStatus FeTrim::update(const bus::FeTelemetry* tm, const Identified& id, double t_dev_s, double t_wall_s,
                               FeOutbox& out) {
  switch (phase_) {
    case Phase::Entry: return enter(id, t_dev_s, t_wall_s, out);
    case Phase::Verify: {
      ProcedureStatus st = cap_.update(tm, t_dev_s, t_wall_s, out);
      if (!st.finished) return st;
      if (!(std::abs(cap_.identified().h_rel()) <= cfg_.max_residual_h_rel)) {
        st.finished = false;
        st.fault = FaultCode::VerificationFailed;
        return st;
      }
      phase_ = Phase::Done;
      return st;
    }
    case Phase::Done: return {};
  }
  return {};
}

// ---- OPERATE ----------------------------------------------------------------------------

FeOperate::FeOperate(const RunnerConfig& cfg)
    : cfg_(cfg),
      angle_({.bandwidth_Hz = cfg.angle_bandwidth_Hz,
              .inner_rate_Hz = cfg.frontend.inner_rate_Hz,
              // the board's tick: a whole number of inner samples (the emulator checks it)
              .tick_samples = static_cast<int>(std::lround(cfg.frontend.inner_rate_Hz / cfg.frontend.loop_rate_Hz)),
              .min_pattern_m2 = 0.05 * cfg.operate_amplitude_m * 0.05 * cfg.operate_amplitude_m,
              .start_pattern_m2 = 0.5 * cfg.operate_amplitude_m * 0.5 * cfg.operate_amplitude_m,
              .reference_frames = cfg.angle_reference_frames,
              // refined from +-H frames (+-10 ms at the default 20): the reference's noise
              // stays in phi for good
              .reference_fit_frames = std::min(cfg.angle_reference_fit_frames, cfg.angle_reference_frames),
              .predict = cfg.angle_predict}),
      est_({.tau_s = cfg.retrim_tau_s,
            .regularization = 0.02,
            .frequency_weight = cfg.retrim_frequency_weight,
            .mean_tau_s = cfg.retrim_mean_tau_s,
            .change_sigma = cfg.retrim_change_sigma}) {}

void FeOperate::reset(const TrimSolution& trim, const Identified& mech) {
  trim_ = trim;
  mech_ = identified_mechanics(cfg_, mech);
  entered_ = false;
  start_dev_s_ = -1;
}

// The entry: the loop settings for the trimmed device, then Run (docs/frontend.md §8).
void FeOperate::enter(FeOutbox& out) {
  const double m = cfg_.nominal.m_kg;
  set_.pll_Hz = tuned_frequency_Hz(trim_.k_tuned_N_per_m, m);
  set_.pll_bandwidth_Hz = cfg_.fe_pll_bandwidth_Hz;
  set_.a_ref_m = cfg_.operate_amplitude_m;
  const double w = 2 * kPi * set_.pll_Hz, G = mean_force_per_volt(cfg_.nominal.el, trim_.v);
  set_.energy = energy_loop_gains(G, m, w, cfg_.fe_energy_crossover_Hz, cfg_.fe_loop_zero_ratio);
  set_.quadrature = quadrature_loop_gains(G, m, w, cfg_.fe_quad_crossover_Hz, cfg_.fe_loop_zero_ratio);
  out.push(FeCommandCode::SetPll, 0, set_.pll_Hz, set_.pll_bandwidth_Hz);
  out.push(FeCommandCode::SetEnergyLoop, 0, set_.a_ref_m, set_.energy.kp, set_.energy.ki);
  out.push(FeCommandCode::SetQuadLoop, 1, 0.0, set_.quadrature.kp, set_.quadrature.ki);
  out.set_mode(bus::FeMode::Run);
  angle_.reset();
  est_.reset();
  use_trim();
  frequency_hold_s_ = cfg_.retrim_frequency_hold_s;  // the PLL starts at its centre
  // retrim_rate_Hz = 0 (the table's "no re-trim"): retrim_every_ 0, and update() never
  // folds; the fit still runs, so the re-trim flag still shows what it would use.
  const double rate_Hz = cfg_.frontend.retrim_rate_Hz;
  retrim_every_ = rate_Hz > 0 ? std::max(1L, std::lround(cfg_.frontend.loop_rate_Hz / rate_Hz)) : 0;
  ticks_ = 0;
  dc_ = ds_ = 0;
  retrim_active_ = false;
  retrims_ = 0;
}

ProcedureStatus FeOperate::update(const bus::FeTelemetry* tm, double dt_s, double t_dev_s, FeOutbox& out) {
  if (!entered_) {
    // The gains come from the trim, which TRIM checked: the functions' refusals (no bias,
    // no force per volt) cannot happen here; caught anyway, as the entry's only throw.
    try {
      enter(out);
    } catch (const std::exception&) {
      return {.fault = FaultCode::TrimRefused};
    }
    entered_ = true;
  }
  if (!tm) return {};
  const bus::AveragedVariables av = bus::averaged_variables(*tm);
  a_m_ = std::sqrt(std::max(0.0, av.E));
  u_Q_ = tm->u_Q_V_per_m;
  const double omega = tm->omega_rad_s > 0 ? tm->omega_rad_s : 2 * kPi * set_.pll_Hz;
  if (angle_.update(av.R, av.S, omega, dt_s) == AngleStatus::First) start_dev_s_ = t_dev_s;
  if (!cfg_.retrim || !(dt_s > 0)) return {};
  // The frequency once the PLL has settled on its latest centre (0: none this frame).
  double omega_fit = 0;
  if (frequency_hold_s_ > 0)
    frequency_hold_s_ -= dt_s;
  else
    omega_fit = tm->omega_rad_s;
  RetrimSample sample{.u_Q_V_per_m = u_Q_, .theta_rad = av.theta_rad, .omega_rad_s = omega_fit};
  if (cfg_.retrim_amplitude_stiffness) {
    const OrbitStiffness k = amplitude_.known(av.theta_rad, a_m_);
    sample.known_along_N_per_m = k.along_N_per_m;
    sample.known_across_N_per_m = k.across_N_per_m;
  }
  retrim_active_ = est_.update(sample, dt_s, retrim_valid(*tm)) == RetrimStatus::Used;
  if (retrim_every_ == 0 || ++ticks_ % retrim_every_ != 0) return {};
  return {.fault = fold(out)};
}

// The effort means a stiffness only while the loop runs unsaturated on a pattern near its
// amplitude.  Not the PLL's lock: Q/E and the rebuilt displacement the loop acts on do not
// depend on the reference's phase, and a fresh mismatch (1 % at 30 deg) unlocks the PLL
// until the re-trim has taken it out.
bool FeOperate::retrim_valid(const bus::FeTelemetry& tm) const {
  return tm.mode == bus::FeMode::Run && !(tm.status & bus::kFeQuadSaturated) && a_m_ >= 0.5 * cfg_.operate_amplitude_m;
}

// At retrim_rate_Hz: the fitted residual into the trim, solved at the same bias (no throw).
FaultCode FeOperate::fold(FeOutbox& out) {
  const double c = est_.c_N_per_m(), s = est_.s_N_per_m();
  if (!(std::hypot(c, s) >= cfg_.retrim_min_h_rel * mech_.kn_N_per_m)) return FaultCode::None;
  DeviceParams m = mech_;
  m.set_xi(m.xi1(), m.xi2() + dc_ + c, m.xi3() + ds_ + s, m.xi4_N_per_m);
  TrimSolution next;
  if (solve_trim_status(m, trim_.v.V_DC, cfg_.trim_margin_N_per_m, next) != TrimStatus::Ok ||
      check_trim(cfg_, next) != FaultCode::None)
    return FaultCode::TrimRefused;
  trim_ = next;
  ++retrims_;
  dc_ += c;
  ds_ += s;
  out.set_dc(trim_.v);
  // v_q's own softening moves the tuned frequency with the trim (a 1 % mismatch at 30 deg
  // on the paper's device: v_q -5.2 -> -6.3 V, 7.6 % lower): the PLL starts again there,
  // or it loses the pattern and the loops act on a displacement rebuilt at the wrong phase.
  const double f = tuned_frequency_Hz(trim_.k_tuned_N_per_m, cfg_.nominal.m_kg);
  if (std::abs(f / set_.pll_Hz - 1) > 1e-4) {
    set_.pll_Hz = f;
    out.push(FeCommandCode::SetPll, 0, set_.pll_Hz, set_.pll_bandwidth_Hz);
    frequency_hold_s_ = cfg_.retrim_frequency_hold_s;
  }
  // The loop's integral held the effort the new trim now supplies: start it again with
  // the trim (its command resets it), rather than let it pull the other way while it
  // unwinds.
  if (cfg_.retrim_reset_quad) out.push(FeCommandCode::SetQuadLoop, 1, 0.0, set_.quadrature.kp, set_.quadrature.ki);
  est_.moved_into_trim(c, s, cfg_.retrim_hold_s);
  use_trim();
  return FaultCode::None;
}

// Everything the fit takes from the trim in use, after every trim change.  Real-time safe.
void FeOperate::use_trim() {
  est_.set_force_map(feedback_force_map(cfg_.nominal.el, trim_.v));
  est_.set_reference(trim_.k_tuned_N_per_m, cfg_.nominal.m_kg);
  amplitude_.set(cfg_.nominal.el, electrode_voltages(trim_.v), cfg_.operate_amplitude_m);
}

AngleRateReport FeOperate::report() const {
  AngleRateReport r;
  if (angle_.started()) r.flags |= bus::kAngleRateValid;
  if (retrim_active_) r.flags |= bus::kAngleRateRetrim;
  r.phi_rad = angle_.phi_rad();
  r.rate_rad_s = angle_.rate_rad_s();
  r.age_s = angle_.age_s();
  return r;
}

}  // namespace gyro
