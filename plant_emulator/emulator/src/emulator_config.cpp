#include "gyro/emulator/emulator_config.hpp"

#include <cmath>
#include <string>

namespace gyro::emu {

const char* to_string(Mode m) { return m == Mode::Lockstep ? "lockstep" : "realtime"; }

ReadoutChain EmulatorOptions::readout_chain() const {
  return {readout_offset_x_m, readout_offset_y_m, pickoff_gain_y, pickoff_skew_deg * 3.141592653589793 / 180};
}

const params::Table<EmulatorOptions>& emulator_table() {
  static const auto t = [] {
    params::Table<EmulatorOptions> t("emulator", "the device on the bus: read-out, safety, initial state");
    using O = EmulatorOptions;
    t.real("noise_m", &O::noise_m, "m", params::nonneg(), "rms position-equivalent read-out noise on x and y");
    t.real("capacitance_quantum_fF", &O::capacitance_quantum_fF, "fF", params::nonneg(),
           "read-out quantisation (0: none beyond the wire LSB)");
    t.real("readout_offset_x_m", &O::readout_offset_x_m, "m", params::any(),
           "read-out chain: a constant offset on x (position-equivalent; below a tenth of the gap)");
    t.real("readout_offset_y_m", &O::readout_offset_y_m, "m", params::any(), "... and on y");
    t.real("pickoff_gain_y", &O::pickoff_gain_y, "1", params::between(0.5, 2.0),
           "read-out chain: the y pick-off's gain over x's, y_m = g (y cos s + x sin s)");
    t.real("pickoff_skew_deg", &O::pickoff_skew_deg, "deg", params::between(-45, 45),
           "read-out chain: the y pick-off's axis turned towards x by s");
    t.real("deadline_s", &O::deadline_s, "s", params::positive(),
           "wall seconds without a valid drive before the electrodes go to 0 V (status bit 0x0004)");
    t.real("voltage_limit_V", &O::voltage_limit_V, "V", params::positive(), "|V| applied to any electrode");
    t.integer<std::uint64_t>("seed", &O::seed, "", params::nonneg(), "noise and fault draws");
    t.real("x0_m", &O::x0_m, "m", params::any(), "initial deflection along x, released at rest (below half the gap)");
    t.integer<std::size_t>("node", &O::node, "", params::between(0, 999999), "this node's index in bus.udp_ports");
    t.integer<std::uint64_t>("truth_every", &O::truth_every, "periods", params::nonneg(),
                             "a DeviceTruth frame (the true pattern angle) for each period that is a multiple of this: "
                             "device periods in sample mode (as runner.angle_every), ticks in front-end mode (0: none)");
    t.real("resend_s", &O::resend_s, "s", params::positive(), "lockstep: re-send the last sample after this long without a drive");
    return t;
  }();
  return t;
}

std::vector<const params::TableBase*> emulator_tables() {
  auto t = model_tables();
  t.push_back(&bus::bus_table());
  t.push_back(&bus::loop_table());
  t.push_back(&bus::frontend_table());
  t.push_back(&emulator_table());
  return t;
}

EmulatorConfig read_emulator_config(const params::Document& doc) {
  EmulatorConfig c;
  c.model = read_model_config(doc);
  c.bus = bus::read_bus_config(doc);
  const bus::LoopConfig loop = bus::read_loop_config(doc);
  c.frontend = bus::read_frontend_config(doc);
  EmulatorOptions& o = c.emulator;
  doc.read(emulator_table(), o);
  o.mode = loop.lockstep() ? Mode::Lockstep : Mode::Realtime;
  o.control_rate_Hz = loop.control_rate_Hz;
  o.time_scale = loop.time_scale;
  o.frontend = loop.frontend();
  // Rules across tables: the deflection against the gap, the node against the ports.
  const double d_m = c.model.device.el.d_m;
  if (!(std::abs(o.x0_m) < 0.5 * d_m))
    throw ConfigError(doc.where("emulator", "x0_m") + ": emulator.x0_m: must be below half the gap d = " +
                      std::to_string(d_m) + " m");
  for (const char* key : {"readout_offset_x_m", "readout_offset_y_m"}) {
    const double v = std::string(key) == "readout_offset_x_m" ? o.readout_offset_x_m : o.readout_offset_y_m;
    if (!(std::abs(v) < 0.1 * d_m))
      throw ConfigError(doc.where("emulator", key) + ": emulator." + key + ": must be below a tenth of the gap d = " +
                        std::to_string(d_m) + " m");
  }
  // The true-angle windows hold a mechanical period of samples (gyro::AveragedPattern, at
  // most 1e6): bound it, so a slow device at a fast rate is refused here, by name, rather
  // than by the window's constructor.  The sample mode's window runs at the loop's rate,
  // the front end's at its inner rate.
  const double period_s = 2 * 3.141592653589793 / c.model.device.omega_n();
  auto window_rule = [&](const char* table, const char* key, double rate_Hz) {
    const double per_period = rate_Hz * period_s;
    if (!(per_period <= 1e6))
      throw ConfigError(doc.where(table, key) + ": " + table + "." + key + ": " + std::to_string(rate_Hz) +
                        " Hz gives " + std::to_string(per_period) +
                        " samples per mechanical period of the device (at most 1e6)");
  };
  window_rule("loop", "control_rate_Hz", o.control_rate_Hz);
  if (o.frontend) window_rule("frontend", "inner_rate_Hz", c.frontend.inner_rate_Hz);
  if (c.bus.transport == "udp" && o.node >= c.bus.udp_ports.size())
    throw ConfigError(doc.where("emulator", "node") + ": emulator.node: must index bus.udp_ports (" +
                      std::to_string(c.bus.udp_ports.size()) + " ports, got " + std::to_string(o.node) + ")");
  return c;
}

namespace {
EmulatorConfig read_checked(const params::Document& doc) {
  std::set<std::string> tables = kEmulatorSkips;
  for (const auto* t : emulator_tables()) tables.insert(t->name());
  doc.check_tables(tables);
  return read_emulator_config(doc);
}
}  // namespace

EmulatorConfig parse_emulator_config(const std::string& text, const std::string& source,
                                     const std::vector<params::Override>& overrides) {
  return read_checked(params::Document(text, source, overrides));
}

EmulatorConfig load_emulator_config(const std::string& path, const std::vector<params::Override>& overrides) {
  return read_checked(params::Document::load(path, overrides));
}

}  // namespace gyro::emu
