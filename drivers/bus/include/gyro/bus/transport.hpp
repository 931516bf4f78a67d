// The one transport interface (two implementations: UdpBus now, SocketCAN later).
// send/receive never throw; errors come back as a status and are counted in stats().
// Bad input from the wire (malformed datagrams, frames that break the CAN rules) is
// counted and skipped by receive(); it never reaches the caller.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>
#include <string_view>

#include "gyro/bus/can_frame.hpp"

namespace gyro::bus {

enum class IoStatus : std::uint8_t {
  Ok,
  Timeout,       // nothing arrived in time (or nothing waiting, for a zero timeout)
  InvalidFrame,  // send(): the frame breaks the CAN rules (CanFrame::valid())
  Error,         // a socket error; see last_error()
};
std::string_view to_string(IoStatus s);

struct TransportStats {
  std::uint64_t frames_sent = 0;      // frames handed to the wire (once per frame)
  std::uint64_t frames_received = 0;  // frames delivered by receive()
  std::uint64_t send_errors = 0;      // failed sends (per peer for UdpBus)
  std::uint64_t receive_errors = 0;   // socket errors while receiving
  std::uint64_t bad_datagrams = 0;    // malformed input dropped: the sum of the next four
  std::uint64_t bad_truncated = 0;    //   shorter than its header / frames claim
  std::uint64_t bad_version = 0;      //   not cannelloni version 2 (or not a DATA packet)
  std::uint64_t bad_frame = 0;        //   a frame inside breaks the CAN rules
  std::uint64_t bad_trailing = 0;     //   bytes left after the frames it counts
  std::uint64_t datagrams_lost = 0;   // gaps in the senders' datagram counters
  std::uint64_t rx_overflow = 0;      // frames dropped because the receive queue was full
};

class Transport {
 public:
  virtual ~Transport() = default;

  IoStatus send(const CanFrame& f) { return do_send(f); }
  // Waits up to `timeout` for one frame (zero: take what is there, never block).
  // rx_time_ns, if given, gets the CLOCK_REALTIME receive time (for candump logs).
  IoStatus receive(CanFrame& out, std::chrono::nanoseconds timeout,
                   std::int64_t* rx_time_ns = nullptr) {
    return do_receive(out, timeout, rx_time_ns);
  }
  virtual TransportStats stats() const = 0;
  virtual std::string describe() const = 0;    // e.g. "udp 127.0.0.1:47100 -> 1 peer(s)"
  virtual std::string last_error() const = 0;  // empty when none

 protected:
  virtual IoStatus do_send(const CanFrame& f) = 0;
  virtual IoStatus do_receive(CanFrame& out, std::chrono::nanoseconds timeout,
                              std::int64_t* rx_time_ns) = 0;
};

}  // namespace gyro::bus
