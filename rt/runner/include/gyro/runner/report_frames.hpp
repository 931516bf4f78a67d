// The frames a runner reports itself with, in either mode: Status (on a change of state and
// every status_every periods) and IdentifiedParams (after each identification).  Also the
// one place that encodes and sends a runner frame and counts the outcome.
// Real-time safe: no allocation, no exceptions.
#pragma once

#include "gyro/bus/codec.hpp"
#include "gyro/bus/transport.hpp"
#include "gyro/identification/identification.hpp"
#include "gyro/runner/runner_config.hpp"
#include "gyro/runner/runner_status.hpp"

namespace gyro {

class ReportFrames {
 public:
  // `n` is the runner's counter block (frames_sent, send_errors; periods and the frame
  // counters go into the Status frame).
  ReportFrames(const RunnerConfig& cfg, const bus::FrameCodec& codec, bus::Transport& bus, RunnerCounters& n)
      : cfg_(cfg), codec_(codec), bus_(bus), n_(n) {}

  void status_changed() { status_due_ = true; }  // a Status frame with the next write
  // An IdentifiedParams frame with the next write.  `id` must outlive that write.
  void params_ready(const Identified* id, bool verified) {
    params_ = id;
    params_verified_ = verified;
    params_due_ = true;
  }
  // The Status and IdentifiedParams frames due this period.
  void write(bus::RunState state, FaultCode fault);

  // Encodes and sends one frame, counting frames_sent or send_errors; false when the codec
  // refused it (nothing sent).  `f` is the encoded frame.
  template <class Msg>
  bool send(const Msg& msg, bus::CanFrame& f) {
    if (codec_.encode(msg, f) != bus::CodecStatus::Ok) {
      ++n_.send_errors;
      return false;
    }
    send_frame(f);
    return true;
  }
  void send_frame(const bus::CanFrame& f) {
    if (bus_.send(f) == bus::IoStatus::Ok) ++n_.frames_sent; else ++n_.send_errors;
  }

 private:
  const RunnerConfig& cfg_;
  const bus::FrameCodec& codec_;
  bus::Transport& bus_;
  RunnerCounters& n_;
  std::uint8_t status_seq_ = 0, params_seq_ = 0;
  bool status_due_ = true, params_due_ = false, params_verified_ = false;
  const Identified* params_ = nullptr;
};

}  // namespace gyro
