// One capture of front-end mode (docs/frontend.md §5, §6), what CALIBRATE and TRIM's
// verification share: StartCapture, the record's transfer over a MessageChannel
// (bus::RecordAssembler, RequestBlocks for what went missing) and its identification on
// the worker thread (IdentificationJob, as in the sample mode).
//
// Phases: Starting (StartCapture sent; the telemetry must show the capture under our
// record id, and reach Transfer by the capture's expected end + capture_start_s, else
// StartCapture again, transfer_retries times) -> Transfer (blocks in, requests out, until
// the assembler is complete or has failed) -> Identify -> Done; or Failed, with a named
// reason (failure_reason()).
//
// Real time: the tick is allocation-free in every phase but Transfer, where the assembler
// allocates as blocks arrive (and a failure names its reason).  The front end holds the
// device at its DC voltages with the loops off then, so those ticks have nothing
// time-critical to do.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "gyro/bus/codec.hpp"
#include "gyro/bus/message_channel.hpp"
#include "gyro/bus/record_transfer.hpp"
#include "gyro/runner/frontend_bus_side.hpp"
#include "gyro/runner/procedure.hpp"
#include "gyro/runner/record_phase.hpp"
#include "gyro/runner/runner_config.hpp"

namespace gyro {

class FeCapture {
 public:
  enum class Phase : std::uint8_t { Idle, Starting, Transfer, Identify, Done, Failed };

  FeCapture(const RunnerConfig& cfg, bus::MessageChannel& channel);

  // Queues SetCaptureTiming and StartCapture(record_id, v_V, axis_rad, record_s); the
  // identification later uses kn_prior (the stiffness the device has at the DC voltages).
  void start(std::uint8_t record_id, double v_V, double axis_rad, double record_s, double kn_prior_N_per_m,
             double t_dev_s, double t_wall_s, FeOutbox& out);
  // Every cycle, in every state: runs the channel and takes its messages (dropped unless
  // a capture is collecting them).  `segments`: an ISO-TP segment arrived this cycle.
  void pump(double t_wall_s, bool segments);
  // One cycle of the capture.  `tm`: the telemetry in use when it is new this cycle (else
  // nullptr).  `finished` when identified, `fault` when failed.
  ProcedureStatus update(const bus::FeTelemetry* tm, double t_dev_s, double t_wall_s, FeOutbox& out);
  void abandon() { phase_ = Phase::Idle; }  // the state was left (a fault, a command)

  Phase phase() const { return phase_; }
  std::uint8_t record_id() const { return id_; }
  const Identified& identified() const { return job_.result(); }
  const Record& record() const { return rec_; }        // once Identify is reached
  const std::string& failure_reason() const { return reason_; }
  const bus::RecordAssembler& assembler() const { return asm_; }
  double capture_V() const { return v_V_; }
  std::uint64_t repeats() const { return repeats_; }  // StartCapture said again, all captures

 private:
  void send_start(FeOutbox& out);
  void fail(FaultCode f, std::string reason);
  ProcedureStatus starting(const bus::FeTelemetry* tm, double t_dev_s, double t_wall_s, FeOutbox& out);
  ProcedureStatus transfer(double t_wall_s, FeOutbox& out);
  ProcedureStatus identify();

  const RunnerConfig& cfg_;
  bus::MessageChannel& ch_;
  Phase phase_ = Phase::Idle;
  std::uint8_t id_ = 0;
  double v_V_ = 0, axis_rad_ = 0, record_s_ = 0, kn_prior_ = 0;
  double sent_dev_s_ = 0;      // device time of the last StartCapture
  int starts_ = 0;             // StartCapture sent for this record
  std::uint64_t repeats_ = 0;
  FaultCode fault_ = FaultCode::None;
  std::string reason_;
  bus::RecordAssembler asm_;
  std::vector<std::uint8_t> msg_;  // one received message (reserved at configure)
  std::uint64_t rx_errors_seen_ = 0;
  Record rec_;
  IdentificationJob job_;
};

}  // namespace gyro
