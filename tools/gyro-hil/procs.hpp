// Process helpers shared by the gyro-hil subcommands: start the emulator and the runner
// as child processes, wait for them, and write a run's configuration with free ports.
#pragma once

#include <sys/types.h>

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace gyro::hil {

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
// The two-node template for `cfg` (config/demo.toml has three nodes: bench.toml beside it).
std::string two_node_template(const std::string& cfg);
// The last line of a tool's output that is a JSON object; discarded (is_discarded()) when
// there is none or it does not parse.
nlohmann::json last_json_line(const std::filesystem::path& log);
// The last complete line of a JSON-lines file that parses as an object, from its last
// `tail_bytes` (a progress file grows all run long); discarded when there is none.  A
// line being written as we read does not parse and is skipped.
nlohmann::json last_json_object(const std::filesystem::path& file, std::size_t tail_bytes = 8192);
// Removes runner.json and emulator.json from `out` (before a run writes its own).
void remove_stale_reports(const std::filesystem::path& out);
// The template with [bus] udp_ports replaced by `ports`.
void write_run_config(const std::filesystem::path& tmpl, const std::filesystem::path& out,
                      const std::vector<std::uint16_t>& ports);

}  // namespace gyro::hil
