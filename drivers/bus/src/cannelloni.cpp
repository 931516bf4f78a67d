#include "gyro/bus/cannelloni.hpp"

namespace gyro::bus {

std::size_t encode_cannelloni(const CanFrame& f, std::uint8_t seq_no, std::span<std::uint8_t> out) {
  if (!f.valid()) return 0;
  const std::size_t data = f.rtr ? 0 : f.len;
  const std::size_t need = kCannelloniHeaderSize + 5 + (f.fd ? 1 : 0) + data;
  if (out.size() < need) return 0;
  std::uint8_t* p = out.data();
  *p++ = kCannelloniVersion;
  *p++ = kCannelloniOpData;
  *p++ = seq_no;
  *p++ = 0;  // count, big-endian
  *p++ = 1;
  const std::uint32_t id = f.linux_can_id();
  *p++ = static_cast<std::uint8_t>(id >> 24);
  *p++ = static_cast<std::uint8_t>(id >> 16);
  *p++ = static_cast<std::uint8_t>(id >> 8);
  *p++ = static_cast<std::uint8_t>(id);
  *p++ = static_cast<std::uint8_t>(f.len | (f.fd ? kCannelloniFdFrame : 0));
  if (f.fd) *p++ = f.fd_flags();
  for (std::size_t i = 0; i < data; ++i) *p++ = f.data[i];
  return need;
}

DatagramStatus decode_cannelloni(std::span<const std::uint8_t> in, std::span<CanFrame> frames,
                                 CannelloniDatagram& info) {
  info = {};
  if (in.size() < kCannelloniHeaderSize) return DatagramStatus::Truncated;
  if (in[0] != kCannelloniVersion || in[1] != kCannelloniOpData) return DatagramStatus::BadVersion;
  info.seq_no = in[2];
  info.count = static_cast<std::uint16_t>(in[3] << 8 | in[4]);
  std::size_t pos = kCannelloniHeaderSize, stored = 0;
  for (std::size_t k = 0; k < info.count; ++k) {
    if (in.size() - pos < 5) return DatagramStatus::Truncated;
    const std::uint32_t id = static_cast<std::uint32_t>(in[pos]) << 24 |
                             static_cast<std::uint32_t>(in[pos + 1]) << 16 |
                             static_cast<std::uint32_t>(in[pos + 2]) << 8 | in[pos + 3];
    const std::uint8_t lenbyte = in[pos + 4];
    pos += 5;
    CanFrame f;
    f.set_linux_can_id(id);
    f.fd = (lenbyte & kCannelloniFdFrame) != 0;
    f.len = static_cast<std::uint8_t>(lenbyte & ~kCannelloniFdFrame);
    if (f.fd) {
      if (in.size() - pos < 1) return DatagramStatus::Truncated;
      const std::uint8_t flags = in[pos++];
      f.brs = flags & kCanFdBrs;
      f.esi = flags & kCanFdEsi;
    }
    if (!f.valid()) return DatagramStatus::BadFrame;
    const std::size_t data = f.rtr ? 0 : f.len;
    if (in.size() - pos < data) return DatagramStatus::Truncated;
    for (std::size_t i = 0; i < data; ++i) f.data[i] = in[pos + i];
    pos += data;
    if (stored < frames.size()) frames[stored++] = f;
  }
  if (pos != in.size()) return DatagramStatus::Trailing;
  info.stored = stored;
  return DatagramStatus::Ok;
}

}  // namespace gyro::bus
