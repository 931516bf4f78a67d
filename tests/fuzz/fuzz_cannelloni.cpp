// libFuzzer target: gyro::bus::decode_cannelloni on arbitrary UDP datagrams (the input is
// the datagram).  Defined reaction: a DatagramStatus; on failure nothing is stored.
// Invariants on Ok: every stored frame is valid(), encodes back as a one-frame datagram
// that decodes to the same frame, and goes through the project codec without harm (the
// path a received datagram takes in UdpBus and the runner).
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "fuzz_common.hpp"
#include "gyro/bus/cannelloni.hpp"
#include "gyro/bus/codec.hpp"

using namespace gyro::bus;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const FrameCodec codec;
  std::array<CanFrame, 4> frames;
  CannelloniDatagram info;
  const DatagramStatus s = decode_cannelloni({data, size}, frames, info);
  if (s != DatagramStatus::Ok) {
    FUZZ_CHECK(info.stored == 0);
    return 0;
  }
  FUZZ_CHECK(info.stored <= frames.size() && info.stored <= info.count);
  for (std::size_t k = 0; k < info.stored; ++k) {
    const CanFrame& f = frames[k];
    FUZZ_CHECK(f.valid());
    std::array<std::uint8_t, kCannelloniMaxFrameDatagram> buf{};
    const std::size_t n = encode_cannelloni(f, info.seq_no, buf);
    FUZZ_CHECK(n > 0);
    std::array<CanFrame, 1> back;
    CannelloniDatagram info2;
    FUZZ_CHECK(decode_cannelloni(std::span<const std::uint8_t>(buf.data(), n), back, info2) ==
               DatagramStatus::Ok);
    FUZZ_CHECK(info2.count == 1 && info2.stored == 1 && info2.seq_no == info.seq_no);
    FUZZ_CHECK(back[0] == f);
    Message m;
    (void)codec.decode(f, m);
  }
  return 0;
}
