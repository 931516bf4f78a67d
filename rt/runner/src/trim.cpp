#include "gyro/runner/trim.hpp"

#include <algorithm>
#include <cmath>
#include <exception>

namespace gyro {

Trim::Trim(const RunnerConfig& cfg)
    : cfg_(cfg), ramp_(cfg.ramp_s, cfg.control_rate_Hz), record_(cfg.verify_record_s, cfg.control_rate_Hz) {}

void Trim::reset() { clock_.enter(Phase::Settle); }

ProcedureStatus Trim::update(const Eigen::Vector2d& q_m, const Identified& id, bus::DriveVoltages& drive,
                             RunnerCounters& n) {
  ProcedureStatus st;
  clock_.begin_period();
  switch (clock_.phase()) {
    case Phase::Settle:
      if (clock_.n() == 0) {
        st.fault = solve_checked_trim(cfg_, id, trim_);
        if (st.fault != FaultCode::None) return st;
        st.trim_applied = true;
      }
      hold(drive, n);
      if (clock_.n() + 1 >= periods(cfg_.settle_s, cfg_.control_rate_Hz)) clock_.enter(Phase::Deflect);
      break;
    case Phase::Deflect: deflect(drive, n); break;
    case Phase::Record:
      hold(drive, n);
      if (record_.add(q_m)) {
        job_.start(record_.record(), cfg_.nominal.m_kg, trim_.k_tuned_N_per_m);
        clock_.enter(Phase::Identify);
      }
      break;
    case Phase::Identify:
      hold(drive, n);
      switch (job_.poll(cfg_.lockstep, st.waited_for_identification)) {
        case IdentificationJob::Poll::Pending: break;
        case IdentificationJob::Poll::Failed: st.fault = FaultCode::IdentificationFailed; break;
        case IdentificationJob::Poll::Ready:
          st.identified = true;  // reported even when it fails the check below
          if (!(std::abs(job_.result().h_rel()) <= cfg_.max_residual_h_rel)) {
            st.fault = FaultCode::VerificationFailed;
            break;
          }
          st.finished = true;
          clock_.enter(Phase::Done);
          break;
      }
      break;
    case Phase::Done: hold(drive, n); break;
  }
  clock_.end_period();
  return st;
}

DeviceParams identified_mechanics(const RunnerConfig& cfg, const Identified& id) {
  DeviceParams mech = cfg.nominal;
  mech.kn_N_per_m = id.kn_N_per_m;
  mech.h_N_per_m = id.h_N_per_m;
  mech.alpha_rad = id.alpha_rad;
  return mech;
}

FaultCode check_trim(const RunnerConfig& cfg, const TrimSolution& t) {
  // The solver refuses k_tuned <= margin; never apply one that slipped through.
  if (!(t.k_tuned_N_per_m > cfg.trim_margin_N_per_m)) return FaultCode::TrimRefused;
  // A trim the electrodes cannot carry within the limit would be applied clipped, i.e.
  // wrong: refuse it rather than drive a mis-trimmed device.
  const ElectrodeVoltages V = electrode_voltages(t.v);
  double vmax = 0;
  for (int k = 0; k < 4; ++k) vmax = std::max({vmax, std::abs(V.Vx[k]), std::abs(V.Vy[k])});
  return vmax > cfg.voltage_limit_V || !std::isfinite(vmax) ? FaultCode::TrimRefused : FaultCode::None;
}

// The solver throws when it refuses (k_tuned <= margin, no real solution): that is the
// library's interface, caught here once at the state's entry, never in the periods after.
FaultCode solve_checked_trim(const RunnerConfig& cfg, const Identified& id, TrimSolution& out) {
  try {
    out = solve_optimal_trim(identified_mechanics(cfg, id), cfg.trim_margin_N_per_m);
  } catch (const std::exception&) {
    return FaultCode::TrimRefused;
  }
  return check_trim(cfg, out);  // kept (for reports) even when refused
}

// Deflect along x with the feedback voltage (linear at rest) on top of the trim.
void Trim::deflect(bus::DriveVoltages& drive, RunnerCounters& n) {
  const double F = trim_.k_tuned_N_per_m * cfg_.verify_deflect_m * ramp_.fraction(clock_.n());
  DriveVoltages v = trim_.v;
  force_to_feedback_voltages(cfg_.nominal.el, trim_.v, Eigen::Vector2d(F, 0), v.v_x, v.v_y);
  drive_voltages(drive, v, cfg_.voltage_limit_V, bus::DriveMode::Excite, n.voltage_clamps);
  if (ramp_.released(clock_.n())) {
    record_.start();
    hold(drive, n);  // release
    clock_.enter(Phase::Record);
  }
}

}  // namespace gyro
