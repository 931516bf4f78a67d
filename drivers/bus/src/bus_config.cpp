#include "gyro/bus/bus_config.hpp"

#include <cmath>
#include <set>

#include "gyro/params/config_file.hpp"

namespace gyro::bus {

namespace {

// The codec tells frames apart by electrode slot: a map must use each electrode once.
std::string electrode_map_error(const params::Value& v) {
  if (v.integers.size() != 8) return "must list 8 electrodes (0..7)";
  std::set<std::int64_t> seen;
  for (auto e : v.integers)
    if (e < 0 || e > 7 || !seen.insert(e).second) return "must be a permutation of 0..7";
  return "";
}

}  // namespace

const params::Table<BusConfig>& bus_table() {
  static const auto t = [] {
    params::Table<BusConfig> t("bus", "frame IDs, scalings, electrode mapping and the transport (docs/design.md §4)");
    using B = BusConfig;
    t.text("transport", &B::transport, {"udp", "socketcan"},
           "udp: cannelloni v2 framing on loopback; socketcan: vcan0 or a real interface");
    t.text("interface", &B::interface, {}, "SocketCAN interface; also the name in candump logs");
    t.text("udp_host", &B::udp_host, {}, "UDP bus host");
    t.integers<std::vector<std::uint16_t>>("udp_ports", &B::udp_ports, "", params::between(1, 65535),
                                            "one port per node (0: the runner, 1: the emulator, 2: gyro-hil); every node sends to all the others")
        .check = [](const params::Value& v) -> std::string {
      if (v.integers.size() < 2) return "needs at least two ports (one per node)";
      std::set<std::int64_t> seen;
      for (auto p : v.integers) {
        if (p < 1 || p > 65535) return "ports must be in 1..65535";
        if (!seen.insert(p).second) return "duplicate port " + std::to_string(p);
      }
      return "";
    };
    t.flag("extended_ids", &B::extended_ids, "29-bit identifiers (else 11-bit)");
    t.flag("brs", &B::brs, "send FD frames with bit rate switch");
    const auto id = params::between(0, 0x1FFFFFFF);
    t.integer<std::uint32_t>("command_id", [](B& b) -> std::uint32_t& { return b.ids.command; }, "", id,
                             "Command frames (lower ID = higher priority on a physical bus)");
    t.integer<std::uint32_t>("drive_id", [](B& b) -> std::uint32_t& { return b.ids.drive; }, "", id, "ElectrodeDrive frames");
    t.integer<std::uint32_t>("sample_id", [](B& b) -> std::uint32_t& { return b.ids.sample; }, "", id, "CapacitanceSample frames");
    t.integer<std::uint32_t>("status_id", [](B& b) -> std::uint32_t& { return b.ids.status; }, "", id, "Status frames");
    t.integer<std::uint32_t>("params_id", [](B& b) -> std::uint32_t& { return b.ids.params; }, "", id, "IdentifiedParams frames");
    t.integer<std::uint32_t>("angle_id", [](B& b) -> std::uint32_t& { return b.ids.angle; }, "", id, "AngleOutput frames");
    t.integer<std::uint32_t>("fe_command_id", [](B& b) -> std::uint32_t& { return b.ids.fe_command; }, "", id, "FeCommand frames (front-end mode)");
    t.integer<std::uint32_t>("telemetry_id", [](B& b) -> std::uint32_t& { return b.ids.telemetry; }, "", id, "FeTelemetry frames (front-end mode)");
    t.integer<std::uint32_t>("dc_id", [](B& b) -> std::uint32_t& { return b.ids.dc; }, "", id, "DcVoltages frames (front-end mode)");
    t.integer<std::uint32_t>("angle_rate_id", [](B& b) -> std::uint32_t& { return b.ids.angle_rate; }, "", id, "AngleRate frames (front-end mode)");
    t.integer<std::uint32_t>("truth_id", [](B& b) -> std::uint32_t& { return b.ids.truth; }, "", id, "DeviceTruth frames (front-end mode, emulator only)");
    t.integer<std::uint32_t>("isotp_data_id", [](B& b) -> std::uint32_t& { return b.ids.isotp_data; }, "", id, "ISO-TP record transfer: data, front end -> runner");
    t.integer<std::uint32_t>("isotp_fc_id", [](B& b) -> std::uint32_t& { return b.ids.isotp_fc; }, "", id, "ISO-TP record transfer: flow control, runner -> front end");
    t.real("capacitance_lsb_fF", &B::capacitance_lsb_fF, "fF", params::positive(), "C = raw * lsb + offset (int32 raw on the wire)");
    t.real("capacitance_offset_fF", &B::capacitance_offset_fF, "fF", params::any(), "capacitance offset");
    t.real("voltage_lsb_V", &B::voltage_lsb_V, "V", params::positive(), "V = raw * lsb (int32 raw on the wire)");
    t.real("voltage_limit_V", &B::voltage_limit_V, "V", params::positive(), "|V| beyond this is OutOfRange (encode and decode)");
    t.integers<std::array<std::uint8_t, 8>>("sense_map", &B::sense_map, "", params::between(0, 7),
                                            "wire slot k carries electrode sense_map[k] (0..3 = x1..x4, 4..7 = y1..y4)")
        .check = electrode_map_error;
    t.integers<std::array<std::uint8_t, 8>>("drive_map", &B::drive_map, "", params::between(0, 7),
                                            "wire slot k drives electrode drive_map[k]")
        .check = electrode_map_error;
    t.real("nominal_bitrate_bps", &B::nominal_bitrate_bps, "bit/s", params::positive(), "a physical bus's arbitration bit rate (the bus budget)");
    t.real("data_bitrate_bps", &B::data_bitrate_bps, "bit/s", params::positive(), "its data-phase bit rate with BRS (the bus budget)");
    t.real("max_load", &B::max_load, "1", params::Limits{0, 1, true, false, false},
           "gyro-rt refuses a front-end configuration whose worst-case bus load exceeds this");
    t.rule([](const BusConfig& c, const params::Check& check) {
      const std::uint32_t max_id = c.extended_ids ? 0x1FFFFFFFU : 0x7FFU;
      const std::pair<const char*, std::uint32_t> ids[] = {
          {"command_id", c.ids.command}, {"drive_id", c.ids.drive},   {"sample_id", c.ids.sample},
          {"status_id", c.ids.status},   {"params_id", c.ids.params}, {"angle_id", c.ids.angle},
          {"fe_command_id", c.ids.fe_command}, {"telemetry_id", c.ids.telemetry}, {"dc_id", c.ids.dc},
          {"angle_rate_id", c.ids.angle_rate}, {"truth_id", c.ids.truth},
          {"isotp_data_id", c.ids.isotp_data}, {"isotp_fc_id", c.ids.isotp_fc}};
      std::set<std::uint32_t> used;
      for (const auto& [key, v] : ids) {
        if (v > max_id)
          check.fail(key, "must be an integer in 0.." + std::to_string(max_id) + " (got " + std::to_string(v) + ")");
        if (!used.insert(v).second) check.fail(key, "duplicate frame ID");
      }
      if (c.voltage_limit_V / c.voltage_lsb_V > 2147483647.0)
        check.fail("voltage_limit_V", "exceeds the int32 range of voltage_lsb_V counts");
      if (c.data_bitrate_bps < c.nominal_bitrate_bps)
        check.fail("data_bitrate_bps", "must be at least nominal_bitrate_bps");
    });
    return t;
  }();
  return t;
}

const params::Table<LoopConfig>& loop_table() {
  static const auto t = [] {
    params::Table<LoopConfig> t("loop", "the period both processes keep (read by the runner and the emulator)");
    t.text("mode", &LoopConfig::mode, {"lockstep", "realtime"},
           "lockstep: device time advances as frames are answered (deterministic); realtime: paced on CLOCK_MONOTONIC");
    // At most 100 MHz: far above any rate a plant integrator or a front end runs at, and
    // it keeps every count derived from it (record samples, truth windows) finite.
    t.real("control_rate_Hz", &LoopConfig::control_rate_Hz, "Hz", params::positive_at_most(1e8),
           "device periods per device second: one sample and one drive frame each");
    t.real("time_scale", &LoopConfig::time_scale, "1", params::positive(),
           "realtime: device seconds per wall second");
    t.text("link", &LoopConfig::link, {"sample", "frontend"},
           "sample: every sample and drive on the bus; frontend: the fast loops on the front end, averaged variables on the bus (docs/frontend.md)");
    return t;
  }();
  return t;
}

namespace {
// ISO-TP's STmin byte holds 0..127 ms or 100..900 us (ISO 15765-2).
std::string st_min_error(const params::Value& v) {
  const std::int64_t us = v.integer;
  if (us < 1000 ? us % 100 != 0 : us % 1000 != 0)
    return "must be an ISO-TP STmin: 0..900 us in steps of 100 or 1..127 ms (got " + std::to_string(us) + ")";
  return "";
}
}  // namespace

const params::Table<FrontEndLinkConfig>& frontend_table() {
  static const auto t = [] {
    params::Table<FrontEndLinkConfig> t("frontend", "front-end mode's link: its rates and the record transfer (docs/frontend.md; read by the runner and the emulator)");
    using F = FrontEndLinkConfig;
    t.real("loop_rate_Hz", &F::loop_rate_Hz, "Hz", params::positive(), "ticks per device second: one FeTelemetry and one AngleRate each");
    t.real("inner_rate_Hz", &F::inner_rate_Hz, "Hz", params::positive(), "the front end's inner sample rate (read-out, loops, records)");
    t.integer<std::uint32_t>("block_bytes", &F::block_bytes, "byte", params::between(8, 4080),
                             "record payload per ISO-TP block (8 bytes a sample)")
        .check = [](const params::Value& v) -> std::string {
      return v.integer % 8 == 0 ? "" : "must be a multiple of 8 (one x, y sample)";
    };
    t.integer<std::uint32_t>("st_min_us", &F::st_min_us, "us", params::between(0, 127000),
                             "ISO-TP STmin: the gap between the record's data frames")
        .check = st_min_error;
    t.integer<std::uint32_t>("transfer_telemetry_every", &F::transfer_telemetry_every, "1", params::between(1, 65535),
                             "during a record transfer, one telemetry frame in this many ticks");
    t.real("retrim_rate_Hz", &F::retrim_rate_Hz, "Hz", params::nonneg(), "OPERATE: DcVoltages at most this often (0: no re-trim)");
    t.rule([](const F& c, const params::Check& check) {
      if (c.inner_rate_Hz < c.loop_rate_Hz) check.fail("inner_rate_Hz", "must be at least loop_rate_Hz");
      if (c.retrim_rate_Hz > c.loop_rate_Hz) check.fail("retrim_rate_Hz", "must be at most loop_rate_Hz");
    });
    return t;
  }();
  return t;
}

FrontEndLinkConfig read_frontend_config(const params::Document& doc) {
  FrontEndLinkConfig c;
  doc.read(frontend_table(), c);
  return c;
}

BusConfig read_bus_config(const params::Document& doc) {
  BusConfig c;
  doc.read(bus_table(), c);
  return c;
}

LoopConfig read_loop_config(const params::Document& doc) {
  LoopConfig c;
  doc.read(loop_table(), c);
  return c;
}

BusConfig parse_bus_config(const std::string& text, const std::string& source) {
  return read_bus_config(params::Document(text, source));
}

BusConfig load_bus_config(const std::string& path) { return parse_bus_config(read_config_file(path), path); }

}  // namespace gyro::bus
