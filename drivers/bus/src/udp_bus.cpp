#include "gyro/bus/udp_bus.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <time.h>

#include <array>
#include <boost/asio/ip/udp.hpp>
#include <boost/asio/io_context.hpp>
#include <cerrno>
#include <cstring>

#include "gyro/bus/cannelloni.hpp"
#include "gyro/bus/sequence.hpp"

namespace gyro::bus {

namespace asio = boost::asio;
using asio::ip::udp;

std::string_view to_string(IoStatus s) {
  switch (s) {
    case IoStatus::Ok: return "Ok";
    case IoStatus::Timeout: return "Timeout";
    case IoStatus::InvalidFrame: return "InvalidFrame";
    case IoStatus::Error: return "Error";
  }
  return "?";
}

namespace {

std::int64_t now_ns(clockid_t clock) {
  timespec ts{};
  clock_gettime(clock, &ts);
  return std::int64_t{ts.tv_sec} * 1000000000 + ts.tv_nsec;
}

constexpr std::size_t kQueue = 256;     // frames (a cannelloni datagram may carry many)
constexpr std::size_t kMaxPeers = 16;   // datagram counters tracked per sender port
constexpr std::size_t kRxBuffer = 9216;

}  // namespace

struct UdpBus::Impl {
  asio::io_context io;
  udp::socket sock{io};
  asio::ip::address addr;
  std::uint16_t port = 0;
  std::vector<udp::endpoint> peers;
  std::uint8_t tx_seq = 0;
  TransportStats st;
  std::string err;

  struct Queued { CanFrame f; std::int64_t t_ns; };
  std::array<Queued, kQueue> q{};
  std::size_t q_head = 0, q_size = 0;
  std::array<CanFrame, kQueue> scratch{};
  std::array<std::uint8_t, kRxBuffer> rx{};

  struct Sender { std::uint16_t port; SequenceTracker seq{8}; };
  std::vector<Sender> senders;  // reserved to kMaxPeers at open()

  // SO_RCVTIMEO in force, in us, rounded down to a power of two so that callers whose
  // timeout drifts from call to call (time left to an event) do not pay a setsockopt
  // each time; the receive loop waits out the rest of the timeout.
  std::int64_t rcvtimeo_us = -1;
  void set_receive_timeout(std::int64_t ns) {
    std::int64_t us = 1;  // at least 1 us: 0 would mean "forever"
    while (us * 2 <= ns / 1000) us *= 2;
    if (us == rcvtimeo_us) return;
    timeval tv{static_cast<time_t>(us / 1000000), static_cast<suseconds_t>(us % 1000000)};
    if (setsockopt(sock.native_handle(), SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv)) == 0) rcvtimeo_us = us;
  }

  void note(const char* what, const boost::system::error_code& ec) {
    err = std::string(what) + ": " + ec.message();
  }

  void track(std::uint16_t from, std::uint8_t seq_no) {
    for (auto& s : senders)
      if (s.port == from) {
        const std::uint64_t before = s.seq.stats().lost;
        s.seq.update(seq_no);
        const std::uint64_t after = s.seq.stats().lost;
        if (after > before) st.datagrams_lost += after - before;
        else if (after < before && st.datagrams_lost >= before - after)
          st.datagrams_lost -= before - after;
        return;
      }
    if (senders.size() < kMaxPeers) {
      senders.push_back({from, SequenceTracker(8)});
      senders.back().seq.update(seq_no);
    }
  }

  // Reads one datagram: if `wait`, blocking up to the socket's receive timeout (one
  // syscall: in lockstep the bus round trip is syscall-bound, and poll + read is two);
  // otherwise only if one is there.  Returns false when none came (timeout, would block,
  // signal) or on a socket error (counted).  Raw recvfrom: Asio's blocking receive would
  // poll first.
  bool read_one(bool wait = false) {
    sockaddr_storage sa{};
    socklen_t len = sizeof(sa);
    const ssize_t r = ::recvfrom(sock.native_handle(), rx.data(), rx.size(), wait ? 0 : MSG_DONTWAIT,
                                 reinterpret_cast<sockaddr*>(&sa), &len);
    if (r < 0) {
      if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) return false;
      ++st.receive_errors;
      err = std::string("receive: ") + std::strerror(errno);
      return false;
    }
    const auto n = static_cast<std::size_t>(r);
    const std::uint16_t from_port =
        sa.ss_family == AF_INET6 ? ntohs(reinterpret_cast<const sockaddr_in6*>(&sa)->sin6_port)
                                 : ntohs(reinterpret_cast<const sockaddr_in*>(&sa)->sin_port);
    const std::int64_t t = now_ns(CLOCK_REALTIME);
    CannelloniDatagram info;
    const DatagramStatus ds =
        decode_cannelloni({rx.data(), n}, {scratch.data(), scratch.size()}, info);
    switch (ds) {
      case DatagramStatus::Ok: break;
      case DatagramStatus::Truncated: ++st.bad_truncated; ++st.bad_datagrams; return true;
      case DatagramStatus::BadVersion: ++st.bad_version; ++st.bad_datagrams; return true;
      case DatagramStatus::BadFrame: ++st.bad_frame; ++st.bad_datagrams; return true;
      case DatagramStatus::Trailing: ++st.bad_trailing; ++st.bad_datagrams; return true;
    }
    track(from_port, info.seq_no);
    st.rx_overflow += info.count - info.stored;
    for (std::size_t k = 0; k < info.stored; ++k) {
      if (q_size == kQueue) {
        ++st.rx_overflow;
        continue;
      }
      q[(q_head + q_size) % kQueue] = {scratch[k], t};
      ++q_size;
    }
    return true;
  }
};

UdpBus::UdpBus(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
UdpBus::~UdpBus() = default;

std::unique_ptr<UdpBus> UdpBus::open(const UdpBusOptions& opt, std::string& error) {
  auto impl = std::make_unique<Impl>();
  boost::system::error_code ec;
  impl->addr = asio::ip::make_address(opt.host, ec);
  if (ec) {
    error = "udp bus: bad host address '" + opt.host + "': " + ec.message();
    return nullptr;
  }
  if (opt.self >= opt.ports.size() && !opt.ports.empty()) {
    error = "udp bus: node index " + std::to_string(opt.self) + " outside the " +
            std::to_string(opt.ports.size()) + " configured ports";
    return nullptr;
  }
  const std::uint16_t want = opt.ports.empty() ? 0 : opt.ports[opt.self];
  impl->sock.open(impl->addr.is_v6() ? udp::v6() : udp::v4(), ec);
  if (!ec) impl->sock.bind(udp::endpoint(impl->addr, want), ec);
  if (ec) {
    error = "udp bus: cannot bind " + opt.host + ":" + std::to_string(want) + ": " + ec.message();
    return nullptr;
  }
  boost::system::error_code ignored;  // a smaller buffer is not fatal
  impl->sock.set_option(asio::socket_base::receive_buffer_size(opt.receive_buffer_bytes), ignored);
  // The descriptor stays blocking: zero-timeout reads pass MSG_DONTWAIT, timed reads
  // block in recvfrom under SO_RCVTIMEO.  Sends to loopback do not block in practice.
  impl->port = impl->sock.local_endpoint(ec).port();
  impl->senders.reserve(kMaxPeers);
  std::unique_ptr<UdpBus> bus(new UdpBus(std::move(impl)));
  bus->set_ports(opt.ports);
  return bus;
}

std::unique_ptr<UdpBus> UdpBus::open(const BusConfig& cfg, std::size_t self, std::string& error) {
  UdpBusOptions o;
  o.host = cfg.udp_host;
  o.ports = cfg.udp_ports;
  o.self = self;
  return open(o, error);
}

std::vector<std::unique_ptr<UdpBus>> UdpBus::open_group(std::size_t n, std::string& error,
                                                        const std::string& host) {
  std::vector<std::unique_ptr<UdpBus>> g;
  std::vector<std::uint16_t> ports;
  for (std::size_t i = 0; i < n; ++i) {
    UdpBusOptions o;
    o.host = host;
    auto b = open(o, error);
    if (!b) return {};
    ports.push_back(b->local_port());
    g.push_back(std::move(b));
  }
  for (auto& b : g) b->set_ports(ports);
  return g;
}

std::uint16_t UdpBus::local_port() const { return impl_->port; }
int UdpBus::native_handle() const { return impl_->sock.native_handle(); }

void UdpBus::set_ports(const std::vector<std::uint16_t>& ports) {
  impl_->peers.clear();
  for (std::uint16_t p : ports)
    if (p != impl_->port) impl_->peers.emplace_back(impl_->addr, p);
}

TransportStats UdpBus::stats() const { return impl_->st; }
std::string UdpBus::last_error() const { return impl_->err; }

std::string UdpBus::describe() const {
  return "udp " + impl_->addr.to_string() + ":" + std::to_string(impl_->port) + " -> " +
         std::to_string(impl_->peers.size()) + " peer(s), cannelloni v2";
}

IoStatus UdpBus::do_send(const CanFrame& f) {
  Impl& m = *impl_;
  std::array<std::uint8_t, kCannelloniMaxFrameDatagram> buf;
  const std::size_t n = encode_cannelloni(f, m.tx_seq, buf);
  if (n == 0) return IoStatus::InvalidFrame;
  ++m.tx_seq;
  bool ok = true;
  for (const auto& peer : m.peers) {
    boost::system::error_code ec;
    m.sock.send_to(asio::buffer(buf.data(), n), peer, 0, ec);
    if (ec) {
      ++m.st.send_errors;
      m.note("send", ec);
      ok = false;
    }
  }
  ++m.st.frames_sent;
  return ok ? IoStatus::Ok : IoStatus::Error;
}

IoStatus UdpBus::do_receive(CanFrame& out, std::chrono::nanoseconds timeout,
                            std::int64_t* rx_time_ns) {
  Impl& m = *impl_;
  const std::int64_t deadline =
      now_ns(CLOCK_MONOTONIC) + (timeout.count() > 0 ? timeout.count() : 0);
  // With time to wait and nothing queued, block in one recvfrom under SO_RCVTIMEO (see
  // set_receive_timeout); a timeout left over is waited out by the loop below.
  if (timeout.count() > 0 && m.q_size == 0) {
    m.set_receive_timeout(timeout.count());
    m.read_one(true);
  }
  for (;;) {
    if (m.q_size == 0) {
      while (m.read_one() && m.q_size == 0) {
      }  // drain bad datagrams without waiting
    }
    if (m.q_size > 0) {
      const auto& e = m.q[m.q_head];
      out = e.f;
      if (rx_time_ns) *rx_time_ns = e.t_ns;
      m.q_head = (m.q_head + 1) % kQueue;
      --m.q_size;
      ++m.st.frames_received;
      return IoStatus::Ok;
    }
    const std::int64_t left = deadline - now_ns(CLOCK_MONOTONIC);
    if (left <= 0) return IoStatus::Timeout;
    pollfd pfd{m.sock.native_handle(), POLLIN, 0};
    const timespec ts{static_cast<time_t>(left / 1000000000), static_cast<long>(left % 1000000000)};
    const int r = ppoll(&pfd, 1, &ts, nullptr);
    if (r < 0 && errno != EINTR) {
      ++m.st.receive_errors;
      m.err = std::string("poll: ") + std::strerror(errno);
      return IoStatus::Error;
    }
  }
}

}  // namespace gyro::bus
