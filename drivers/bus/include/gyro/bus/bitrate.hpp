// What a physical CAN bus carries (docs/design.md §2, docs/frontend.md §7): the bits of a
// frame after the Linux kernel's include/linux/can/length.h, the time they take at the
// nominal and data bit rates, and the load of a set of periodic flows.  Pure; the frame
// functions are header-only and constexpr, frontend_bus_budget() allocates (start-up only).
//
// Field lengths (bits), as in the kernel:
//   classic: header 19 (11-bit ID) / 39 (29-bit), CRC field 15, footer 10 (CRC delimiter,
//            ACK slot and delimiter, EOF 7)
//   CAN FD:  header 22 / 41 (with ESI and DLC), CRC field 28 (up to 16 bytes) / 33
//            (stuff count, CRC, fixed stuff bits, CRC delimiter), footer 9 (ACK, EOF)
//   both:    intermission 3
// Worst-case stuffing adds (b - 1)/4 bits to the b dynamically stuffed bits: the header,
// the data and (classic) the CRC.  The counts include the intermission: a frame's share
// of the wire.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <stdexcept>
#include <vector>

#include "gyro/bus/bus_config.hpp"

namespace gyro::bus {

struct CanFdTiming {
  double nominal_bps = 1e6;  // arbitration phase
  double data_bps = 5e6;     // data phase (with BRS)
};
// The rates of a [bus] table.
inline CanFdTiming timing_of(const BusConfig& b) { return {b.nominal_bitrate_bps, b.data_bitrate_bps}; }

inline constexpr std::size_t kCanHeaderSffBits = 19, kCanHeaderEffBits = 39;
inline constexpr std::size_t kCanCrcFieldBits = 15, kCanFooterBits = 10;
inline constexpr std::size_t kCanFdHeaderSffBits = 22, kCanFdHeaderEffBits = 41;
inline constexpr std::size_t kCanFdCrc17FieldBits = 28, kCanFdCrc21FieldBits = 33;
inline constexpr std::size_t kCanFdFooterBits = 9;
inline constexpr std::size_t kCanIntermissionBits = 3;
// CAN FD arbitration up to and including BRS: SOF, ID (11 or 11+SRR+IDE+18), RRS, IDE
// (11-bit), FDF, res, BRS.
inline constexpr std::size_t kCanFdArbitrationSffBits = 17, kCanFdArbitrationEffBits = 36;

// A run of b bits with worst-case stuffing (b >= 1).
constexpr std::size_t can_bitstuffing_len(std::size_t b) { return b == 0 ? 0 : b + (b - 1) / 4; }

// Bits of one frame of `len` data bytes, intermission included.  fd: CAN FD (len <= 64),
// else classic (len <= 8); eff: 29-bit ID; stuffing: worst case, else none.  Throws
// std::invalid_argument for a length the frame kind cannot carry.
constexpr std::size_t can_frame_bits(bool fd, bool eff, std::size_t len, bool stuffing) {
  if (len > (fd ? 64u : 8u)) throw std::invalid_argument("can_frame_bits: data length beyond the frame kind's");
  const auto stuff = [stuffing](std::size_t b) { return stuffing ? can_bitstuffing_len(b) : b; };
  if (!fd)
    return stuff((eff ? kCanHeaderEffBits : kCanHeaderSffBits) + 8 * len + kCanCrcFieldBits) + kCanFooterBits +
           kCanIntermissionBits;
  return stuff((eff ? kCanFdHeaderEffBits : kCanFdHeaderSffBits) + 8 * len) +
         (len <= 16 ? kCanFdCrc17FieldBits : kCanFdCrc21FieldBits) + kCanFdFooterBits + kCanIntermissionBits;
}

// The bits of a frame at each rate.  CAN FD with BRS switches to the data rate after BRS
// and back at the CRC delimiter: nominal = the (stuffed) arbitration, the CRC delimiter,
// the footer and the intermission; the rest is data.  Classic CAN, or FD without BRS:
// every bit at the nominal rate.
struct CanFrameBits {
  std::size_t nominal = 0, data = 0;
};
constexpr CanFrameBits can_frame_bit_split(bool fd, bool eff, std::size_t len, bool stuffing, bool brs = true) {
  const std::size_t total = can_frame_bits(fd, eff, len, stuffing);
  if (!fd || !brs) return {total, 0};
  const std::size_t arb = eff ? kCanFdArbitrationEffBits : kCanFdArbitrationSffBits;
  const std::size_t nominal = (stuffing ? can_bitstuffing_len(arb) : arb) + 1 + kCanFdFooterBits + kCanIntermissionBits;
  return {nominal, total - nominal};
}

// Seconds one frame occupies the wire.
constexpr double frame_time_s(bool fd, bool eff, std::size_t len, bool stuffing, const CanFdTiming& t,
                              bool brs = true) {
  const CanFrameBits b = can_frame_bit_split(fd, eff, len, stuffing, brs);
  return static_cast<double>(b.nominal) / t.nominal_bps + static_cast<double>(b.data) / t.data_bps;
}

// A periodic flow of frames: CAN FD, 11-bit ID, BRS (docs/frontend.md §4).
struct BusFlow {
  const char* name;
  std::size_t len;
  double frames_per_s;
};
// The fraction of the wire the flows occupy, with worst-case stuffing.
inline double bus_load(std::span<const BusFlow> flows, const CanFdTiming& t) {
  double load = 0;
  for (const BusFlow& f : flows) load += f.frames_per_s * frame_time_s(true, false, f.len, true, t);
  return load;
}

// --- the sample mode's figures (gyro-rt's CanFdBudget): an FD frame, 11-bit ID, BRS,
// worst-case stuffing, at 1 / 8 Mbit/s unless told.
inline constexpr CanFdTiming kSampleBudgetTiming{1e6, 8e6};
inline double canfd_frame_time_s(std::uint32_t len, const CanFdTiming& t = kSampleBudgetTiming) {
  return frame_time_s(true, false, len, true, t);
}
inline double canfd_frame_bits(std::uint32_t len) { return static_cast<double>(can_frame_bits(true, false, len, true)); }
inline double canfd_bus_load(double frames_per_s, std::uint32_t len, const CanFdTiming& t = kSampleBudgetTiming) {
  return frames_per_s * canfd_frame_time_s(len, t);
}

// --- front-end mode's worst case (docs/frontend.md §7) --------------------------------------

struct FrontEndBudget {
  // operate: a telemetry frame and an AngleRate each tick, Status, DeviceTruth, and an
  // allowance of what a re-trim sends at the re-trim rate: one DcVoltages and two
  // FeCommands (SetQuadLoop again, and SetPll when the tuned frequency moved,
  // docs/frontend.md §8).
  std::vector<BusFlow> operate_flows;
  // transfer: the telemetry and AngleRate thinned to one tick in transfer_telemetry_every,
  // the ISO-TP data frames (64 bytes) at 1/STmin (no faster than the wire), one flow
  // control frame a block (counted at 64 bytes), and the same Status, truth and
  // allowance.
  std::vector<BusFlow> transfer_flows;
  double tick_load = 0;      // the telemetry and AngleRate of OPERATE alone
  double operate_load = 0;
  double transfer_load = 0;
  double worst_load() const { return operate_load > transfer_load ? operate_load : transfer_load; }
};
// Throws std::invalid_argument for a rate that is negative or not finite.
FrontEndBudget frontend_bus_budget(const FrontEndLinkConfig& fe, const CanFdTiming& t, double status_rate_Hz,
                                   double truth_rate_Hz);
// ISO-TP CAN FD frames (first frame and consecutive frames, 64 bytes) one record block
// takes: the block's 8-byte header, its payload and its CRC-32.
std::size_t isotp_frames_per_block(std::size_t block_bytes);

}  // namespace gyro::bus
