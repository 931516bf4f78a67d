// The CAN (FD) frame as a value type, and the CAN FD length rules.
// Pure, real-time safe (no allocation, no exceptions).  Knows nothing of gyroscopes.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

namespace gyro::bus {

// Linux <linux/can.h> flag bits of can_id, and the CAN FD flags byte; used by the wire
// formats (cannelloni, SocketCAN) and the candump log.
inline constexpr std::uint32_t kCanEffFlag = 0x80000000U;  // 29-bit identifier
inline constexpr std::uint32_t kCanRtrFlag = 0x40000000U;  // remote transmission request
inline constexpr std::uint32_t kCanErrFlag = 0x20000000U;  // error frame
inline constexpr std::uint32_t kCanSffMask = 0x000007FFU;
inline constexpr std::uint32_t kCanEffMask = 0x1FFFFFFFU;
inline constexpr std::uint8_t kCanFdBrs = 0x01;  // bit rate switch
inline constexpr std::uint8_t kCanFdEsi = 0x02;  // error state indicator
inline constexpr std::uint8_t kCanFdFdf = 0x04;  // "this is an FD frame" (newer kernels)

inline constexpr std::size_t kCanMaxLen = 8;
inline constexpr std::size_t kCanFdMaxLen = 64;

// CAN FD data lengths: 0..8, 12, 16, 20, 24, 32, 48, 64 (DLC 0..15).
constexpr bool is_valid_fd_length(std::size_t len) {
  return len <= 8 || len == 12 || len == 16 || len == 20 || len == 24 || len == 32 ||
         len == 48 || len == 64;
}
// DLC (0..15) for a length; lengths that are not valid FD lengths round up (as the kernel
// pads), lengths > 64 give 15.
constexpr std::uint8_t fd_dlc_for_length(std::size_t len) {
  if (len <= 8) return static_cast<std::uint8_t>(len);
  if (len <= 12) return 9;
  if (len <= 16) return 10;
  if (len <= 20) return 11;
  if (len <= 24) return 12;
  if (len <= 32) return 13;
  if (len <= 48) return 14;
  return 15;
}
constexpr std::uint8_t fd_length_for_dlc(std::uint8_t dlc) {
  constexpr std::uint8_t table[16] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64};
  return table[dlc & 0x0F];
}
// Smallest valid FD length >= len (64 for anything above).
constexpr std::uint8_t fd_round_up_length(std::size_t len) {
  return fd_length_for_dlc(fd_dlc_for_length(len));
}

struct CanFrame {
  std::uint32_t id = 0;     // 11- or 29-bit identifier, no flag bits (error class for errors)
  bool extended = false;    // 29-bit identifier
  bool fd = false;          // CAN FD frame
  bool brs = false;         // FD: bit rate switch
  bool esi = false;         // FD: error state indicator
  bool rtr = false;         // classic only: remote request (no data)
  bool error = false;       // error frame (id = error class bits, data = details)
  std::uint8_t len = 0;     // 0..8 classic, valid FD length for FD
  std::array<std::uint8_t, kCanFdMaxLen> data{};

  std::span<const std::uint8_t> payload() const { return {data.data(), len}; }

  // Identifier fits its width; len fits the frame kind (8 classic, FD length rule for
  // FD); FD frames carry no RTR; BRS/ESI only on FD; error frames are classic.
  constexpr bool valid() const {
    if (error) return !fd && !rtr && id <= kCanEffMask && len <= kCanMaxLen;
    if (id > (extended ? kCanEffMask : kCanSffMask)) return false;
    if (fd) return !rtr && len <= kCanFdMaxLen && is_valid_fd_length(len);
    return len <= kCanMaxLen && !brs && !esi;
  }

  // Linux can_id with EFF/RTR/ERR flag bits, and the FD flags byte.
  constexpr std::uint32_t linux_can_id() const {
    if (error) return kCanErrFlag | (id & kCanEffMask);
    return (extended ? kCanEffFlag | (id & kCanEffMask) : (id & kCanSffMask)) |
           (rtr ? kCanRtrFlag : 0U);
  }
  constexpr std::uint8_t fd_flags() const {
    return static_cast<std::uint8_t>((brs ? kCanFdBrs : 0) | (esi ? kCanFdEsi : 0));
  }
  // Sets id/extended/rtr/error from a Linux can_id.
  constexpr void set_linux_can_id(std::uint32_t can_id) {
    error = (can_id & kCanErrFlag) != 0;
    extended = !error && (can_id & kCanEffFlag) != 0;
    rtr = !error && (can_id & kCanRtrFlag) != 0;
    id = error ? (can_id & kCanEffMask) : (can_id & (extended ? kCanEffMask : kCanSffMask));
  }

  // Equal identifier, flags, length and the first `len` data bytes (padding ignored).
  friend bool operator==(const CanFrame& a, const CanFrame& b) {
    if (a.id != b.id || a.extended != b.extended || a.fd != b.fd || a.brs != b.brs ||
        a.esi != b.esi || a.rtr != b.rtr || a.error != b.error || a.len != b.len)
      return false;
    for (std::size_t i = 0; i < a.len && i < kCanFdMaxLen; ++i)
      if (a.data[i] != b.data[i]) return false;
    return true;
  }
};

// Factory helpers.
inline CanFrame make_fd_frame(std::uint32_t id, std::span<const std::uint8_t> bytes,
                              bool extended = false, bool brs = true) {
  CanFrame f;
  f.id = id;
  f.extended = extended;
  f.fd = true;
  f.brs = brs;
  f.len = static_cast<std::uint8_t>(bytes.size() > kCanFdMaxLen ? kCanFdMaxLen : bytes.size());
  for (std::size_t i = 0; i < f.len; ++i) f.data[i] = bytes[i];
  return f;
}
inline CanFrame make_classic_frame(std::uint32_t id, std::span<const std::uint8_t> bytes,
                                   bool extended = false) {
  CanFrame f;
  f.id = id;
  f.extended = extended;
  f.len = static_cast<std::uint8_t>(bytes.size() > kCanMaxLen ? kCanMaxLen : bytes.size());
  for (std::size_t i = 0; i < f.len; ++i) f.data[i] = bytes[i];
  return f;
}

}  // namespace gyro::bus
