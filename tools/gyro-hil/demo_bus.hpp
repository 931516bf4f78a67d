// What gyro-hil demo's two modes share: this process as the third node on the bus (the
// monitor), its candump -L log, and the plots.  Sample mode is demo.cpp, front-end mode
// (loop.link = "frontend", docs/frontend.md) demo_frontend.cpp.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <ostream>
#include <string>
#include <vector>

#include "gyro/bus/can_frame.hpp"
#include "gyro/bus/transport.hpp"
#include "commands.hpp"
#include "procs.hpp"

namespace gyro::hil {

// bus.log: candump -L lines, as can-utils' candump writes them.  One difference needs
// care on SocketCAN: the flags digit of a CAN FD frame is what the kernel handed up, and
// kernels with the CAN XL rework (6.2 on, and stable backports such as Debian's 6.1.1xx)
// set CANFD_FDF (4) in every FD frame, so candump prints "##5" for a BRS frame where an
// older kernel gives "##1".  bus::CanFrame carries BRS and ESI only, so the monitor learns
// the kernel's habit from the first FD frame it reads (MSG_PEEK on its socket before
// receive() takes the frame) and adds FDF to every FD line from then on.  On UDP no
// kernel is involved and lines carry BRS/ESI only.
class BusLog {
 public:
  explicit BusLog(std::ostream& out) : out_(out) {}
  void set_fdf(bool on) { fdf_ = on; }
  void write(std::int64_t time_us, const std::string& iface, const bus::CanFrame& f);
  void flush() { out_.flush(); }
  std::size_t lines() const { return lines_; }

 private:
  std::ostream& out_;
  bool fdf_ = false;
  std::size_t lines_ = 0;
};

// Whether the kernel sets CANFD_FDF in the FD frames it delivers on socket `fd`, from the
// next frame waiting (peeked, not taken): 1 or 0; -1 when that frame is not an FD frame,
// -2 when none arrived within `timeout_ms`.
int peek_kernel_fdf(int fd, int timeout_ms);

// This node on the bus, and the --set overrides that put the emulator and the runner on
// it (no configuration file is written: the children read the one file plus these).
struct Monitor {
  std::unique_ptr<bus::Transport> me;
  std::string use = "udp", where;
  bool own_echo = false;  // our sends come back through receive() (SocketCAN): log them there
  int sc_fd = -1;         // the monitor's SocketCAN socket, for peek_kernel_fdf
  std::vector<std::string> sets;  // bus.transport (and on UDP bus.udp_ports) for the children
};

// SocketCAN when asked for (or "auto" and the interface opens), else the UDP bus with
// three free ports: 0 the runner, 1 the emulator, 2 this monitor.
// `interface` is bus.interface as given (the file and --set, --interface among them).
Monitor open_bus(const DemoOptions& d, const std::string& interface);

struct Codes {
  int rt = -1, emu = -1;  // -1: did not exit within its timeout (a hang)
};

// tools/plots/SCRIPT OUT; a failure is a warning (the data stays in OUT).
void run_plots(const std::filesystem::path& out, const std::string& script, const std::string& what);

// gyro-hil demo with loop.link = "frontend" (demo_frontend.cpp).
int cmd_demo_frontend(const DemoCommandOptions& o);

}  // namespace gyro::hil
