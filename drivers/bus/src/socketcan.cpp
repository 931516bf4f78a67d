#include "gyro/bus/socketcan.hpp"

#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if_arp.h>
#include <net/if.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>

#include <boost/asio/generic/raw_protocol.hpp>
#include <boost/asio/io_context.hpp>
#include <cerrno>
#include <cstdio>
#include <cstring>

namespace gyro::bus {

namespace asio = boost::asio;
using asio::generic::raw_protocol;

namespace {

std::int64_t now_ns(clockid_t clock) {
  timespec ts{};
  clock_gettime(clock, &ts);
  return std::int64_t{ts.tv_sec} * 1000000000 + ts.tv_nsec;
}

std::string errno_text(int e) { return std::strerror(e); }

// Waits up to `ns` (>= 0) for `events` on fd; <0 on a poll error (errno set), 0 on
// timeout, >0 when ready.  EINTR counts as "not ready yet".
int wait_fd(int fd, short events, std::int64_t ns) {
  pollfd pfd{fd, events, 0};
  const timespec ts{static_cast<time_t>(ns / 1000000000), static_cast<long>(ns % 1000000000)};
  const int r = ppoll(&pfd, 1, &ts, nullptr);
  if (r < 0 && errno == EINTR) return 0;
  return r;
}

}  // namespace

std::vector<std::uint32_t> configured_ids(const BusConfig& cfg) {
  const FrameIds& i = cfg.ids;
  return {i.command, i.drive, i.sample, i.status, i.params, i.angle};
}

std::size_t to_kernel_frame(const CanFrame& f, canfd_frame& out) {
  if (!f.valid()) return 0;
  std::memset(&out, 0, sizeof out);
  out.can_id = f.linux_can_id();
  out.len = f.len;
  std::memcpy(out.data, f.data.data(), f.len);
  if (f.fd) {
    out.flags = f.fd_flags();  // the kernel adds CANFD_FDF itself where it knows it
    return CANFD_MTU;
  }
  return CAN_MTU;  // struct can_frame: can_dlc sits where canfd_frame has len
}

bool from_kernel_frame(const canfd_frame& in, std::size_t nbytes, CanFrame& out) {
  CanFrame f;
  if (nbytes == CANFD_MTU) {
    f.fd = true;
    f.brs = (in.flags & CANFD_BRS) != 0;
    f.esi = (in.flags & CANFD_ESI) != 0;
  } else if (nbytes != CAN_MTU) {
    return false;
  }
  f.set_linux_can_id(in.can_id);
  // A classic frame's len may be above 8 only with a raw DLC (len8_dlc); data is 8 then.
  f.len = in.len;
  if (!f.fd && f.len > kCanMaxLen) f.len = kCanMaxLen;
  if (f.fd && f.error) return false;  // the kernel never delivers FD error frames
  if (f.len > kCanFdMaxLen) return false;
  std::memcpy(f.data.data(), in.data, f.len);
  if (!f.valid()) return false;
  out = f;
  return true;
}

struct SocketCanBus::Impl {
  asio::io_context io;
  raw_protocol::socket sock{io};
  SocketCanOptions opt;
  unsigned ifindex = 0;
  int mtu = 0;
  TransportStats st;
  std::uint64_t err_frames = 0;
  std::string err;

  canfd_frame rx{};
  alignas(cmsghdr) char ctrl[CMSG_SPACE(sizeof(timespec)) + CMSG_SPACE(sizeof(std::uint32_t)) +
                             64]{};

  void fail(const std::string& what, int e) { err = what + ": " + errno_text(e); }
};

namespace {

// The interface's index and MTU; refuses a name that is missing or not a CAN interface.
bool lookup_interface(int fd, const std::string& name, unsigned& ifindex, int& mtu,
                      std::string& error) {
  ifreq ifr{};
  std::memcpy(ifr.ifr_name, name.data(), name.size());
  if (::ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
    const int e = errno;
    if (e == ENODEV)
      error = "socketcan: no such interface " + name + " (create a virtual one with: ip link "
              "add dev " + name + " type vcan && ip link set " + name + " up)";
    else
      error = "socketcan: cannot look up interface " + name + ": " + errno_text(e);
    return false;
  }
  ifindex = static_cast<unsigned>(ifr.ifr_ifindex);
  if (::ioctl(fd, SIOCGIFHWADDR, &ifr) == 0 && ifr.ifr_hwaddr.sa_family != ARPHRD_CAN) {
    error = "socketcan: interface " + name + " is not a CAN interface";
    return false;
  }
  if (::ioctl(fd, SIOCGIFMTU, &ifr) == 0) mtu = ifr.ifr_mtu;
  return true;
}

// The CAN filter for exactly these IDs at this width (no remote requests), or a message.
bool id_filters(const SocketCanOptions& opt, std::vector<can_filter>& filters, std::string& error) {
  filters.reserve(opt.ids.size());
  for (std::uint32_t id : opt.ids) {
    const std::uint32_t max = opt.extended_ids ? CAN_EFF_MASK : CAN_SFF_MASK;
    if (id > max) {
      char b[16];
      std::snprintf(b, sizeof b, "%X", id);
      error = std::string("socketcan: filter ID 0x") + b + " does not fit " +
              (opt.extended_ids ? "29" : "11") + " bits";
      return false;
    }
    can_filter cf{};
    cf.can_id = id | (opt.extended_ids ? CAN_EFF_FLAG : 0U);
    cf.can_mask = max | CAN_EFF_FLAG | CAN_RTR_FLAG;
    filters.push_back(cf);
  }
  return true;
}

// FD frames, filters, error frames, own messages, timestamps, the drop counter, buffer.
bool set_socket_options(int fd, const SocketCanOptions& opt, std::string& error) {
  const std::string& name = opt.interface;
  auto set = [&](int level, int optname, const void* val, socklen_t len,
                 const char* what) -> bool {
    if (::setsockopt(fd, level, optname, val, len) == 0) return true;
    error = std::string("socketcan: ") + name + ": cannot set " + what + ": " + errno_text(errno);
    return false;
  };
  const int one = 1;
  if (opt.fd && !set(SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &one, sizeof one, "CAN_RAW_FD_FRAMES"))
    return false;
  if (!opt.ids.empty()) {
    std::vector<can_filter> filters;
    if (!id_filters(opt, filters, error)) return false;
    if (!set(SOL_CAN_RAW, CAN_RAW_FILTER, filters.data(),
             static_cast<socklen_t>(filters.size() * sizeof(can_filter)), "CAN_RAW_FILTER"))
      return false;
  }
  const can_err_mask_t err_mask = opt.error_frames ? CAN_ERR_MASK : 0;
  if (!set(SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &err_mask, sizeof err_mask, "CAN_RAW_ERR_FILTER"))
    return false;
  if (opt.receive_own &&
      !set(SOL_CAN_RAW, CAN_RAW_RECV_OWN_MSGS, &one, sizeof one, "CAN_RAW_RECV_OWN_MSGS"))
    return false;
  if (opt.timestamps && !set(SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof one, "SO_TIMESTAMPNS"))
    return false;
  if (!set(SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one, "SO_RXQ_OVFL")) return false;
  if (opt.receive_buffer_bytes > 0)  // a smaller buffer is not fatal
    (void)::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &opt.receive_buffer_bytes,
                       sizeof opt.receive_buffer_bytes);
  return true;
}

}  // namespace

SocketCanBus::SocketCanBus(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
SocketCanBus::~SocketCanBus() = default;

std::unique_ptr<SocketCanBus> SocketCanBus::open(const SocketCanOptions& opt, std::string& error) {
  const std::string& name = opt.interface;
  if (name.empty() || name.size() >= IFNAMSIZ) {
    error = "socketcan: bad interface name '" + name + "' (1 to " + std::to_string(IFNAMSIZ - 1) +
            " characters)";
    return nullptr;
  }
  auto impl = std::make_unique<Impl>();
  impl->opt = opt;
  boost::system::error_code ec;
  impl->sock.open(raw_protocol(PF_CAN, CAN_RAW), ec);
  if (ec) {
    if (ec.value() == EAFNOSUPPORT || ec.value() == EPROTONOSUPPORT)
      error = "socketcan: AF_CAN not supported by this kernel: " + ec.message() +
              " (CONFIG_CAN off or the can/can_raw modules not loaded; use the udp "
              "transport, or the vcan tier's VM: tools/vcan/run-in-vm.sh)";
    else
      error = "socketcan: cannot open a CAN_RAW socket: " + ec.message();
    return nullptr;
  }
  const int fd = impl->sock.native_handle();

  if (!lookup_interface(fd, name, impl->ifindex, impl->mtu, error)) return nullptr;
  if (!set_socket_options(fd, opt, error)) return nullptr;

  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = static_cast<int>(impl->ifindex);
  impl->sock.bind(raw_protocol::endpoint(&addr, sizeof addr, CAN_RAW), ec);
  if (ec) {
    error = "socketcan: cannot bind to " + name + ": " + ec.message();
    return nullptr;
  }
  impl->sock.non_blocking(true, ec);
  if (ec) {
    error = "socketcan: cannot make the socket non-blocking: " + ec.message();
    return nullptr;
  }
  return std::unique_ptr<SocketCanBus>(new SocketCanBus(std::move(impl)));
}

std::unique_ptr<SocketCanBus> SocketCanBus::open(const std::string& interface,
                                                 const std::vector<std::uint32_t>& ids,
                                                 std::string& error, bool extended_ids) {
  SocketCanOptions o;
  o.interface = interface;
  o.ids = ids;
  o.extended_ids = extended_ids;
  return open(o, error);
}

std::unique_ptr<SocketCanBus> SocketCanBus::open(const BusConfig& cfg,
                                                 const std::vector<std::uint32_t>& ids,
                                                 std::string& error) {
  return open(cfg.interface, ids, error, cfg.extended_ids);
}

const std::string& SocketCanBus::interface() const { return impl_->opt.interface; }
int SocketCanBus::native_handle() const { return impl_->sock.native_handle(); }
bool SocketCanBus::fd_capable() const { return impl_->mtu == 0 || impl_->mtu >= static_cast<int>(CANFD_MTU); }
std::uint64_t SocketCanBus::error_frames() const { return impl_->err_frames; }
TransportStats SocketCanBus::stats() const { return impl_->st; }
std::string SocketCanBus::last_error() const { return impl_->err; }

std::string SocketCanBus::describe() const {
  const SocketCanOptions& o = impl_->opt;
  std::string s = "socketcan " + o.interface + " (";
  s += o.fd ? (fd_capable() ? "CAN FD" : "CAN FD off: interface MTU is classic") : "classic";
  s += ", ";
  s += o.ids.empty() ? std::string("all IDs")
                     : std::to_string(o.ids.size()) + (o.extended_ids ? " 29-bit" : " 11-bit") +
                           " ID filter(s)";
  if (o.error_frames) s += ", error frames";
  if (o.timestamps) s += ", kernel timestamps";
  s += ")";
  return s;
}

IoStatus SocketCanBus::do_send(const CanFrame& f) {
  Impl& m = *impl_;
  canfd_frame kf;
  const std::size_t n = to_kernel_frame(f, kf);
  if (n == 0) return IoStatus::InvalidFrame;
  if (f.fd && (!m.opt.fd || !fd_capable())) {
    m.err = "send: " + m.opt.interface + " is not open for CAN FD" +
            (m.opt.fd ? " (interface MTU " + std::to_string(m.mtu) + "; ip link set " +
                            m.opt.interface + " mtu 72)"
                      : std::string(" (SocketCanOptions::fd is off)"));
    ++m.st.send_errors;
    return IoStatus::InvalidFrame;
  }
  const int fd = m.sock.native_handle();
  for (int attempt = 0;; ++attempt) {
    const ssize_t r = ::send(fd, &kf, n, MSG_DONTWAIT);
    if (r == static_cast<ssize_t>(n)) {
      ++m.st.frames_sent;
      return IoStatus::Ok;
    }
    const int e = r < 0 ? errno : EIO;
    // A full transmit queue (ENOBUFS on CAN, EAGAIN on a full socket buffer): wait a
    // little for room, once.
    if ((e == ENOBUFS || e == EAGAIN) && attempt == 0) {
      if (wait_fd(fd, POLLOUT, 10'000'000) >= 0) continue;
    }
    if (e == EINTR && attempt < 3) continue;
    ++m.st.send_errors;
    m.fail("send on " + m.opt.interface, e);
    return IoStatus::Error;
  }
}

IoStatus SocketCanBus::do_receive(CanFrame& out, std::chrono::nanoseconds timeout,
                                  std::int64_t* rx_time_ns) {
  Impl& m = *impl_;
  const int fd = m.sock.native_handle();
  const std::int64_t deadline =
      now_ns(CLOCK_MONOTONIC) + (timeout.count() > 0 ? timeout.count() : 0);
  for (;;) {
    iovec iov{&m.rx, sizeof m.rx};
    msghdr msg{};
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = m.ctrl;
    msg.msg_controllen = sizeof m.ctrl;
    const ssize_t n = ::recvmsg(fd, &msg, MSG_DONTWAIT);
    if (n >= 0) {
      std::int64_t t_ns = -1;
      for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c; c = CMSG_NXTHDR(&msg, c)) {
        if (c->cmsg_level != SOL_SOCKET) continue;
        if (c->cmsg_type == SO_TIMESTAMPNS && c->cmsg_len >= CMSG_LEN(sizeof(timespec))) {
          timespec ts;
          std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
          t_ns = std::int64_t{ts.tv_sec} * 1000000000 + ts.tv_nsec;
        } else if (c->cmsg_type == SO_RXQ_OVFL && c->cmsg_len >= CMSG_LEN(sizeof(std::uint32_t))) {
          std::uint32_t drops;
          std::memcpy(&drops, CMSG_DATA(c), sizeof drops);
          if (drops > m.st.rx_overflow) m.st.rx_overflow = drops;  // cumulative per socket
        }
      }
      CanFrame f;
      if ((msg.msg_flags & MSG_TRUNC) != 0 ||
          !from_kernel_frame(m.rx, static_cast<std::size_t>(n), f)) {
        ++m.st.bad_frame;
        ++m.st.bad_datagrams;
        continue;
      }
      if (f.error) ++m.err_frames;
      out = f;
      if (rx_time_ns) *rx_time_ns = t_ns >= 0 ? t_ns : now_ns(CLOCK_REALTIME);
      ++m.st.frames_received;
      return IoStatus::Ok;
    }
    const int e = errno;
    if (e != EAGAIN && e != EWOULDBLOCK && e != EINTR) {
      ++m.st.receive_errors;
      m.fail("receive on " + m.opt.interface, e);
      return IoStatus::Error;
    }
    const std::int64_t left = deadline - now_ns(CLOCK_MONOTONIC);
    if (left <= 0) return IoStatus::Timeout;
    if (wait_fd(fd, POLLIN, left) < 0) {
      ++m.st.receive_errors;
      m.fail("poll on " + m.opt.interface, errno);
      return IoStatus::Error;
    }
  }
}

}  // namespace gyro::bus
