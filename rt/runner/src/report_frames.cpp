#include "gyro/runner/report_frames.hpp"

#include <cmath>

namespace gyro {

void ReportFrames::write(bus::RunState state, FaultCode fault) {
  bus::CanFrame f;
  if (status_due_ || n_.periods % static_cast<std::uint64_t>(cfg_.status_every) == 0) {
    bus::StatusReport s;
    s.seq = status_seq_++;
    s.state = state;
    s.fault_code = static_cast<std::uint16_t>(fault);
    s.periods = static_cast<std::uint32_t>(n_.periods);
    s.frames_received = static_cast<std::uint32_t>(n_.frames_received);
    s.frames_lost = static_cast<std::uint32_t>(n_.samples_lost);
    s.bad_frames = static_cast<std::uint32_t>(n_.bad_frames);
    s.stale_samples = static_cast<std::uint32_t>(n_.stale_samples);
    send(s, f);
    status_due_ = false;
  }
  if (params_due_ && params_) {
    bus::IdentifiedParams p;
    p.seq = params_seq_++;
    p.flags = bus::kParamsValid | (params_verified_ ? bus::kParamsVerified : 0);
    p.h_N_per_m = params_->h_N_per_m;
    p.kn_N_per_m = params_->kn_N_per_m;
    p.alpha_rad = params_->alpha_rad;
    p.Q = std::isfinite(params_->Q) ? params_->Q : 0.0;
    send(p, f);
    params_due_ = false;
  }
}

}  // namespace gyro
