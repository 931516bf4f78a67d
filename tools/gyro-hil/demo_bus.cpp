// The third node of gyro-hil demo: see demo_bus.hpp.
#include "demo_bus.hpp"

#include <linux/can.h>
#include <poll.h>
#include <sys/socket.h>

#include <cstdio>
#include <cstdlib>
#include <stdexcept>

#include "gyro/bus/candump.hpp"
#include "gyro/bus/socketcan.hpp"
#include "gyro/bus/udp_bus.hpp"

namespace gyro::hil {

namespace fs = std::filesystem;

void BusLog::write(std::int64_t time_us, const std::string& iface, const bus::CanFrame& f) {
  bus::LogRecord r;
  r.time_us = time_us;
  r.interface = iface;
  r.frame = f;
  std::string line = bus::format_candump_line(r);
  if (fdf_ && f.fd) {
    const auto p = line.find("##");
    if (p != std::string::npos && p + 2 < line.size())
      line[p + 2] = "0123456789ABCDEF"[(f.fd_flags() | bus::kCanFdFdf) & 0xF];
  }
  out_ << line << '\n';
  if (++lines_ % 256 == 0) out_.flush();
}

int peek_kernel_fdf(int fd, int timeout_ms) {
  pollfd p{fd, POLLIN, 0};
  if (::poll(&p, 1, timeout_ms) <= 0) return -2;
  canfd_frame k{};
  const ssize_t n = ::recv(fd, &k, sizeof k, MSG_PEEK | MSG_DONTWAIT);
  if (n != static_cast<ssize_t>(CANFD_MTU)) return -1;
  return (k.flags & CANFD_FDF) != 0 ? 1 : 0;
}

namespace {

// This node on the SocketCAN interface: no ID filter, error frames on, its own frames
// back (so its commands are logged with the kernel's time and in the bus's order), a
// large receive buffer (it reads everything the two others exchange).
std::unique_ptr<bus::SocketCanBus> open_monitor(const std::string& iface, std::string& why) {
  bus::SocketCanOptions o;
  o.interface = iface;
  o.ids = {};  // everything, like candump
  o.receive_own = true;
  o.receive_buffer_bytes = 8 << 20;
  auto b = bus::SocketCanBus::open(o, why);
  if (b && !b->fd_capable()) {
    why = "socketcan: " + iface + " carries classic CAN only (ip link set " + iface + " mtu 72 for CAN FD)";
    b.reset();
  }
  return b;
}

}  // namespace

Monitor open_bus(const DemoOptions& d, const std::string& interface) {
  Monitor m;
  if (d.transport != "udp") {
    std::string why;
    auto sc = open_monitor(interface, why);
    if (sc) {
      m.use = "socketcan";
      m.where = interface;
      m.own_echo = true;
      m.sc_fd = sc->native_handle();
      std::printf("gyro-hil demo: emulator and runner on SocketCAN %s; monitor: %s\n", interface.c_str(),
                  sc->describe().c_str());
      m.me = std::move(sc);
      m.sets.push_back("bus.transport=socketcan");
      return m;
    }
    if (d.transport == "socketcan") throw std::runtime_error("demo: --transport socketcan: " + why);
    std::printf("gyro-hil demo: no SocketCAN (%s): using the UDP bus\n", why.c_str());
  }
  std::string err;
  auto group = bus::UdpBus::open_group(3, err);
  if (group.size() != 3) throw std::runtime_error(err);
  const std::vector<std::uint16_t> ports = {group[0]->local_port(), group[1]->local_port(), group[2]->local_port()};
  m.me = std::move(group[2]);
  group.clear();  // free ports 0 and 1 for the children
  m.sets = {ports_set(ports), "bus.transport=udp"};
  m.where = "127.0.0.1:" + std::to_string(ports[0]) + "," + std::to_string(ports[1]);
  std::printf("gyro-hil demo: emulator and runner on the UDP bus (cannelloni v2 framing) at %s; monitor at :%u\n",
              m.where.c_str(), ports[2]);
  return m;
}

void run_plots(const fs::path& out, const std::string& script, const std::string& what) {
  const std::string cmd = "/usr/bin/python3 '" + (fs::path(GYRO_HIL_SOURCE_DIR) / "tools/plots" / script).string() +
                          "' '" + out.string() + "'";
  if (std::system(cmd.c_str()) != 0)
    std::fprintf(stderr, "warning: plotting failed (%s); the data is in %s\n", cmd.c_str(), out.c_str());
  else
    std::printf("plots: %s\n", what.c_str());
}

}  // namespace gyro::hil
