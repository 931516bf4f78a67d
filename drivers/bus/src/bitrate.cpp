#include "gyro/bus/bitrate.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "gyro/bus/codec.hpp"

namespace gyro::bus {

std::size_t isotp_frames_per_block(std::size_t block_bytes) {
  // ISO 15765-2 over CAN FD with 64-byte frames: the first frame carries 62 bytes (a
  // 2-byte PCI, message length up to 4095), each consecutive frame 63 (a 1-byte PCI).
  const std::size_t message = 8 + block_bytes + 4;
  if (message <= 62) return 1;
  const std::size_t rest = message - 62;
  return 1 + (rest + 62) / 63;  // rounded up
}

namespace {
constexpr std::size_t kIsoTpFrameLen = 64;

void check_rate(double v, const char* what) {
  if (!(v >= 0) || !std::isfinite(v)) throw std::invalid_argument(std::string("frontend_bus_budget: ") + what + " must be finite and >= 0");
}
}  // namespace

FrontEndBudget frontend_bus_budget(const FrontEndLinkConfig& fe, const CanFdTiming& t, double status_rate_Hz,
                                   double truth_rate_Hz) {
  check_rate(status_rate_Hz, "status_rate_Hz");
  check_rate(truth_rate_Hz, "truth_rate_Hz");
  check_rate(fe.loop_rate_Hz, "loop_rate_Hz");
  check_rate(fe.retrim_rate_Hz, "retrim_rate_Hz");
  if (fe.transfer_telemetry_every < 1) throw std::invalid_argument("frontend_bus_budget: transfer_telemetry_every must be >= 1");
  const std::vector<BusFlow> common{{"Status", kStatusLen, status_rate_Hz},
                                    {"DeviceTruth", kTruthLen, truth_rate_Hz},
                                    {"FeCommand", kFeCommandLen, 2 * fe.retrim_rate_Hz},  // SetQuadLoop, SetPll
                                    {"DcVoltages", kDcVoltagesLen, fe.retrim_rate_Hz}};
  FrontEndBudget b;
  b.operate_flows = {{"FeTelemetry", kTelemetryLen, fe.loop_rate_Hz}, {"AngleRate", kAngleRateLen, fe.loop_rate_Hz}};
  b.tick_load = bus_load(b.operate_flows, t);
  b.operate_flows.insert(b.operate_flows.end(), common.begin(), common.end());

  const double thinned_Hz = fe.loop_rate_Hz / fe.transfer_telemetry_every;
  // The sender waits STmin between data frames, and cannot send faster than the wire.
  const double gap_s = std::max(fe.st_min_us * 1e-6, frame_time_s(true, false, kIsoTpFrameLen, true, t));
  const double data_Hz = 1.0 / gap_s;
  b.transfer_flows = {{"FeTelemetry", kTelemetryLen, thinned_Hz},
                      {"AngleRate", kAngleRateLen, thinned_Hz},
                      {"ISO-TP data", kIsoTpFrameLen, data_Hz},
                      {"ISO-TP flow control", kIsoTpFrameLen,
                       data_Hz / static_cast<double>(isotp_frames_per_block(fe.block_bytes))}};
  b.transfer_flows.insert(b.transfer_flows.end(), common.begin(), common.end());
  b.operate_load = bus_load(b.operate_flows, t);
  b.transfer_load = bus_load(b.transfer_flows, t);
  return b;
}

}  // namespace gyro::bus
