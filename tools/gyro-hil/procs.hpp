// Process helpers shared by the gyro-hil subcommands: start the emulator and the runner
// as child processes, wait for them, and the configuration they run from (the one file
// plus --set overrides; no run writes a configuration file of its own).
#pragma once

#include <sys/types.h>

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "gyro/bus/bus_config.hpp"
#include "gyro/model/config.hpp"
#include "gyro/params/param_table.hpp"

namespace gyro::hil {

// The [demo] table: gyro-hil demo and record, the third node on the bus.
struct DemoOptions {
  std::string transport = "auto";  // auto | udp | socketcan (on bus.interface)
  double operate_s = 0.1;          // device seconds of OPERATE
  double perturb_h_rel = 0.01;     // AddPerturbation half way through OPERATE ...
  double perturb_alpha_deg = 30;   // ... on this axis
  double perturb_at = 0.5;         // ... at this fraction of operate_s
  double limit_s = 600;            // wall seconds to reach the end of OPERATE
  double pass_h_rel_pct = 0.05;    // pass: identified h/kn within this of the truth (% of kn)
  double pass_alpha_deg = 0.05;    // pass: identified alpha within this
  double pass_angle_rel = 0.01;    // pass: angle within this fraction of -int Omega dt
  double pass_track_deg = 1.0;     // front end: max |phi - true pattern angle| after 10 ms of OPERATE
  double pass_load_rel = 0.02;     // front end: counted bus load within this fraction of gyro-rt's stated
};
const params::Table<DemoOptions>& demo_table();
// Every table of the one file, in order (what `gyro-hil ... --print-config` prints).
std::vector<const params::TableBase*> hil_tables();

struct HilConfig {
  ModelConfig model;
  bus::BusConfig bus;
  bus::LoopConfig loop;
  bus::FrontEndLinkConfig frontend;
  DemoOptions demo;
};
// Reads the file with `sets` as the processes will (each of their tables is checked here,
// so a bad file or --set fails before anything starts).  Throws gyro::ConfigError.
HilConfig load_hil_config(const std::string& path, const std::vector<std::string>& sets);
// config/gyro-hil.toml of the source tree.
std::string default_config();
// --config PATH --set S... for a child process.
std::vector<std::string> config_args(const std::string& path, const std::vector<std::string>& sets);
// bin --config PATH --set S... rest...
std::vector<std::string> command(const std::filesystem::path& bin, const std::vector<std::string>& cfg_args,
                                 const std::vector<std::string>& rest);
// "bus.udp_ports=[p0, p1, ...]".
std::string ports_set(const std::vector<std::uint16_t>& ports);
// Two nodes on `ports` (runner 0, emulator 1) and a ringing start: what bench, soak and
// latency run.
std::vector<std::string> two_node_sets(const std::vector<std::string>& sets, const std::vector<std::uint16_t>& ports);

// posix_spawn with stdout and stderr to `log`.  Throws on failure.
pid_t spawn(const std::vector<std::string>& args, const std::filesystem::path& log);
// Exit code, 128+signal, or -1 after killing it at the timeout (a hang).
int wait_for(pid_t pid, double timeout_s);
// The exit code of a waitpid status: the code, or 128+signal.
int exit_code(int wait_status);
// Without blocking: true (and `rc`, as exit_code) once `pid` has ended.
bool try_wait(pid_t pid, int& rc);
// Sends `sig` and waits as wait_for: the exit code, or -1 when it had to be killed.
int stop_process(pid_t pid, int sig, double timeout_s);
// A JSON object file; an empty object when it is missing or not an object (so .value()
// lookups give their defaults and the verdicts fail on them).
nlohmann::json read_json(const std::filesystem::path& p);
std::filesystem::path exe_dir();
// Binaries of the build tree, next to this one.
std::filesystem::path emulator_binary();
std::filesystem::path runner_binary();
// Ports free now on 127.0.0.1 (bound, then released for the children to bind).
std::vector<std::uint16_t> free_udp_ports(std::size_t n);
// The last line of a tool's output that is a JSON object; discarded (is_discarded()) when
// there is none or it does not parse.
nlohmann::json last_json_line(const std::filesystem::path& log);
// The last complete line of a JSON-lines file that parses as an object, from its last
// `tail_bytes` (a progress file grows all run long); discarded when there is none.  A
// line being written as we read does not parse and is skipped.
nlohmann::json last_json_object(const std::filesystem::path& file, std::size_t tail_bytes = 8192);
// Removes runner.json and emulator.json from `out` (before a run writes its own).
void remove_stale_reports(const std::filesystem::path& out);
}  // namespace gyro::hil
