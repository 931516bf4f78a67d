// gyro-hil demo: the emulator and the runner as two processes on one bus, with this
// process as a third node that sends the commands, records a candump -L log of
// everything, and reports.
#include <signal.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "gyro/bus/candump.hpp"
#include "gyro/bus/codec.hpp"
#include "gyro/bus/udp_bus.hpp"
#include "gyro/config.hpp"
#include "procs.hpp"

namespace gyro::hil {

using json = nlohmann::json;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

int cmd_demo(const std::string& cfg_tmpl, const std::string& out_dir, const std::string& json_path,
             double operate_s) {
  const fs::path out(out_dir);
  fs::create_directories(out);
  // Three nodes: 0 the runner, 1 the emulator, 2 this monitor.  Take free ports, keep ours.
  std::string err;
  auto group = bus::UdpBus::open_group(3, err);
  if (group.size() != 3) throw std::runtime_error(err);
  std::vector<std::uint16_t> ports{group[0]->local_port(), group[1]->local_port(), group[2]->local_port()};
  std::unique_ptr<bus::UdpBus> me = std::move(group[2]);
  group.clear();  // free ports 0 and 1 for the children
  const fs::path run_cfg = out / "demo-run.toml";
  write_run_config(cfg_tmpl, run_cfg, ports);
  const ModelConfig mc = load_model_config(run_cfg.string(), {"bus", "emulator", "runner", "demo"});
  const bus::BusConfig bc = bus::load_bus_config(run_cfg.string());
  const bus::FrameCodec codec(bc);

  const fs::path emu_bin = emulator_binary();
  const fs::path rt_bin = runner_binary();
  std::printf("gyro-hil demo: emulator and runner on the UDP bus (cannelloni v2 framing) at 127.0.0.1:%u,%u; "
              "monitor at :%u\n", ports[0], ports[1], ports[2]);
  std::printf("device: h/kn = %.1f %%, alpha = %.1f deg, Q = %.0f; rotation %.0f rad/s; log %s\n",
              100 * mc.device.h_N_per_m / mc.device.kn_N_per_m, rad2deg(mc.device.alpha_rad), mc.device.Q(),
              mc.rotation.rate(0), (out / "bus.log").c_str());
  const pid_t emu = spawn({emu_bin.string(), "--config", run_cfg.string(), "--stats-json", (out / "emulator.json").string()},
                          out / "emulator.out");
  const pid_t rt = spawn({rt_bin.string(), "--config", run_cfg.string(), "--json", (out / "runner.json").string()},
                         out / "runner.out");

  std::ofstream logf(out / "bus.log");
  bus::CandumpWriter log(logf, 256);
  std::ofstream angle_csv(out / "angle.csv");
  angle_csv << "t_s,phi_rad,a_m,b_m\n";
  std::vector<std::string> states;
  bus::RunState state = bus::RunState::Idle;
  bool started = false, perturbed = false, stopping = false;
  double t_op0 = -1, t_dev = 0;
  std::uint8_t cmd_seq = 0;
  auto send_cmd = [&](bus::CommandCode c, double a0 = 0, double a1 = 0) {
    bus::Command cmd;
    cmd.seq = cmd_seq++;
    cmd.code = c;
    cmd.arg = {a0, a1, 0};
    bus::CanFrame f;
    codec.encode(cmd, f);
    me->send(f);
    const auto now = std::chrono::system_clock::now().time_since_epoch();
    log.write(std::chrono::duration_cast<std::chrono::microseconds>(now).count(), bc.interface, f);
  };
  json params_first, params_verified;
  std::uint64_t frames = 0;
  const auto t_begin = Clock::now();
  const double limit_s = 600;
  auto last_progress = Clock::now();
  auto last_start = Clock::now();
  while (true) {
    bus::CanFrame f;
    std::int64_t rx_ns = 0;
    const auto st = me->receive(f, std::chrono::milliseconds(20), &rx_ns);
    const double wall = std::chrono::duration<double>(Clock::now() - t_begin).count();
    if (st == bus::IoStatus::Ok) {
      ++frames;
      log.write(rx_ns / 1000, bc.interface, f);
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
          if (t_op0 < 0) t_op0 = t;
          angle_csv << t << "," << a->phi_rad << "," << a->a_m << "," << a->b_m << "\n";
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
    if (t_op0 >= 0 && !perturbed && t_dev >= t_op0 + 0.5 * operate_s) {
      send_cmd(bus::CommandCode::AddPerturbation, 0.01, deg2rad(30));  // the paper's further 1 %
      perturbed = true;
    }
    if (!stopping && t_op0 >= 0 && t_dev >= t_op0 + operate_s) stopping = true;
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
  log.flush();
  const json rj = read_json(out / "runner.json"), ej = read_json(out / "emulator.json");

  json report;
  report["transport"] = "udp";
  report["interface"] = "127.0.0.1:" + std::to_string(ports[0]) + "," + std::to_string(ports[1]);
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
                       {"perturbation_added", perturbed}};
  const json rb = rj.value("bus", json::object());
  report["bus"] = {{"frames_sent", rb.value("frames_sent", 0)}, {"frames_received", rb.value("frames_received", 0)},
                   {"frames_lost", rb.value("frames_lost", 0)}, {"bad_frames", rb.value("bad_frames", 0)},
                   {"log_lines", log.lines()}};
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
  std::ofstream(out / "report.json") << report.dump(2) << "\n";
  if (!json_path.empty()) std::ofstream(json_path) << report.dump(2) << "\n";
  const bool ok = rt_rc == 0 && t0 > 0 && std::abs(report["operate"]["angle_error_rel"].get<double>()) < 0.01;
  return ok ? 0 : 1;
}

}  // namespace gyro::hil
