#include "gyro/emulator/emulator_config.hpp"

#include <cmath>
#include <limits>
#include <sstream>
#include <toml++/toml.h>

namespace gyro::emu {

const char* to_string(Mode m) { return m == Mode::Lockstep ? "lockstep" : "realtime"; }

// --- configuration -------------------------------------------------------------------

namespace {

std::string at(const std::string& source, const toml::table& t, const std::string& key) {
  if (const auto* n = t.get(key)) return source + ":" + std::to_string(n->source().begin.line);
  return source;
}

EmulatorOptions read_emulator_table(const toml::table& t, const std::string& src,
                                    const bus::BusConfig& bus, const DeviceParams& dev) {
  EmulatorOptions o;
  TableReader r(t, "emulator.", src);
  auto fail = [&](const std::string& key, const std::string& why) {
    throw ConfigError(at(src, t, key) + ": emulator." + key + ": " + why);
  };
  const std::string mode = r.text("mode", "lockstep");
  if (mode == "lockstep") o.mode = Mode::Lockstep;
  else if (mode == "realtime") o.mode = Mode::Realtime;
  else fail("mode", "must be \"lockstep\" or \"realtime\" (got \"" + mode + "\")");
  auto finite_positive = [&](const std::string& key, double dflt) {
    const double v = r.number(key, dflt);
    if (!(std::isfinite(v) && v > 0)) fail(key, "must be finite and > 0");
    return v;
  };
  auto finite_nonneg = [&](const std::string& key, double dflt) {
    const double v = r.number(key, dflt);
    if (!(std::isfinite(v) && v >= 0)) fail(key, "must be finite and >= 0");
    return v;
  };
  o.control_rate_Hz = finite_positive("control_rate_Hz", o.control_rate_Hz);
  o.noise_m = finite_nonneg("noise_m", o.noise_m);
  o.capacitance_quantum_fF = finite_nonneg("capacitance_quantum_fF", o.capacitance_quantum_fF);
  o.time_scale = finite_positive("time_scale", o.time_scale);
  o.deadline_s = finite_positive("deadline_s", o.deadline_s);
  o.voltage_limit_V = finite_positive("voltage_limit_V", o.voltage_limit_V);
  const double seed = r.number("seed", 1);
  if (!(seed >= 0 && seed <= 9007199254740992.0 && std::floor(seed) == seed))
    fail("seed", "must be a non-negative integer");
  o.seed = static_cast<std::uint64_t>(seed);
  o.x0_m = r.number("x0_m", 0);
  if (!(std::isfinite(o.x0_m) && std::abs(o.x0_m) < 0.5 * dev.el.d_m))
    fail("x0_m", "must be finite and below half the gap d = " + std::to_string(dev.el.d_m) +
                     " m");
  const double node = r.number("node", 1);
  if (!(node >= 0 && std::floor(node) == node && node < 1e6))
    fail("node", "must be a non-negative integer");
  o.node = static_cast<std::size_t>(node);
  if (bus.transport == "udp" && o.node >= bus.udp_ports.size())
    fail("node", "must index bus.udp_ports (" + std::to_string(bus.udp_ports.size()) +
                     " ports, got " + std::to_string(o.node) + ")");
  r.finish();
  return o;
}

}  // namespace

EmulatorConfig parse_emulator_config(const std::string& text, const std::string& source) {
  EmulatorConfig c;
  c.model = parse_model_config(text, source, {"bus", "emulator", "runner", "demo"});
  c.bus = bus::parse_bus_config(text, source);
  toml::table root;
  parse_toml(text, source, root);
  if (const toml::table* t = config_table(root, "emulator", source)) {
    c.emulator = read_emulator_table(*t, source, c.bus, c.model.device);
  } else if (c.bus.transport == "udp" && c.emulator.node >= c.bus.udp_ports.size()) {
    throw ConfigError(source + ": emulator.node: must index bus.udp_ports");
  }
  return c;
}

EmulatorConfig load_emulator_config(const std::string& path) {
  return parse_emulator_config(read_config_file(path), path);
}

}  // namespace gyro::emu
