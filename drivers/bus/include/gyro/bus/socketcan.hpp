// The SocketCAN transport: one CAN_RAW socket on one interface (vcan0, can0, ...).
//
// - CAN FD on (CAN_RAW_FD_FRAMES): sends and receives FD and classic frames.
// - Receive filters (CAN_RAW_FILTER) for the configured IDs, matched exactly with the
//   identifier width (11/29 bit) and RTR clear; no IDs = receive everything.
// - Error frames on (CAN_RAW_ERR_FILTER = CAN_ERR_MASK): the controller's bus errors,
//   bus-off, ack errors ... arrive from receive() as CanFrame{error = true, id = the
//   CAN_ERR_* class bits, len 8, data = details} (FrameCodec calls them ErrorFrame, so
//   callers count them); error_frames() counts them here as well.  Error frames are not
//   subject to the ID filters.
// - Kernel receive timestamps (SO_TIMESTAMPNS, read from recvmsg's control data):
//   receive()'s rx_time_ns is the kernel's CLOCK_REALTIME receive time, what candump
//   prints; a user-space clock_gettime only when the kernel gave none.
// - The socket's drop counter (SO_RXQ_OVFL, what candump -d reports): stats().rx_overflow
//   is the number of frames the kernel dropped because this socket's queue was full.
//
// Boost.Asio owns the socket (generic::raw_protocol(PF_CAN, CAN_RAW), error_code calls,
// never exceptions); the CAN socket options and recvmsg use the native handle, and
// waiting with a timeout uses ppoll(2) on it, as UdpBus does.  Not thread-safe: one
// thread per SocketCanBus.  No allocation after open().
//
// open() never throws; it returns nullptr and a message that names the cause, e.g.
//   "socketcan: AF_CAN not supported by this kernel: Address family not supported by
//    protocol (...)"  or  "socketcan: no such interface vcan0 (...)".
#pragma once

#include <linux/can.h>

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "gyro/bus/bus_config.hpp"
#include "gyro/bus/transport.hpp"

namespace gyro::bus {

struct SocketCanOptions {
  std::string interface = "vcan0";
  std::vector<std::uint32_t> ids;  // receive filter: these IDs only; empty = every ID
  bool extended_ids = false;       // the filter IDs are 29-bit
  bool fd = true;                  // CAN_RAW_FD_FRAMES
  bool error_frames = true;        // CAN_RAW_ERR_FILTER = CAN_ERR_MASK
  bool timestamps = true;          // SO_TIMESTAMPNS
  bool receive_own = false;        // CAN_RAW_RECV_OWN_MSGS (see this socket's own frames)
  int receive_buffer_bytes = 0;    // SO_RCVBUF; 0 = the kernel default
};

class SocketCanBus final : public Transport {
 public:
  static std::unique_ptr<SocketCanBus> open(const SocketCanOptions& opt, std::string& error);
  // The common case: CAN FD, error frames and timestamps on, filters on `ids`.
  static std::unique_ptr<SocketCanBus> open(const std::string& interface,
                                            const std::vector<std::uint32_t>& ids,
                                            std::string& error, bool extended_ids = false);
  // cfg.interface, cfg.extended_ids; filters on `ids` (configured_ids(cfg) for all six).
  static std::unique_ptr<SocketCanBus> open(const BusConfig& cfg,
                                            const std::vector<std::uint32_t>& ids,
                                            std::string& error);
  ~SocketCanBus() override;

  const std::string& interface() const;
  int native_handle() const;      // for an external poll/epoll/Asio loop
  bool fd_capable() const;        // the interface's MTU carries CAN FD frames
  std::uint64_t error_frames() const;  // error frames delivered by receive()

  TransportStats stats() const override;
  std::string describe() const override;  // "socketcan vcan0 (CAN FD, 6 ID filter(s), ...)"
  std::string last_error() const override;

 protected:
  // InvalidFrame for frames that break the CAN rules, and for FD frames on an interface
  // whose MTU is classic-only (last_error() says so).
  IoStatus do_send(const CanFrame& f) override;
  IoStatus do_receive(CanFrame& out, std::chrono::nanoseconds timeout,
                      std::int64_t* rx_time_ns) override;

 private:
  struct Impl;
  explicit SocketCanBus(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// The six frame IDs of a configuration (command, drive, sample, status, params, angle).
std::vector<std::uint32_t> configured_ids(const BusConfig& cfg);

// Conversion to and from the kernel's frame layout (struct canfd_frame; struct can_frame
// is its first CAN_MTU bytes).  Pure, so testable without CAN.
// to_kernel_frame: the number of bytes to write (CANFD_MTU for FD, CAN_MTU for classic
// and error frames), 0 when `f` breaks the CAN rules.
std::size_t to_kernel_frame(const CanFrame& f, canfd_frame& out);
// from_kernel_frame: `nbytes` as read (CANFD_MTU: FD, CAN_MTU: classic); false for other
// sizes and for frames that break the CAN rules.
bool from_kernel_frame(const canfd_frame& in, std::size_t nbytes, CanFrame& out);

}  // namespace gyro::bus
