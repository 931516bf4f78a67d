// gyro-hil demo: the emulator and the runner as two processes on one bus, with this
// process as a third node that sends the commands, records a candump -L log of
// everything, and reports.
//   transport "socketcan": the three on a SocketCAN interface (vcan0 or a real bus); this
//     node's socket has no ID filter (it sees every frame, as candump does) and receives
//     its own commands back, so bus.log holds the kernel's timestamps and order for all.
//   transport "udp": the UDP bus (cannelloni v2 framing) on loopback, free ports.
//   transport "auto": socketcan when the interface exists, opens and carries CAN FD,
//     else udp.
#include <linux/can.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>

#include <chrono>
#include <cstdlib>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <utility>

#include "gyro/bus/candump.hpp"
#include "gyro/bus/codec.hpp"
#include "gyro/bus/socketcan.hpp"
#include "gyro/bus/udp_bus.hpp"
#include "gyro/model/config.hpp"
#include "procs.hpp"

namespace gyro::hil {

using json = nlohmann::json;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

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
  void write(std::int64_t time_us, const std::string& iface, const bus::CanFrame& f) {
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
int peek_kernel_fdf(int fd, int timeout_ms) {
  pollfd p{fd, POLLIN, 0};
  if (::poll(&p, 1, timeout_ms) <= 0) return -2;
  canfd_frame k{};
  const ssize_t n = ::recv(fd, &k, sizeof k, MSG_PEEK | MSG_DONTWAIT);
  if (n != static_cast<ssize_t>(CANFD_MTU)) return -1;
  return (k.flags & CANFD_FDF) != 0 ? 1 : 0;
}

}  // namespace

// record_s > 0: `gyro-hil record`: the same run, stopped once the device time reaches
// record_s (the calibration's settle, deflection and ring-down), leaving bus.log.
int cmd_demo(const std::string& cfg_path, const std::vector<std::string>& sets, const std::string& out_dir,
             const std::string& json_path, double record_s) {
  // [demo] and [bus] as given (file and --set); the children get the same plus ours.
  const HilConfig given = load_hil_config(cfg_path, sets);
  const DemoOptions& demo = given.demo;
  const std::string& transport = demo.transport;
  const std::string& interface = given.bus.interface;
  const double operate_s = demo.operate_s;
  std::vector<std::string> run_sets = sets;
  const fs::path out(out_dir);
  fs::create_directories(out);
  std::string err;
  std::unique_ptr<bus::Transport> me;
  std::string use = "udp", where;
  bool own_echo = false;  // our sends come back through receive() (SocketCAN): log them there
  int sc_fd = -1;         // the monitor's SocketCAN socket, for peek_kernel_fdf
  int kernel_fdf = -1;    // see BusLog
  if (transport != "udp") {
    std::string why;
    auto sc = open_monitor(interface, why);
    if (sc) {
      use = "socketcan";
      where = interface;
      own_echo = true;
      sc_fd = sc->native_handle();
      std::printf("gyro-hil demo: emulator and runner on SocketCAN %s; monitor: %s\n", interface.c_str(),
                  sc->describe().c_str());
      me = std::move(sc);
      run_sets.push_back("bus.transport=socketcan");
    } else if (transport == "socketcan") {
      throw std::runtime_error("demo: --transport socketcan: " + why);
    } else {
      std::printf("gyro-hil demo: no SocketCAN (%s): using the UDP bus\n", why.c_str());
    }
  }
  std::vector<std::uint16_t> ports;
  if (use == "udp") {
    // Three nodes: 0 the runner, 1 the emulator, 2 this monitor.  Take free ports, keep ours.
    auto group = bus::UdpBus::open_group(3, err);
    if (group.size() != 3) throw std::runtime_error(err);
    ports = {group[0]->local_port(), group[1]->local_port(), group[2]->local_port()};
    me = std::move(group[2]);
    group.clear();  // free ports 0 and 1 for the children
    run_sets.push_back(ports_set(ports));
    run_sets.push_back("bus.transport=udp");
    where = "127.0.0.1:" + std::to_string(ports[0]) + "," + std::to_string(ports[1]);
    std::printf("gyro-hil demo: emulator and runner on the UDP bus (cannelloni v2 framing) at %s; "
                "monitor at :%u\n", where.c_str(), ports[2]);
  }
  const HilConfig run = load_hil_config(cfg_path, run_sets);  // what the children will read
  const ModelConfig& mc = run.model;
  const bus::BusConfig& bc = run.bus;
  const std::vector<std::string> run_args = config_args(cfg_path, run_sets);
  // The log names the interface as candump does; on UDP the configured name.
  const std::string log_iface = use == "socketcan" ? interface : bc.interface;
  const bus::FrameCodec codec(bc);

  const fs::path emu_bin = emulator_binary();
  const fs::path rt_bin = runner_binary();
  std::printf("device: h/kn = %.1f %%, alpha = %.1f deg, Q = %.0f; rotation %.0f rad/s; log %s\n",
              100 * mc.device.h_N_per_m / mc.device.kn_N_per_m, rad2deg(mc.device.alpha_rad), mc.device.Q(),
              mc.rotation.rate(0), (out / "bus.log").c_str());
  const pid_t emu = spawn(command(emu_bin, run_args, {"--stats-json", (out / "emulator.json").string()}),
                          out / "emulator.out");
  const pid_t rt = spawn(command(rt_bin, run_args, {"--json", (out / "runner.json").string()}), out / "runner.out");

  std::ofstream logf(out / "bus.log");
  BusLog log(logf);
  std::ofstream angle_csv(out / "angle.csv");
  angle_csv << "t_s,phi_rad,ideal_rad,a_m,b_m\n";  // ideal: -int Omega dt since the first angle frame
  std::vector<std::string> states;
  bus::RunState state = bus::RunState::Idle;
  bool started = false, perturbed = false, stopping = false;
  double t_op0 = -1, t_dev = 0, angle_phi0 = 0, t_perturb = -1;
  std::uint8_t cmd_seq = 0;
  auto send_cmd = [&](bus::CommandCode c, double a0 = 0, double a1 = 0) {
    bus::Command cmd;
    cmd.seq = cmd_seq++;
    cmd.code = c;
    cmd.arg = {a0, a1, 0};
    bus::CanFrame f;
    codec.encode(cmd, f);
    if (me->send(f) != bus::IoStatus::Ok)
      std::fprintf(stderr, "demo: sending a command failed: %s\n", me->last_error().c_str());
    if (own_echo) return;  // logged when it comes back, with the kernel's timestamp
    const auto now = std::chrono::system_clock::now().time_since_epoch();
    log.write(std::chrono::duration_cast<std::chrono::microseconds>(now).count(), log_iface, f);
  };
  json params_first, params_verified;
  std::uint64_t frames = 0;
  const auto t_begin = Clock::now();
  const double limit_s = demo.limit_s;
  auto last_progress = Clock::now();
  auto last_start = Clock::now();
  while (true) {
    bus::CanFrame f;
    std::int64_t rx_ns = 0;
    bool may_receive = true;
    if (kernel_fdf < 0 && sc_fd >= 0) {  // until the first FD frame: look before taking
      const int k = peek_kernel_fdf(sc_fd, 20);
      if (k >= 0) log.set_fdf((kernel_fdf = k) == 1);
      may_receive = k != -2;  // nothing there yet: look again next time round
    }
    const auto st = may_receive ? me->receive(f, std::chrono::milliseconds(20), &rx_ns) : bus::IoStatus::Timeout;
    const double wall = std::chrono::duration<double>(Clock::now() - t_begin).count();
    if (st == bus::IoStatus::Ok) {
      ++frames;
      log.write(rx_ns / 1000, log_iface, f);
      bus::Message m;
      if (codec.decode(f, m) == bus::CodecStatus::Ok) {
        if (const auto* s = std::get_if<bus::StatusReport>(&m)) {
          if (states.empty() || s->state != state) states.push_back(std::string(bus::to_string(s->state)));
          state = s->state;
          if (state == bus::RunState::Fault) {
            std::fprintf(stderr, "runner reports FAULT (code %u)\n", s->fault_code);
            stopping = true;
          }
        } else if (const auto* a = std::get_if<bus::AngleOutput>(&m)) {
          const double t = static_cast<double>(a->device_time_ns) * 1e-9;
          if (t_op0 < 0) {
            t_op0 = t;
            angle_phi0 = a->phi_rad;
          }
          angle_csv << t << "," << a->phi_rad << ","
                    << angle_phi0 - (mc.rotation.integral(t) - mc.rotation.integral(t_op0)) << ","
                    << a->a_m << "," << a->b_m << "\n";
        } else if (const auto* s = std::get_if<bus::CapacitanceSample>(&m)) {
          t_dev = static_cast<double>(s->device_time_ns) * 1e-9;
        } else if (const auto* p = std::get_if<bus::IdentifiedParams>(&m)) {
          json j = {{"h_rel_pct", 100 * p->h_N_per_m / p->kn_N_per_m}, {"alpha_deg", rad2deg(p->alpha_rad)},
                    {"kn_N_per_m", p->kn_N_per_m}};
          (p->flags & bus::kParamsVerified ? params_verified : params_first) = j;
        }
      }
    }
    // Start once the runner is on the bus (its first Status frame), and again if a
    // command got lost while it was still binding.
    if (!states.empty() && state == bus::RunState::Idle &&
        (!started || Clock::now() - last_start > std::chrono::seconds(1))) {
      send_cmd(bus::CommandCode::StartCalibration);
      started = true;
      last_start = Clock::now();
    }
    if (t_op0 >= 0 && !perturbed && t_dev >= t_op0 + demo.perturb_at * operate_s) {
      send_cmd(bus::CommandCode::AddPerturbation, demo.perturb_h_rel, deg2rad(demo.perturb_alpha_deg));
      t_perturb = t_dev;
      perturbed = true;
    }
    if (!stopping && t_op0 >= 0 && t_dev >= t_op0 + operate_s) stopping = true;
    if (record_s > 0 && t_dev >= record_s) stopping = true;
    if (stopping) break;
    if (Clock::now() - last_progress > std::chrono::seconds(2)) {
      std::fprintf(stderr, "  device time %.1f ms, state %s, %llu frames\n", 1e3 * t_dev,
                   bus::to_string(state).data(), static_cast<unsigned long long>(frames));
      last_progress = Clock::now();
    }
    if (wall > limit_s) {
      std::fprintf(stderr, "demo: no OPERATE within %.0f s\n", limit_s);
      break;
    }
  }
  send_cmd(bus::CommandCode::Stop);
  const int rt_rc = wait_for(rt, 30), emu_rc = wait_for(emu, 30);
  {  // the tail of the run still queued for us (our Stop on SocketCAN, the last frames)
    bus::CanFrame f;
    std::int64_t rx_ns = 0;
    while (me->receive(f, std::chrono::milliseconds(0), &rx_ns) == bus::IoStatus::Ok) log.write(rx_ns / 1000, log_iface, f);
  }
  log.flush();
  if (record_s > 0) {
    std::printf("recorded %llu frames up to device time %.4f s (states:", static_cast<unsigned long long>(log.lines()),
                t_dev);
    for (const auto& s : states) std::printf(" %s", s.c_str());
    std::printf(") in %s; runner exit %d, emulator exit %d\n", (out / "bus.log").c_str(), rt_rc, emu_rc);
    return (rt_rc == 0 && emu_rc == 0 && t_dev >= record_s) ? 0 : 1;
  }
  const json rj = read_json(out / "runner.json"), ej = read_json(out / "emulator.json");

  json report;
  report["transport"] = use;
  report["interface"] = where;
  report["states"] = rj.value("states", json::array());
  report["identified"] = rj.value("identified", json::object());
  report["truth"] = {{"h_rel_pct", 100 * mc.device.h_N_per_m / mc.device.kn_N_per_m},
                     {"alpha_deg", rad2deg(mc.device.alpha_rad)},
                     {"kn_N_per_m", mc.device.kn_N_per_m}};
  report["trim"] = rj.value("trim", json::object());
  const json op = rj.value("operate", json::object());
  const double t0 = op.value("start_device_s", -1.0), t1 = op.value("end_device_s", 0.0);
  const double ideal = -(mc.rotation.integral(t1) - mc.rotation.integral(t0));
  const double phi = op.value("phi_rad", 0.0);
  report["operate"] = {{"duration_s", t1 - t0}, {"ideal_angle_deg", rad2deg(ideal)},
                       {"angle_deg", rad2deg(phi)}, {"angle_error_deg", rad2deg(phi - ideal)},
                       {"angle_error_rel", ideal != 0 ? (phi - ideal) / ideal : 0.0},
                       {"perturbation_added", perturbed}, {"perturbation_device_s", t_perturb},
                       {"start_device_s", t0}};
  const json rb = rj.value("bus", json::object());
  report["bus"] = {{"frames_sent", rb.value("frames_sent", 0)}, {"frames_received", rb.value("frames_received", 0)},
                   {"frames_lost", rb.value("frames_lost", 0)}, {"bad_frames", rb.value("bad_frames", 0)},
                   {"log_lines", log.lines()}, {"monitor_dropped", me->stats().rx_overflow},
                   {"log_fd_flags", use == "socketcan" ? (kernel_fdf == 1 ? "kernel sets FDF" : "BRS/ESI") : "BRS/ESI"}};
  report["loop"] = rj.value("loop", json::object());
  report["emulator"] = ej;
  report["exit_codes"] = {{"runner", rt_rc}, {"emulator", emu_rc}};

  std::printf("\nstates: ");
  for (const auto& s : report["states"]) std::printf("%s ", s.get<std::string>().c_str());
  std::printf("\n%-12s %12s %12s %14s\n", "", "h/kn (%)", "alpha (deg)", "kn (N/m)");
  auto row = [](const char* n, const json& j) {
    std::printf("%-12s %12.4f %12.4f %14.6f\n", n, j.value("h_rel_pct", NAN), j.value("alpha_deg", NAN),
                j.value("kn_N_per_m", NAN));
  };
  row("truth", report["truth"]);
  row("identified", report["identified"]);
  const json& tr = report["trim"];
  std::printf("trim: V_DC %.3f V, v_xx %.3f V, v_yy %.3f V, v_q %.3f V, residual h/k %.4f %%\n",
              tr.value("vdc_V", NAN), tr.value("v_xx_V", NAN), tr.value("v_yy_V", NAN), tr.value("v_q_V", NAN),
              tr.value("residual_h_rel_pct", NAN));
  std::printf("operate: %.1f ms, angle %.2f deg against -int Omega dt = %.2f deg: error %.3f %% "
              "(1 %% perturbation added half way)\n",
              1e3 * (t1 - t0), rad2deg(phi), rad2deg(ideal), 100 * report["operate"]["angle_error_rel"].get<double>());
  std::printf("bus: %llu frames logged, lost %d, bad %d; loop %.0f periods/s\n",
              static_cast<unsigned long long>(log.lines()), rb.value("frames_lost", -1), rb.value("bad_frames", -1),
              report["loop"].value("periods_per_s", 0.0));
  if (use == "socketcan")
    std::printf("monitor: %llu frames dropped by the kernel (receive queue full)\n",
                static_cast<unsigned long long>(me->stats().rx_overflow));
  // The pass criteria ([demo] pass_*; by default h within 0.05 % (of k_n) and alpha within
  // 0.05 deg of the truth, the angle within 1 % of -int Omega dt), the runner exiting cleanly.
  const json& idj = report["identified"];
  const double dh = idj.value("h_rel_pct", NAN) - report["truth"]["h_rel_pct"].get<double>();
  const double da = idj.value("alpha_deg", NAN) - report["truth"]["alpha_deg"].get<double>();
  const double rel = report["operate"]["angle_error_rel"].get<double>();
  const bool id_ok = std::abs(dh) <= demo.pass_h_rel_pct && std::abs(da) <= demo.pass_alpha_deg;
  const bool angle_ok = t0 > 0 && std::abs(rel) < demo.pass_angle_rel;
  report["pass"] = {{"identified", id_ok}, {"angle", angle_ok}, {"runner_exit", rt_rc == 0}};
  std::ofstream(out / "report.json") << report.dump(2) << "\n";
  angle_csv.close();  // complete before the plots read it
  {
    const std::string cmd = "/usr/bin/python3 '" + (fs::path(GYRO_HIL_SOURCE_DIR) / "tools/plots/demo_plots.py").string() +
                            "' '" + out.string() + "'";
    if (std::system(cmd.c_str()) != 0)
      std::fprintf(stderr, "warning: plotting failed (%s); the data is in %s\n", cmd.c_str(), out.c_str());
    else
      std::printf("plots: %s/demo_identification.png, demo_voltages.png, demo_angle.png\n", out.c_str());
  }
  if (!json_path.empty()) std::ofstream(json_path) << report.dump(2) << "\n";
  const bool ok = rt_rc == 0 && id_ok && angle_ok;
  std::printf("%s: identification %s (h %+.4f %%, alpha %+.4f deg; limits %g, %g), angle %s (%.3f %%; limit %g %%), "
              "runner exit %d\n", ok ? "PASS" : "FAIL", id_ok ? "ok" : "OUT", dh, da, demo.pass_h_rel_pct,
              demo.pass_alpha_deg, angle_ok ? "ok" : "OUT", 100 * rel, 100 * demo.pass_angle_rel, rt_rc);
  return ok ? 0 : 1;
}

}  // namespace gyro::hil
