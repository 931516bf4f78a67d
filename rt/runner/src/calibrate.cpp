#include "gyro/runner/calibrate.hpp"

#include <algorithm>
#include <cmath>

namespace gyro {

namespace {
// Static balance of the pull of x1 and x2 at deflection x0: kn x0 = eps0 t g V^2 / (d - x0)^2.
double holding_V2(const RunnerConfig& cfg) {
  const auto& el = cfg.nominal.el;
  const double x0 = cfg.deflect_x_m, d = el.d_m;
  return cfg.nominal.kn_N_per_m * x0 * (d - x0) * (d - x0) / (el.eps0_F_per_m * el.t_m * el.g_m);
}
}  // namespace

Calibrate::Calibrate(const RunnerConfig& cfg)
    : cfg_(cfg),
      V2_full_(holding_V2(cfg)),
      ramp_(cfg.ramp_s, cfg.control_rate_Hz),
      record_(cfg.record_s, cfg.control_rate_Hz) {}

void Calibrate::reset() {
  clock_.enter(Phase::Settle);
  acc_.setZero();
}

ProcedureStatus Calibrate::update(const Eigen::Vector2d& q_raw_m, Eigen::Vector2d& offset_m,
                                  bus::DriveVoltages& drive, RunnerCounters& n) {
  ProcedureStatus st;
  clock_.begin_period();
  switch (clock_.phase()) {
    case Phase::Settle: settle(q_raw_m, offset_m, drive); break;
    case Phase::Deflect: deflect(drive, n); break;
    case Phase::Record:
      drive_safe(drive);
      drive.mode = bus::DriveMode::Free;  // 0 V: the device rings down freely
      if (record_.add(q_raw_m - offset_m)) {
        st.recorded = true;
        job_.start(record_.record(), cfg_.nominal.m_kg, cfg_.nominal.kn_N_per_m);
        clock_.enter(Phase::Identify);
      }
      break;
    case Phase::Identify:
      drive_safe(drive);
      switch (job_.poll(cfg_.lockstep, st.waited_for_identification)) {
        case IdentificationJob::Poll::Pending: break;
        case IdentificationJob::Poll::Ready: st.identified = st.finished = true; break;
        case IdentificationJob::Poll::Failed: st.fault = FaultCode::IdentificationFailed; break;
      }
      break;
  }
  clock_.end_period();
  return st;
}

// At 0 V for settle_s: the mean of the front end's reading is its zero.
void Calibrate::settle(const Eigen::Vector2d& q_raw_m, Eigen::Vector2d& offset_m, bus::DriveVoltages& drive) {
  drive_safe(drive);
  acc_ += q_raw_m;
  const long k = clock_.n() + 1;
  if (k >= periods(cfg_.settle_s, cfg_.control_rate_Hz)) {
    offset_m = acc_ / static_cast<double>(k);
    clock_.enter(Phase::Deflect);
  }
}

// V^2 linear in time, so the force of x1, x2 rises linearly and the mass follows it.
void Calibrate::deflect(bus::DriveVoltages& drive, RunnerCounters& n) {
  const double Vk = std::sqrt(V2_full_ * ramp_.fraction(clock_.n()));
  drive.V.fill(0.0);
  drive.V[0] = drive.V[1] = std::min(Vk, cfg_.voltage_limit_V);
  if (Vk > cfg_.voltage_limit_V) ++n.voltage_clamps;
  drive.mode = bus::DriveMode::Excite;
  if (ramp_.released(clock_.n())) {
    record_.start();
    drive_safe(drive);  // release
    clock_.enter(Phase::Record);
  }
}

}  // namespace gyro
