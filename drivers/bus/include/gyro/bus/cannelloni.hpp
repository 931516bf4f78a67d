// cannelloni's UDP framing, version 2 (github.com/mguentner/cannelloni, doc/udp_format):
//   header: u8 version = 2, u8 op_code (DATA = 0), u8 seq_no, u16 count (big-endian)
//   then `count` frames: u32 can_id (big-endian, Linux EFF/RTR/ERR flag bits),
//        u8 len (| 0x80 = CANFD_FRAME for CAN FD), [u8 CAN FD flags, FD only],
//        len data bytes (none for remote requests).
// Pure, no allocation, no exceptions.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

#include "gyro/bus/can_frame.hpp"

namespace gyro::bus {

inline constexpr std::uint8_t kCannelloniVersion = 2;
inline constexpr std::uint8_t kCannelloniOpData = 0;
inline constexpr std::uint8_t kCannelloniFdFrame = 0x80;
inline constexpr std::size_t kCannelloniHeaderSize = 5;
// Largest single-frame datagram: header + id + len + flags + 64 data bytes.
inline constexpr std::size_t kCannelloniMaxFrameDatagram = kCannelloniHeaderSize + 6 + 64;

enum class DatagramStatus : std::uint8_t {
  Ok,
  Truncated,   // shorter than the header or than the frames it announces
  BadVersion,  // version != 2 or op code != DATA
  BadFrame,    // a frame with len > 8 (classic) / not a valid FD length, or FD + RTR/ERR
  Trailing,    // bytes after the last announced frame
};

// Bytes for one frame in one datagram; 0 if `out` is too small or the frame is invalid.
std::size_t encode_cannelloni(const CanFrame& f, std::uint8_t seq_no, std::span<std::uint8_t> out);

struct CannelloniDatagram {
  std::uint8_t seq_no = 0;
  std::uint16_t count = 0;   // frames announced (and validated)
  std::size_t stored = 0;    // frames written to the caller's array (<= its size)
};
// Validates the whole datagram; on Ok, info.stored of its frames (at most frames.size())
// are in `frames`.  On failure info.stored = 0 and `frames` holds nothing usable.
DatagramStatus decode_cannelloni(std::span<const std::uint8_t> in, std::span<CanFrame> frames,
                                 CannelloniDatagram& info);

}  // namespace gyro::bus
