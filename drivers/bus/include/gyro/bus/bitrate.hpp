// What a physical CAN FD bus would need to carry a frame rate (docs/design.md §2): the time a
// frame occupies the wire, from ISO 11898-1 field lengths with worst-case bit stuffing.
// Pure, header-only.
#pragma once

#include <cstdint>

namespace gyro::bus {

struct CanFdTiming {
  double nominal_bps = 1e6;  // arbitration phase
  double data_bps = 8e6;     // data phase (with BRS); the fastest common transceivers
};

// Seconds one CAN FD frame of `len` data bytes (11-bit ID, BRS on) takes, interframe
// space included.  Arbitration phase: SOF, 11-bit ID, RRS, IDE, FDF, res, BRS (18 bits),
// then CRC delimiter, ACK slot and delimiter, EOF (7) and IFS (3) = 13 bits, at the
// nominal rate.  Data phase: ESI, DLC (5 bits), data, stuff count (4), CRC (17 bits up to
// 16 bytes, else 21), with one stuff bit per 4 bits as the worst case, at the data rate.
inline double canfd_frame_time_s(std::uint32_t len, const CanFdTiming& t = {}) {
  const double nominal_bits = 18 + 13;
  const double crc = len <= 16 ? 17 : 21;
  const double data_bits = (5 + 8.0 * len + 4 + crc) * 1.25;
  return nominal_bits / t.nominal_bps + data_bits / t.data_bps;
}

// Bits of one such frame (both phases, worst-case stuffing).
inline double canfd_frame_bits(std::uint32_t len) {
  const double crc = len <= 16 ? 17 : 21;
  return 18 + 13 + (5 + 8.0 * len + 4 + crc) * 1.25;
}

// Bus load (fraction of the wire) for `frames_per_s` frames of `len` bytes.
inline double canfd_bus_load(double frames_per_s, std::uint32_t len, const CanFdTiming& t = {}) {
  return frames_per_s * canfd_frame_time_s(len, t);
}

}  // namespace gyro::bus
