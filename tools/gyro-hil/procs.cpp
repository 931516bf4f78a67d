#include "procs.hpp"

#include "gyro/bus/udp_bus.hpp"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <fstream>
#include <regex>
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

// The run's configuration: the template with the UDP ports replaced by free ones.
void write_run_config(const fs::path& tmpl, const fs::path& out, const std::vector<std::uint16_t>& ports) {
  std::string list;
  for (std::size_t i = 0; i < ports.size(); ++i) list += (i ? ", " : "") + std::to_string(ports[i]);
  std::ifstream in(tmpl);
  if (!in) throw std::runtime_error(tmpl.string() + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  std::string text = ss.str();
  const std::regex re(R"(udp_ports\s*=\s*\[[^\]]*\])");
  const std::string repl = "udp_ports = [" + list + "]";
  if (!std::regex_search(text, re)) throw std::runtime_error(tmpl.string() + ": [bus] needs udp_ports");
  text = std::regex_replace(text, re, repl);
  std::ofstream(out) << text;
}

std::vector<std::uint16_t> free_udp_ports(std::size_t n) {
  std::string err;
  const auto g = bus::UdpBus::open_group(n, err);
  if (g.size() != n) throw std::runtime_error(err);
  std::vector<std::uint16_t> ports;
  for (const auto& b : g) ports.push_back(b->local_port());
  return ports;
}

std::string two_node_template(const std::string& cfg) {
  const fs::path p(cfg);
  return p.filename() == "demo.toml" ? (p.parent_path() / "bench.toml").string() : cfg;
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
