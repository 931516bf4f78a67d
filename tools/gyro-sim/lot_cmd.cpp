// gyro-sim lot and lot-summary: a lot study on this machine's cores (threads over
// gyro_lot's run_device), or on a Dask cluster through tools/lot/lot_dask.py; the rows,
// the summary JSON and the plots.
#include "lot_cmd.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <thread>

#include "lot.hpp"

namespace gyro {

namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

fs::path source_dir() {
  if (const char* s = std::getenv("GYRO_HIL_SOURCE")) return fs::path(s);
  return fs::path(GYRO_HIL_SOURCE_DIR);
}

double cpu_seconds() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return static_cast<double>(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
}

json dist_json(const lot::Dist& d) {
  if (d.kind == "fixed") return {{"kind", d.kind}, {"value", d.value}};
  if (d.kind == "uniform") return {{"kind", d.kind}, {"lo", d.lo}, {"hi", d.hi}};
  return {{"kind", d.kind}, {"mean", d.mean}, {"sd", d.sd}};
}

json summary_json(const lot::LotSpec& lot, const lot::Summary& s) {
  const auto& sp = lot.spread;
  json by = json::object();
  for (const auto& [r, n] : s.by_reason)
    if (r != lot::Reason::Pass) by[lot::to_string(r)] = n;
  return {{"lot", {{"name", lot.name}, {"file", lot.source}, {"seed", lot.seed}, {"devices", lot.devices}}},
          {"spec",
           {{"angle_error_max_rel", lot.spec.angle_error_max_rel},
            {"residual_h_max_rel", lot.spec.residual_h_max_rel},
            {"voltage_limit_V", lot.spec.voltage_limit_V}}},
          {"spread",
           {{"h_rel", dist_json(sp.h_rel)}, {"alpha_deg", dist_json(sp.alpha_deg)}, {"Q", dist_json(sp.Q)},
            {"damping_mismatch", dist_json(sp.damping_mismatch)}, {"theta_tau_deg", dist_json(sp.theta_tau_deg)},
            {"k3_shift_rel", dist_json(sp.k3_shift_rel)}, {"gap_rel", dist_json(sp.gap_rel)},
            {"overlap_rel", dist_json(sp.overlap_rel)}, {"noise_m", dist_json(sp.noise_m)}}},
          {"devices", s.devices},
          {"passed", s.passed},
          {"yield", s.yield},
          {"yield_ci95", {s.ci_lo, s.ci_hi}},
          {"ci_method", "Wilson score interval, 95 %"},
          {"failures", by}};
}

void print_summary(const lot::LotSpec& lot, const lot::Summary& s) {
  std::printf("lot %s: %lld devices, %lld pass: yield %.2f %% (95 %% CI %.2f .. %.2f %%)\n", lot.name.c_str(),
              static_cast<long long>(s.devices), static_cast<long long>(s.passed), 100 * s.yield, 100 * s.ci_lo,
              100 * s.ci_hi);
  for (const auto& [r, n] : s.by_reason)
    if (r != lot::Reason::Pass && n > 0) std::printf("  %-22s %lld\n", lot::to_string(r), static_cast<long long>(n));
}

void run_plots(const fs::path& dir, bool quiet) {
  const std::string cmd = "/usr/bin/python3 '" + (source_dir() / "tools/plots/lot_plots.py").string() + "' '" +
                          dir.string() + "'";
  if (std::system(cmd.c_str()) != 0) std::fprintf(stderr, "gyro-sim: the plotting script failed\n");
  else if (!quiet) std::printf("plots: %s/lot_*.png\n", dir.string().c_str());
}

void write_json(const fs::path& p, const json& j) {
  std::ofstream f(p);
  f << j.dump(2) << "\n";
  if (!f) throw std::runtime_error(p.string() + ": cannot write");
}

// Exec the Dask driver (never returns on success).
[[noreturn]] void exec_dask(const LotOptions& o) {
  const std::string script = (source_dir() / "tools/lot/lot_dask.py").string();
  const std::string self = fs::canonical("/proc/self/exe").string();
  std::vector<std::string> args = {"/usr/bin/python3", script, o.lot_path, "--out", o.out_dir,
                                   "--scheduler", o.scheduler, "--gyro-sim", self};
  if (o.batch > 0) args.insert(args.end(), {"--batch", std::to_string(o.batch)});
  for (const auto& s : o.sets) args.insert(args.end(), {"--set", s});
  if (o.quiet) args.emplace_back("--quiet");
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  std::fflush(stdout);
  execv(argv[0], argv.data());
  throw std::runtime_error("cannot run " + script + " with /usr/bin/python3");
}

}  // namespace

int cmd_lot(const LotOptions& o) {
  if (o.print_config) {
    lot::print_lot_config(std::cout);
    return 0;
  }
  if (o.lot_path.empty()) throw std::invalid_argument("lot: a lot file is required");
  const lot::LotSpec lot = lot::load_lot(o.lot_path, o.sets);
  if (o.device >= 0) {  // one device alone, as any run computes it
    const lot::DeviceResult r = lot::run_device(lot, o.device);
    lot::write_rows_header(std::cout);
    lot::write_row(std::cout, r);
    return 0;
  }
  if (o.out_dir.empty()) throw std::invalid_argument("lot: --out DIR is required");
  if (!o.scheduler.empty()) {
    if (o.first >= 0 || o.count >= 0 || o.rows_only)
      throw std::invalid_argument("lot: --scheduler runs the whole lot (no --first/--count/--rows-only)");
    exec_dask(o);
  }
  const std::int64_t first = o.first >= 0 ? o.first : 0;
  const std::int64_t count = o.count >= 0 ? o.count : lot.devices - first;
  if (first >= lot.devices || count < 1 || first + count > lot.devices)
    throw std::invalid_argument("lot: devices " + std::to_string(first) + " .. " + std::to_string(first + count - 1) +
                                " are not in the lot (0 .. " + std::to_string(lot.devices - 1) + ")");
  const bool partial = first != 0 || count != lot.devices;
  if (partial && !o.rows_only) throw std::invalid_argument("lot: a part of the lot (--first/--count) needs --rows-only");
  const unsigned hw = std::max(1u, std::thread::hardware_concurrency());
  const unsigned jobs = o.jobs > 0 ? static_cast<unsigned>(o.jobs) : hw;
  fs::create_directories(o.out_dir);

  std::vector<lot::DeviceResult> rows(static_cast<std::size_t>(count));
  std::atomic<std::int64_t> next{0}, done{0};
  const auto t0 = std::chrono::steady_clock::now();
  const double cpu0 = cpu_seconds();
  std::vector<std::thread> pool;
  for (unsigned j = 0; j < jobs; ++j)
    pool.emplace_back([&] {
      for (std::int64_t k; (k = next.fetch_add(1)) < count;) {
        rows[static_cast<std::size_t>(k)] = lot::run_device(lot, first + k);
        done.fetch_add(1);
      }
    });
  const auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  while (done.load() < count) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    if (o.quiet) continue;
    const double t = elapsed(), n = static_cast<double>(done.load());
    const double rate = t > 0 ? n / t : 0;
    std::fprintf(stderr, "\r  lot %s: %lld/%lld devices, %.1f devices/s, %.0f s left   ", lot.name.c_str(),
                 static_cast<long long>(done.load()), static_cast<long long>(count), rate,
                 rate > 0 ? (static_cast<double>(count) - n) / rate : 0.0);
  }
  for (auto& th : pool) th.join();
  if (!o.quiet) std::fprintf(stderr, "\n");
  const double wall = elapsed(), cpu = cpu_seconds() - cpu0;
  {
    std::ofstream f(fs::path(o.out_dir) / "devices.csv");
    lot::write_rows_header(f);
    for (const auto& r : rows) lot::write_row(f, r);
    if (!f) throw std::runtime_error(o.out_dir + "/devices.csv: cannot write");
  }
  if (o.rows_only) return 0;
  const lot::Summary s = lot::summarize(lot, rows);
  json j = summary_json(lot, s);
  const double per_dev = cpu / static_cast<double>(count);
  j["run"] = {{"engine", "threads"},
              {"jobs", jobs},
              {"wall_s", wall},
              {"cpu_s", cpu},
              {"devices_per_s", static_cast<double>(count) / wall},
              {"devices_per_s_per_core", 1.0 / per_dev},
              {"cpu_s_per_device", per_dev},
              {"estimate_1e5_devices_s", {{"one_core", 1e5 * per_dev}, {"this_machine", 1e5 * per_dev / hw}}}};
  write_json(fs::path(o.out_dir) / "summary.json", j);
  print_summary(lot, s);
  std::printf("  %lld devices in %.1f s on %u threads: %.1f devices/s, %.3f CPU s a device (%.1f devices/s a core)\n",
              static_cast<long long>(count), wall, jobs, static_cast<double>(count) / wall, per_dev, 1.0 / per_dev);
  run_plots(o.out_dir, o.quiet);
  return 0;
}

int cmd_lot_summary(const LotOptions& o) {
  if (o.lot_path.empty() || o.rows_path.empty() || o.out_dir.empty())
    throw std::invalid_argument("lot-summary: LOT.toml, --rows FILE and --out DIR are required");
  const lot::LotSpec lot = lot::load_lot(o.lot_path, o.sets);
  const std::vector<lot::DeviceResult> rows = lot::read_rows(o.rows_path);
  const lot::Summary s = lot::summarize(lot, rows);
  fs::create_directories(o.out_dir);
  const fs::path rows_out = fs::path(o.out_dir) / "devices.csv";
  if (!fs::exists(rows_out) || !fs::equivalent(rows_out, o.rows_path)) fs::copy_file(o.rows_path, rows_out, fs::copy_options::overwrite_existing);
  write_json(fs::path(o.out_dir) / "summary.json", summary_json(lot, s));
  print_summary(lot, s);
  run_plots(o.out_dir, o.quiet);
  return 0;
}

}  // namespace gyro
