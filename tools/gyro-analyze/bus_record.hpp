// A recorded candump -L log of the project's bus turned into a measured record: the
// capacitance frames through the front end the runner uses (deflection_from_capacitances
// on the configured electrode geometry), the drive frames as the electrode voltages held
// from the sample they answer to the next (lockstep: the emulator applies a drive over the
// period after that sample).  Process layer: it knows the codec and the model.
#pragma once

#include <string>

#include "gyro/bus/bus_config.hpp"
#include "gyro/model/electrostatics.hpp"
#include "gyro/records/record_io.hpp"
#include "gyro/model/rotation.hpp"

namespace gyro::analyze {

struct BusLogStats {
  std::size_t lines = 0, samples = 0, drives = 0;
  std::size_t duplicate_samples = 0;  // re-sends (same device time) dropped
  std::size_t undecodable = 0;        // frames of our IDs that failed to decode (bad CRC ...)
  std::size_t other_frames = 0;       // status, params, commands, foreign IDs
  std::size_t gaps = 0;               // missing periods between consecutive samples
  std::size_t flagged = 0;            // samples with status bits set (overrange, deadline ...)
};

// Throws RecordError naming the line for a malformed or truncated log, and when the log
// holds no capacitance frames.  The rate is taken from `rotation` (logs do not carry it).
MeasuredRecord read_bus_log(const std::string& path, const bus::BusConfig& bc, const ElectrodeGeometry& el,
                            const RotationProfile& rotation, BusLogStats& stats);

// True when the file's first non-blank line looks like a candump -L line ("(sec.usec) ...").
bool looks_like_candump(const std::string& path);

}  // namespace gyro::analyze
