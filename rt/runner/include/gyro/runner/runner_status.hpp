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
};

}  // namespace gyro
