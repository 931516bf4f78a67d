// A CAN bus emulated over UDP on loopback, for kernels without CAN: every node binds its
// own port of a configured port set and sends each frame, one per datagram in
// cannelloni's v2 framing, to every other port of the set; so every node sees every
// other node's frames, as on CAN (and, as with a CAN_RAW socket's default, not its own).
// A cannelloni instance pointed at one of the ports can bridge to a real CAN interface.
//
// Boost.Asio owns the socket (open/bind/send_to/receive_from with error_code, never
// exceptions); waiting with a timeout uses ppoll(2) on its native handle, because Asio's
// synchronous receive has no timeout and running an io_context per receive costs more
// than the ~20 us a lockstep round trip has.  Not thread-safe: one thread per UdpBus.
// Received frames are queued in a fixed ring (no allocation after open()).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "gyro/bus/bus_config.hpp"
#include "gyro/bus/transport.hpp"

namespace gyro::bus {

struct UdpBusOptions {
  std::string host = "127.0.0.1";
  std::vector<std::uint16_t> ports;  // the bus: one port per node
  std::size_t self = 0;              // this node's index in `ports` (0 there: any free port)
  int receive_buffer_bytes = 1 << 20;
};

class UdpBus final : public Transport {
 public:
  // nullptr and `error` set when the address is bad or the port cannot be bound.
  static std::unique_ptr<UdpBus> open(const UdpBusOptions& opt, std::string& error);
  static std::unique_ptr<UdpBus> open(const BusConfig& cfg, std::size_t self, std::string& error);
  // n nodes on free ports of `host`, each knowing the others (for tests and in-process use).
  static std::vector<std::unique_ptr<UdpBus>> open_group(std::size_t n, std::string& error,
                                                         const std::string& host = "127.0.0.1");
  ~UdpBus() override;

  std::uint16_t local_port() const;
  // Replaces the bus's port set (this node's own port, if listed, is left out).
  void set_ports(const std::vector<std::uint16_t>& ports);
  int native_handle() const;  // for an external poll/epoll/Asio loop

  TransportStats stats() const override;
  std::string describe() const override;
  std::string last_error() const override;

 protected:
  IoStatus do_send(const CanFrame& f) override;
  IoStatus do_receive(CanFrame& out, std::chrono::nanoseconds timeout,
                      std::int64_t* rx_time_ns) override;

 private:
  struct Impl;
  explicit UdpBus(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace gyro::bus
