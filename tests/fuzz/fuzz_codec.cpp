// libFuzzer target: gyro::bus::FrameCodec::decode on arbitrary CanFrames.
//
// Input layout (what tests/fuzz/make_seeds.cpp writes for real frames):
//   byte 0  flags: bit0 extended, bit1 fd, bit2 brs, bit3 esi, bit4 rtr, bit5 error,
//           bit6 re-seal (put a valid CRC over the bytes before decoding, so the fuzzer
//           reaches the field decoders past the check), bit7 the alternate BusConfig
//   1..4    id, little-endian (no Linux flag bits; the flags byte says the kind)
//   5       len (0..255: the decoder must refuse what is not its frame's length)
//   6..     data (up to 64 bytes, the rest zero)
// Defined reaction: a CodecStatus, never an exception, never a read past `len`.
// Invariants checked on Ok: the typed decoder agrees with the by-ID decoder, and the
// decoded message re-encodes to a frame that decodes to the same encoding (no value is
// silently changed by a decode/encode round trip), except a DriveVoltages inside the
// decoder's documented half-LSB slack above the limit, which the encoder refuses.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <variant>

#include "fuzz_common.hpp"
#include "gyro/bus/codec.hpp"

using namespace gyro::bus;

namespace {

BusConfig alternate_config() {
  BusConfig c;
  c.extended_ids = true;
  c.ids = {0x18DA0050, 0x18DA0110, 0x18DA0120, 0x18DA0200, 0x18DA0210, 0x18DA0220,
           0x18DA0060, 0x18DA0130, 0x18DA0140, 0x18DA0222, 0x18DA0230, 0x18DA0700, 0x18DA0701};
  c.capacitance_lsb_fF = 3.0517578125e-5;
  c.capacitance_offset_fF = 1000.0;
  c.voltage_lsb_V = 1e-3;
  c.voltage_limit_V = 10.0;
  c.sense_map = {7, 6, 5, 4, 3, 2, 1, 0};
  c.drive_map = {1, 0, 3, 2, 5, 4, 7, 6};
  return c;
}

template <class T>
void round_trip(const FrameCodec& codec, const CanFrame& f, CodecStatus s_any,
                const Message& any) {
  T m;
  const CodecStatus s = codec.decode(f, m);
  // The typed decoder accepts exactly what the by-ID decoder accepts as a T.
  FUZZ_CHECK((s == CodecStatus::Ok) == (s_any == CodecStatus::Ok && std::holds_alternative<T>(any)));
  if (s != CodecStatus::Ok) return;
  CanFrame g;
  const CodecStatus e = codec.encode(m, g);
  if constexpr (std::is_same_v<T, DriveVoltages> || std::is_same_v<T, DcVoltages>) {
    if (e == CodecStatus::OutOfRange) return;  // inside the decoder's half-LSB slack
  }
  FUZZ_CHECK(e == CodecStatus::Ok);
  FUZZ_CHECK(g.valid());
  T m2;
  FUZZ_CHECK(codec.decode(g, m2) == CodecStatus::Ok);
  CanFrame g2;
  FUZZ_CHECK(codec.encode(m2, g2) == CodecStatus::Ok);
  FUZZ_CHECK(g == g2);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const FrameCodec codecs[2] = {FrameCodec{}, FrameCodec{alternate_config()}};
  if (size < 6) return 0;
  const std::uint8_t flags = data[0];
  CanFrame f;
  f.extended = flags & 0x01;
  f.fd = flags & 0x02;
  f.brs = flags & 0x04;
  f.esi = flags & 0x08;
  f.rtr = flags & 0x10;
  f.error = flags & 0x20;
  std::memcpy(&f.id, data + 1, 4);  // little-endian host (x86-64)
  f.len = data[5];
  const std::size_t n = size - 6 < kCanFdMaxLen ? size - 6 : kCanFdMaxLen;
  std::memcpy(f.data.data(), data + 6, n);
  if ((flags & 0x40) && f.len >= 2 && f.len <= kCanFdMaxLen) seal(f);
  const FrameCodec& codec = codecs[(flags >> 7) & 1];

  (void)codec.kind(f);
  Message any;
  const CodecStatus s_any = codec.decode(f, any);
  round_trip<CapacitanceSample>(codec, f, s_any, any);
  round_trip<DriveVoltages>(codec, f, s_any, any);
  round_trip<StatusReport>(codec, f, s_any, any);
  round_trip<IdentifiedParams>(codec, f, s_any, any);
  round_trip<AngleOutput>(codec, f, s_any, any);
  round_trip<Command>(codec, f, s_any, any);
  round_trip<FeCommand>(codec, f, s_any, any);
  round_trip<FeTelemetry>(codec, f, s_any, any);
  round_trip<DcVoltages>(codec, f, s_any, any);
  round_trip<AngleRate>(codec, f, s_any, any);
  round_trip<DeviceTruth>(codec, f, s_any, any);
  return 0;
}
