// What the runner reports about itself: its fault codes and its counters (the Status
// frame carries some of them; gyro-rt's JSON all of them).  Plain values.
#pragma once

#include <array>
#include <cstdint>

namespace gyro {

enum class FaultCode : std::uint16_t {
  None = 0,
  SampleDeadline = 1,
  TrimRefused = 2,
  IdentificationFailed = 3,
  VerificationFailed = 4,
  DeflectionOutOfRange = 5,
  BusOff = 6,                // an error frame reported bus-off (CAN_ERR_BUSOFF)
  // front-end mode (docs/frontend.md §6, §8)
  TransferFailed = 7,        // a record's blocks still missing after transfer_retries requests
  CaptureFailed = 8,         // the front end did not run the capture (transfer_retries repeats)
  FrontEndDeadline = 9,      // the front end reported its own deadline (electrodes at 0 V)
};
const char* to_string(FaultCode f);

struct RunnerCounters {
  std::uint64_t periods = 0;
  std::uint64_t samples = 0;          // valid samples used
  std::uint64_t frames_received = 0;
  std::uint64_t bad_frames = 0;       // any decode status other than Ok
  std::array<std::uint64_t, 7> bad_by_status{};  // indexed by CodecStatus
  std::uint64_t foreign_frames = 0;   // valid frames not for us (status of others, ...)
  std::uint64_t stale_samples = 0;    // seq not newer than the last one used
  std::uint64_t sequence_errors = 0;  // lockstep: seq ahead of the next one (never used)
  std::uint64_t samples_lost = 0;     // sequence gaps
  std::uint64_t periods_without_sample = 0;
  std::uint64_t commands = 0, commands_refused = 0;
  std::uint64_t error_frames = 0;     // CAN error frames (also in bad_frames, ErrorFrame)
  std::uint64_t bus_off = 0;          // ... of them reporting bus-off (-> FAULT BusOff)
  std::uint64_t drive_resends = 0;    // lockstep retries (lockstep_retry_s)
  std::uint64_t voltage_clamps = 0;
  std::uint64_t frames_sent = 0, send_errors = 0;
  std::uint64_t faults = 0;
  // front-end mode: "samples" above are the telemetry frames used, "samples_lost" the
  // gaps in their sequence outside a record transfer (which thins them on purpose)
  std::uint64_t fe_commands_sent = 0;   // FeCommand frames
  std::uint64_t dc_frames_sent = 0;     // DcVoltages frames
  std::uint64_t answer_resends = 0;     // lockstep: a repeated telemetry answered again
  std::uint64_t block_requests = 0;     // RequestBlocks commands
  std::uint64_t capture_repeats = 0;    // StartCapture sent again (not seen in the telemetry)
  std::uint64_t isotp_frames = 0;       // ISO-TP frames handed to the record channel
  std::uint64_t retrims = 0;            // re-trims applied in OPERATE
  std::uint64_t fe_refused_ticks = 0;   // telemetry with "a command was refused"
};

}  // namespace gyro
