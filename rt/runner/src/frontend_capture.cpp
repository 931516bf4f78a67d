#include "gyro/runner/frontend_capture.hpp"

#include <cstdio>
#include <utility>

#include "gyro/runner/deflect_ramp.hpp"

namespace gyro {

using bus::CapturePhase;
using bus::FeCommandCode;

namespace {
bus::RecordAssemblerConfig assembler_config(const RunnerConfig& cfg) {
  bus::RecordAssemblerConfig a;
  a.gap_s = cfg.transfer_gap_s;
  a.retries = cfg.transfer_retries;
  return a;
}
}  // namespace

FeCapture::FeCapture(const RunnerConfig& cfg, bus::MessageChannel& channel)
    : cfg_(cfg), ch_(channel), asm_(assembler_config(cfg)) {
  msg_.reserve(cfg.frontend.block_bytes + bus::kBlockOverheadBytes + 64);
  reason_.reserve(256);
}

void FeCapture::start(std::uint8_t record_id, double v_V, double axis_rad, double record_s, double kn_prior,
                      double t_dev_s, double t_wall_s, FeOutbox& out) {
  id_ = record_id;
  v_V_ = v_V;
  axis_rad_ = axis_rad;
  record_s_ = record_s;
  kn_prior_ = kn_prior;
  starts_ = 0;
  fault_ = FaultCode::None;
  reason_.clear();
  sent_dev_s_ = t_dev_s;
  asm_.start(record_id, t_wall_s);  // blocks may come before the telemetry says Transfer
  send_start(out);
  phase_ = Phase::Starting;
}

void FeCapture::send_start(FeOutbox& out) {
  out.push(FeCommandCode::SetCaptureTiming, 0, cfg_.settle_s, cfg_.ramp_s, DeflectRamp::kHoldBeforeRelease_s);
  out.push(FeCommandCode::StartCapture, id_, v_V_, axis_rad_, record_s_);
  ++starts_;
}

void FeCapture::fail(FaultCode f, std::string reason) {
  fault_ = f;
  reason_ = std::move(reason);
  phase_ = Phase::Failed;
}

void FeCapture::pump(double t_wall_s, bool segments) {
  ch_.poll(t_wall_s);
  const std::uint64_t errs = ch_.stats().receive_errors;
  if (errs != rx_errors_seen_) {
    rx_errors_seen_ = errs;
    if (asm_.collecting()) asm_.note_link_error(ch_.last_error());
  }
  if (segments && asm_.collecting()) asm_.note_activity(t_wall_s);
  while (ch_.receive_message(msg_, std::chrono::nanoseconds(0)) == bus::MsgStatus::Ok)
    if (asm_.collecting()) asm_.on_message(msg_, t_wall_s);
}

ProcedureStatus FeCapture::update(const bus::FeTelemetry* tm, double t_dev_s, double t_wall_s, FeOutbox& out) {
  switch (phase_) {
    case Phase::Idle:
    case Phase::Done: return {};
    case Phase::Failed: return {.fault = fault_};
    case Phase::Starting: return starting(tm, t_dev_s, t_wall_s, out);
    case Phase::Transfer: return transfer(t_wall_s, out);
    case Phase::Identify: return identify();
  }
  return {};
}

// Until the front end says the record is going out (or a block arrives): the capture
// takes settle + ramp + hold + record; past that by capture_start_s, say it again.
ProcedureStatus FeCapture::starting(const bus::FeTelemetry* tm, double t_dev_s, double t_wall_s, FeOutbox& out) {
  const bool ours = tm && tm->record_id == id_;
  if ((ours && (tm->capture == CapturePhase::Transfer || (tm->status & bus::kFeRecordReady))) ||
      asm_.blocks_received() > 0) {
    asm_.note_activity(t_wall_s);  // the gap timer starts with the transfer
    phase_ = Phase::Transfer;
    return transfer(t_wall_s, out);
  }
  const double expected_s =
      cfg_.settle_s + cfg_.ramp_s + DeflectRamp::kHoldBeforeRelease_s + record_s_ + cfg_.capture_start_s;
  if (t_dev_s - sent_dev_s_ > expected_s) {
    if (starts_ > cfg_.transfer_retries) {
      char why[160];
      std::snprintf(why, sizeof why, "record %u: the front end did not run the capture after %d StartCapture",
                    static_cast<unsigned>(id_), starts_);
      fail(FaultCode::CaptureFailed, why);
      return {.fault = fault_};
    }
    sent_dev_s_ = t_dev_s;
    asm_.start(id_, t_wall_s);
    send_start(out);
    ++repeats_;
  }
  return {};
}

ProcedureStatus FeCapture::transfer(double t_wall_s, FeOutbox& out) {
  std::uint16_t first = 0, count = 0;
  while (out.n < FeOutbox::kMaxCommands && asm_.next_request(t_wall_s, first, count))
    out.push(FeCommandCode::RequestBlocks, id_, first, count);
  if (asm_.failed()) {
    fail(FaultCode::TransferFailed, asm_.failure_reason());
    return {.fault = fault_};
  }
  if (!asm_.complete()) return {};
  rec_.fs_Hz = asm_.header().fs_Hz;
  rec_.x_m = asm_.x_m();
  rec_.y_m = asm_.y_m();
  rec_.F_N.clear();
  ProcedureStatus st;
  st.recorded = true;
  try {
    rec_.validate();
  } catch (const std::exception& e) {
    fail(FaultCode::TransferFailed, "record " + std::to_string(id_) + ": " + e.what());
    st.fault = fault_;
    return st;
  }
  job_.start(rec_, cfg_.nominal.m_kg, kn_prior_);
  phase_ = Phase::Identify;
  return st;
}

ProcedureStatus FeCapture::identify() {
  ProcedureStatus st;
  switch (job_.poll(cfg_.lockstep, st.waited_for_identification)) {
    case IdentificationJob::Poll::Pending: break;
    case IdentificationJob::Poll::Ready:
      st.identified = st.finished = true;
      phase_ = Phase::Done;
      break;
    case IdentificationJob::Poll::Failed:
      fail(FaultCode::IdentificationFailed, "record " + std::to_string(id_) + ": the identification did not converge");
      st.fault = fault_;
      break;
  }
  return st;
}

}  // namespace gyro
