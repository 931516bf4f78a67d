#include "gyro/bus/isotp_socket.hpp"

#include <linux/can.h>
#include <linux/can/isotp.h>
#include <net/if.h>
#include <poll.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <exception>

namespace gyro::bus {

namespace {

std::int64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return std::int64_t{ts.tv_sec} * 1000000000 + ts.tv_nsec;
}

std::string hex(std::uint32_t v, int width) {
  char b[16];
  std::snprintf(b, sizeof b, "0x%0*X", width, v);
  return b;
}

std::string errno_text(int e) { return std::strerror(e); }

// What the kernel's ISO-TP means by its socket errors (net/can/isotp.c).
const char* isotp_errno_meaning(int e) {
  switch (e) {
    case EILSEQ: return "wrong sequence number";
    case ETIMEDOUT: return "timeout waiting for a consecutive frame (N_Cr)";
    case ECOMM: return "timeout waiting for flow control (N_Bs)";
    case EMSGSIZE: return "overflow from the receiver (FC OVFLW)";
    case EBADMSG: return "malformed frame";
    default: return nullptr;
  }
}

}  // namespace

struct KernelIsoTpChannel::Impl {
  int fd = -1;
  std::string iface;
  IsoTpConfig cfg;
  std::vector<std::uint8_t> buf;  // max_message + 1: one byte more shows a truncation
  MessageChannelStats st;
  std::string err;

  ~Impl() {
    if (fd >= 0) ::close(fd);
  }
  // Counts a socket error under its name and says what it was.
  void note_errno(int e, const char* during) {
    const char* meaning = isotp_errno_meaning(e);
    switch (e) {
      case EILSEQ: ++st.rx_wrong_sequence; ++st.receive_errors; break;
      case ETIMEDOUT: ++st.rx_timeouts; ++st.receive_errors; break;
      case EBADMSG: ++st.rx_bad_pci; ++st.receive_errors; break;
      case ECOMM: ++st.tx_fc_timeouts; ++st.send_errors; break;
      case EMSGSIZE: ++st.tx_overflows; ++st.send_errors; break;
      default: ++(std::strcmp(during, "send") == 0 ? st.send_errors : st.receive_errors); break;
    }
    err = "isotp " + iface + ": " + during + ": " + (meaning ? std::string(meaning) + " (" : "") +
          errno_text(e) + (meaning ? ")" : "");
  }
};

namespace {

bool set_options(int fd, const IsoTpConfig& cfg, std::string& error) {
  auto set = [&](int opt, const void* v, socklen_t n, const char* what) {
    if (::setsockopt(fd, SOL_CAN_ISOTP, opt, v, n) == 0) return true;
    error = std::string("isotp: cannot set ") + what + ": " + errno_text(errno);
    return false;
  };
  can_isotp_options o{};
  o.flags = CAN_ISOTP_TX_PADDING;
  o.frame_txtime = CAN_ISOTP_FRAME_TXTIME_ZERO;
  o.txpad_content = cfg.padding;
  o.rxpad_content = cfg.padding;
  can_isotp_fc_options fc{};
  fc.bs = cfg.block_size;
  fc.stmin = encode_st_min(cfg.st_min_s);
  fc.wftmax = 0;
  can_isotp_ll_options ll{};
  ll.mtu = cfg.fd ? CANFD_MTU : CAN_MTU;
  ll.tx_dl = cfg.frame_len;
  ll.tx_flags = (cfg.fd && cfg.brs) ? CANFD_BRS : 0;
  return set(CAN_ISOTP_OPTS, &o, sizeof o, "CAN_ISOTP_OPTS") &&
         set(CAN_ISOTP_RECV_FC, &fc, sizeof fc, "CAN_ISOTP_RECV_FC") &&
         set(CAN_ISOTP_LL_OPTS, &ll, sizeof ll, "CAN_ISOTP_LL_OPTS (CAN FD link layer)");
}

std::string socket_error(int e) {
  if (e == EAFNOSUPPORT)
    return "isotp: AF_CAN not supported by this kernel: " + errno_text(e) +
           " (CONFIG_CAN off or the can module not loaded; use the user-space ISO-TP over "
           "the udp transport, or the vcan tier's VM: tools/vcan/run-in-vm.sh)";
  if (e == EPROTONOSUPPORT)
    return "isotp: this kernel has no CAN_ISOTP sockets: " + errno_text(e) +
           " (load the can-isotp module: modprobe can-isotp)";
  return "isotp: cannot open a CAN_ISOTP socket: " + errno_text(e);
}

std::string bind_error(int e, const std::string& name, const IsoTpConfig& cfg) {
  std::string s = "isotp: cannot bind to " + name + " (tx " + hex(cfg.tx_id, 3) + ", rx " +
                  hex(cfg.rx_id, 3) + "): " + errno_text(e);
  if (e == EINVAL && cfg.fd)
    s += " (a CAN FD link layer needs an FD interface: ip link set " + name + " mtu 72)";
  if (e == EADDRINUSE) s += " (another socket holds these IDs)";
  if (e == ENODEV) s += " (not a CAN interface)";
  return s;
}

}  // namespace

KernelIsoTpChannel::KernelIsoTpChannel(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
KernelIsoTpChannel::~KernelIsoTpChannel() = default;

std::unique_ptr<KernelIsoTpChannel> KernelIsoTpChannel::open(const std::string& name,
                                                             const IsoTpConfig& cfg,
                                                             std::string& error) {
  try {
    validate(cfg);
  } catch (const std::exception& e) {
    error = e.what();
    return nullptr;
  }
  if (name.empty() || name.size() >= IFNAMSIZ) {
    error = "isotp: bad interface name '" + name + "'";
    return nullptr;
  }
  auto impl = std::make_unique<Impl>();
  impl->iface = name;
  impl->cfg = cfg;
  impl->fd = ::socket(PF_CAN, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_ISOTP);
  if (impl->fd < 0) {
    error = socket_error(errno);
    return nullptr;
  }
  if (!set_options(impl->fd, cfg, error)) return nullptr;
  const unsigned ifindex = ::if_nametoindex(name.c_str());
  if (ifindex == 0) {
    error = "isotp: no such interface " + name + " (create a virtual one with: ip link add dev " +
            name + " type vcan && ip link set " + name + " mtu 72 up)";
    return nullptr;
  }
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = static_cast<int>(ifindex);
  const std::uint32_t eff = cfg.extended ? CAN_EFF_FLAG : 0U;
  addr.can_addr.tp.tx_id = cfg.tx_id | eff;
  addr.can_addr.tp.rx_id = cfg.rx_id | eff;
  if (::bind(impl->fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) < 0) {
    error = bind_error(errno, name, cfg);
    return nullptr;
  }
  impl->buf.resize(cfg.max_message + 1);
  return std::unique_ptr<KernelIsoTpChannel>(new KernelIsoTpChannel(std::move(impl)));
}

MsgStatus KernelIsoTpChannel::send_message(std::span<const std::uint8_t> bytes) {
  Impl& m = *impl_;
  if (bytes.size() > m.cfg.max_message) return MsgStatus::TooLong;
  for (int attempt = 0;; ++attempt) {
    const ssize_t r = ::send(m.fd, bytes.data(), bytes.size(), MSG_DONTWAIT);
    if (r == static_cast<ssize_t>(bytes.size())) {
      ++m.st.messages_sent;
      return MsgStatus::Ok;
    }
    const int e = r < 0 ? errno : EIO;
    if (e == EINTR && attempt < 3) continue;
    if (e == EAGAIN || e == EWOULDBLOCK || e == EBUSY) return MsgStatus::Busy;
    if (e == EMSGSIZE) {
      m.err = "isotp " + m.iface + ": send: " + std::to_string(bytes.size()) +
              " bytes is more than the kernel's ISO-TP takes: " + errno_text(e);
      return MsgStatus::TooLong;
    }
    m.note_errno(e, "send");
    return MsgStatus::Error;
  }
}

MsgStatus KernelIsoTpChannel::receive_message(std::vector<std::uint8_t>& out,
                                              std::chrono::nanoseconds timeout) {
  Impl& m = *impl_;
  const std::int64_t deadline = monotonic_ns() + (timeout.count() > 0 ? timeout.count() : 0);
  for (;;) {
    const ssize_t n = ::recv(m.fd, m.buf.data(), m.buf.size(), MSG_DONTWAIT);
    if (n >= 0) {
      const auto len = static_cast<std::size_t>(n);
      if (len > m.cfg.max_message) {
        ++m.st.rx_too_long;
        ++m.st.receive_errors;
        m.err = "isotp " + m.iface + ": receive: a message longer than max_message (" +
                std::to_string(m.cfg.max_message) + " bytes)";
        return MsgStatus::TooLong;
      }
      out.assign(m.buf.begin(), m.buf.begin() + n);
      ++m.st.messages_received;
      return MsgStatus::Ok;
    }
    const int e = errno;
    if (e != EAGAIN && e != EWOULDBLOCK && e != EINTR) {
      m.note_errno(e, "receive");
      return MsgStatus::Error;
    }
    const std::int64_t left = deadline - monotonic_ns();
    if (left <= 0) return MsgStatus::Timeout;
    pollfd pfd{m.fd, POLLIN, 0};
    const timespec ts{static_cast<time_t>(left / 1000000000), static_cast<long>(left % 1000000000)};
    if (::ppoll(&pfd, 1, &ts, nullptr) < 0 && errno != EINTR) {
      m.note_errno(errno, "poll");
      return MsgStatus::Error;
    }
  }
}

void KernelIsoTpChannel::poll(double) {
  Impl& m = *impl_;
  int e = 0;
  socklen_t len = sizeof e;
  if (::getsockopt(m.fd, SOL_SOCKET, SO_ERROR, &e, &len) == 0 && e != 0) m.note_errno(e, "socket");
}

bool KernelIsoTpChannel::sending() const {
  pollfd pfd{impl_->fd, POLLOUT, 0};
  if (::poll(&pfd, 1, 0) < 0) return false;
  return (pfd.revents & POLLOUT) == 0;
}

MessageChannelStats KernelIsoTpChannel::stats() const { return impl_->st; }
std::string KernelIsoTpChannel::last_error() const { return impl_->err; }
const std::string& KernelIsoTpChannel::interface() const { return impl_->iface; }
int KernelIsoTpChannel::native_handle() const { return impl_->fd; }

std::string KernelIsoTpChannel::describe() const {
  const IsoTpConfig& c = impl_->cfg;
  const int w = c.extended ? 8 : 3;
  return "isotp (kernel) " + impl_->iface + " tx " + hex(c.tx_id, w) + " rx " + hex(c.rx_id, w) +
         " (" + (c.fd ? "CAN FD" : "classic") + ", tx_dl " + std::to_string(c.frame_len) +
         (c.fd && c.brs ? ", BRS" : "") + ", padding " + hex(c.padding, 2) + ", FC bs " +
         std::to_string(c.block_size) + " stmin " + hex(encode_st_min(c.st_min_s), 2) + ")";
}

}  // namespace gyro::bus
