#include "gyro/bus/bus_config.hpp"

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <toml++/toml.h>

#include "gyro/params/config_file.hpp"

namespace gyro::bus {

namespace {

std::string where(const std::string& source, const toml::node& n) {
  return source + ":" + std::to_string(n.source().begin.line);
}

std::uint32_t integer(TableReader& r, const toml::table& t, const std::string& key,
                      std::uint32_t dflt, std::uint32_t max, const std::string& source) {
  const double v = r.number(key, dflt);
  if (!(v >= 0 && v <= max && std::floor(v) == v)) {
    std::ostringstream os;
    os << where(source, *t.get(key)) << ": bus." << key << ": must be an integer in 0.."
       << max << " (got " << v << ")";
    throw ConfigError(os.str());
  }
  return static_cast<std::uint32_t>(v);
}

std::vector<std::int64_t> int_array(const toml::table& t, const std::string& key,
                                    const std::string& source) {
  const toml::node* n = t.get(key);
  const toml::array* a = n->as_array();
  if (!a) throw ConfigError(where(source, *n) + ": bus." + key + ": must be an array");
  std::vector<std::int64_t> out;
  for (const auto& e : *a) {
    // is_integer() first: value<int64_t>() of a float such as 65e35 converts it (UB).
    if (!e.is_integer())
      throw ConfigError(where(source, e) + ": bus." + key + ": elements must be integers");
    out.push_back(e.as_integer()->get());
  }
  return out;
}

std::array<std::uint8_t, 8> electrode_map(const toml::table& t, const std::string& key,
                                          const std::array<std::uint8_t, 8>& dflt,
                                          const std::string& source) {
  if (!t.contains(key)) return dflt;
  const auto v = int_array(t, key, source);
  const std::string at = where(source, *t.get(key)) + ": bus." + key + ": ";
  if (v.size() != 8) throw ConfigError(at + "must list 8 electrodes (0..7)");
  std::array<std::uint8_t, 8> m{};
  std::set<std::int64_t> seen;
  for (std::size_t k = 0; k < 8; ++k) {
    if (v[k] < 0 || v[k] > 7 || !seen.insert(v[k]).second)
      throw ConfigError(at + "must be a permutation of 0..7");
    m[k] = static_cast<std::uint8_t>(v[k]);
  }
  return m;
}

}  // namespace

BusConfig read_bus_table(const toml::table& t, const std::string& source) {
  BusConfig c;
  TableReader r(t, "bus.", source);
  c.transport = r.text("transport", c.transport);
  if (c.transport != "udp" && c.transport != "socketcan")
    throw ConfigError(where(source, *t.get("transport")) +
                      ": bus.transport: must be \"udp\" or \"socketcan\" (got \"" +
                      c.transport + "\")");
  c.interface = r.text("interface", c.interface);
  c.udp_host = r.text("udp_host", c.udp_host);
  if (t.contains("udp_ports")) {
    r.mark("udp_ports");
    const auto v = int_array(t, "udp_ports", source);
    const std::string at = where(source, *t.get("udp_ports")) + ": bus.udp_ports: ";
    if (v.size() < 2) throw ConfigError(at + "needs at least two ports (one per node)");
    std::set<std::int64_t> seen;
    c.udp_ports.clear();
    for (auto p : v) {
      if (p < 1 || p > 65535) throw ConfigError(at + "ports must be in 1..65535");
      if (!seen.insert(p).second) throw ConfigError(at + "duplicate port " + std::to_string(p));
      c.udp_ports.push_back(static_cast<std::uint16_t>(p));
    }
  }
  c.extended_ids = r.flag("extended_ids", c.extended_ids);
  c.brs = r.flag("brs", c.brs);
  const std::uint32_t max_id = c.extended_ids ? 0x1FFFFFFFU : 0x7FFU;
  struct Id { const char* key; std::uint32_t* v; };
  const Id ids[] = {{"command_id", &c.ids.command}, {"drive_id", &c.ids.drive},
                    {"sample_id", &c.ids.sample},   {"status_id", &c.ids.status},
                    {"params_id", &c.ids.params},   {"angle_id", &c.ids.angle}};
  std::set<std::uint32_t> used;
  for (const Id& id : ids) {
    *id.v = integer(r, t, id.key, *id.v, max_id, source);
    if (!used.insert(*id.v).second) {
      const toml::node* n = t.get(id.key);
      throw ConfigError((n ? where(source, *n) : source) + ": bus." + id.key +
                        ": duplicate frame ID");
    }
  }
  c.capacitance_lsb_fF = r.positive("capacitance_lsb_fF", c.capacitance_lsb_fF);
  c.capacitance_offset_fF = r.number("capacitance_offset_fF", c.capacitance_offset_fF);
  c.voltage_lsb_V = r.positive("voltage_lsb_V", c.voltage_lsb_V);
  c.voltage_limit_V = r.positive("voltage_limit_V", c.voltage_limit_V);
  if (!std::isfinite(c.capacitance_offset_fF) || !std::isfinite(c.capacitance_lsb_fF) ||
      !std::isfinite(c.voltage_lsb_V) || !std::isfinite(c.voltage_limit_V))
    throw ConfigError(source + ": bus: scalings must be finite");
  if (c.voltage_limit_V / c.voltage_lsb_V > 2147483647.0)
    throw ConfigError(source + ": bus.voltage_limit_V: exceeds the int32 range of " +
                      "voltage_lsb_V counts");
  r.mark("sense_map");
  r.mark("drive_map");
  c.sense_map = electrode_map(t, "sense_map", c.sense_map, source);
  c.drive_map = electrode_map(t, "drive_map", c.drive_map, source);
  r.finish();
  return c;
}

BusConfig parse_bus_config(const std::string& text, const std::string& source) {
  toml::table root;
  parse_toml(text, source, root);
  const toml::table* t = config_table(root, "bus", source);
  return t ? read_bus_table(*t, source) : BusConfig{};
}

BusConfig load_bus_config(const std::string& path) { return parse_bus_config(read_config_file(path), path); }

}  // namespace gyro::bus
