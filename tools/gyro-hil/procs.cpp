#include "procs.hpp"

#include "gyro/bus/udp_bus.hpp"
#include "gyro/emulator/emulator_config.hpp"
#include "gyro/runner/runner_config.hpp"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <thread>

extern char** environ;

namespace gyro::hil {

namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

pid_t spawn(const std::vector<std::string>& args, const fs::path& log) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0) throw std::runtime_error("cannot start " + args[0] + ": " + std::strerror(rc));
  return pid;
}

int exit_code(int st) { return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st); }

bool try_wait(pid_t pid, int& rc) {
  int st = 0;
  if (waitpid(pid, &st, WNOHANG) != pid) return false;
  rc = exit_code(st);
  return true;
}

int wait_for(pid_t pid, double timeout_s) {
  const auto end = Clock::now() + std::chrono::duration<double>(timeout_s);
  int rc = -1;
  while (Clock::now() < end) {
    if (try_wait(pid, rc)) return rc;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  kill(pid, SIGKILL);
  int st = 0;
  waitpid(pid, &st, 0);
  return -1;
}

int stop_process(pid_t pid, int sig, double timeout_s) {
  kill(pid, sig);
  return wait_for(pid, timeout_s);
}

json last_json_object(const fs::path& file, std::size_t tail_bytes) {
  std::ifstream f(file);
  if (!f) return json(json::value_t::discarded);
  f.seekg(0, std::ios::end);
  const auto size = static_cast<long long>(f.tellg());
  f.seekg(std::max(0LL, size - static_cast<long long>(tail_bytes)));
  json last(json::value_t::discarded);
  for (std::string line; std::getline(f, line);) {
    json j = json::parse(line, nullptr, false);
    if (!j.is_discarded() && j.is_object()) last = std::move(j);
  }
  return last;
}

json read_json(const fs::path& p) {
  std::ifstream f(p);
  if (!f) return json::object();
  json j = json::parse(f, nullptr, false);
  return j.is_object() ? j : json::object();
}

fs::path exe_dir() { return fs::canonical("/proc/self/exe").parent_path(); }

std::vector<std::uint16_t> free_udp_ports(std::size_t n) {
  std::string err;
  const auto g = bus::UdpBus::open_group(n, err);
  if (g.size() != n) throw std::runtime_error(err);
  std::vector<std::uint16_t> ports;
  for (const auto& b : g) ports.push_back(b->local_port());
  return ports;
}

const params::Table<DemoOptions>& demo_table() {
  static const auto t = [] {
    params::Table<DemoOptions> t("demo", "gyro-hil demo and record: the third node's run");
    using D = DemoOptions;
    t.text("transport", &D::transport, {"auto", "udp", "socketcan"},
           "auto: SocketCAN on bus.interface when it opens and carries CAN FD, else the UDP bus");
    t.real("operate_s", &D::operate_s, "s", params::positive(), "device seconds of OPERATE");
    t.real("perturb_h_rel", &D::perturb_h_rel, "1", params::any(), "in-run perturbation h2/kn added during OPERATE");
    t.real("perturb_alpha_deg", &D::perturb_alpha_deg, "deg", params::any(), "its axis");
    t.real("perturb_at", &D::perturb_at, "1", params::between(0, 1), "when: this fraction of operate_s");
    t.real("limit_s", &D::limit_s, "s", params::positive(), "wall seconds allowed to reach the end of OPERATE");
    t.real("pass_h_rel_pct", &D::pass_h_rel_pct, "%", params::positive(), "pass: identified h/kn within this of the truth");
    t.real("pass_alpha_deg", &D::pass_alpha_deg, "deg", params::positive(), "pass: identified alpha within this");
    t.real("pass_angle_rel", &D::pass_angle_rel, "1", params::positive(), "pass: angle within this fraction of -int Omega dt");
    t.real("pass_track_deg", &D::pass_track_deg, "deg", params::positive(),
           "front end, pass: max |phi - true pattern angle| after the first 10 ms of OPERATE");
    t.real("pass_load_rel", &D::pass_load_rel, "1", params::positive(),
           "front end, pass: bus load counted from the log within this fraction of gyro-rt's stated worst case");
    return t;
  }();
  return t;
}

std::vector<const params::TableBase*> hil_tables() {
  std::vector<const params::TableBase*> t = emu::emulator_tables();
  t.push_back(&runner_table());
  t.push_back(&demo_table());
  return t;
}

HilConfig load_hil_config(const std::string& path, const std::vector<std::string>& sets) {
  const params::Document doc = params::Document::load(path, params::parse_overrides(sets));
  std::set<std::string> tables{"analyze"};
  for (const auto* t : hil_tables()) tables.insert(t->name());
  doc.check_tables(tables);
  const emu::EmulatorConfig ec = emu::read_emulator_config(doc);
  read_runner_setup(doc);
  HilConfig c;
  c.model = ec.model;
  c.bus = ec.bus;
  c.loop = bus::read_loop_config(doc);
  c.frontend = ec.frontend;
  doc.read(demo_table(), c.demo);
  return c;
}

std::string default_config() { return std::string(GYRO_HIL_SOURCE_DIR) + "/config/gyro-hil.toml"; }

std::vector<std::string> config_args(const std::string& path, const std::vector<std::string>& sets) {
  std::vector<std::string> a{"--config", path};
  for (const auto& s : sets) {
    a.push_back("--set");
    a.push_back(s);
  }
  return a;
}

std::vector<std::string> command(const fs::path& bin, const std::vector<std::string>& cfg_args,
                                 const std::vector<std::string>& rest) {
  std::vector<std::string> a{bin.string()};
  a.insert(a.end(), cfg_args.begin(), cfg_args.end());
  a.insert(a.end(), rest.begin(), rest.end());
  return a;
}

std::string ports_set(const std::vector<std::uint16_t>& ports) {
  std::string list;
  for (std::size_t i = 0; i < ports.size(); ++i) list += (i ? ", " : "") + std::to_string(ports[i]);
  return "bus.udp_ports=[" + list + "]";
}

std::vector<std::string> two_node_sets(const std::vector<std::string>& sets, const std::vector<std::uint16_t>& ports) {
  // Later ones win.  x0_m first, a default the user may change: ringing from the start,
  // so the integrator does real work from the first period.  The ports (held free for
  // the children) and the transport last.
  std::vector<std::string> s{"emulator.x0_m=1e-7"};
  s.insert(s.end(), sets.begin(), sets.end());
  s.push_back(ports_set(ports));
  s.push_back("bus.transport=udp");
  return s;
}

json last_json_line(const fs::path& log) {
  std::ifstream f(log);
  std::string line, last;
  while (std::getline(f, line))
    if (!line.empty() && line[0] == '{') last = line;
  return json::parse(last, nullptr, false);
}

void remove_stale_reports(const fs::path& out) {
  for (const char* f : {"runner.json", "emulator.json"}) fs::remove(out / f);
}

fs::path emulator_binary() { return exe_dir() / "gyro-emulator"; }
fs::path runner_binary() { return exe_dir() / "gyro-rt"; }

}  // namespace gyro::hil
