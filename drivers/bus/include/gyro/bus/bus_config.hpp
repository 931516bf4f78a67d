// Bus configuration: frame IDs, scalings, electrode mapping and the transport, from the
// `[bus]` table of a TOML file.  Every key has a default (the emulator's own board); an
// unknown key, a wrong type, an ID outside its width, duplicate IDs or a mapping that is
// not a permutation is a gyro::ConfigError naming the file, line and key.
//
// The keys, defaults, units and ranges are declared once, in bus_table() (bus_config.cpp);
// `gyro-rt --print-config` prints them and README.md's "Parameters" lists them.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "gyro/params/param_table.hpp"

namespace gyro::bus {

struct FrameIds {
  std::uint32_t command = 0x050;
  std::uint32_t drive = 0x110;
  std::uint32_t sample = 0x120;
  std::uint32_t status = 0x200;
  std::uint32_t params = 0x210;
  std::uint32_t angle = 0x220;
  // front-end mode (docs/frontend.md §4)
  std::uint32_t fe_command = 0x060;
  std::uint32_t telemetry = 0x130;
  std::uint32_t dc = 0x140;
  std::uint32_t angle_rate = 0x222;
  std::uint32_t truth = 0x230;
  std::uint32_t isotp_data = 0x700;  // ISO-TP record transfer, front end -> runner
  std::uint32_t isotp_fc = 0x701;    // its flow control, runner -> front end
};

struct BusConfig {
  std::string transport = "udp";
  std::string interface = "vcan0";
  std::string udp_host = "127.0.0.1";
  std::vector<std::uint16_t> udp_ports{47100, 47101};
  bool extended_ids = false;
  bool brs = true;
  FrameIds ids;
  double capacitance_lsb_fF = 1e-6;  // 1 zF per count: +-2.1 pF range
  double capacitance_offset_fF = 0.0;
  double voltage_lsb_V = 1e-6;       // 1 uV per count
  double voltage_limit_V = 50.0;
  std::array<std::uint8_t, 8> sense_map{0, 1, 2, 3, 4, 5, 6, 7};
  std::array<std::uint8_t, 8> drive_map{0, 1, 2, 3, 4, 5, 6, 7};
  // A physical bus's bit rates and the load gyro-rt accepts (docs/frontend.md §7).
  double nominal_bitrate_bps = 1e6;
  double data_bitrate_bps = 5e6;
  double max_load = 0.5;
};

// The `[loop]` table: how the two processes on the bus keep time.  Both the runner and the
// emulator read it, so the period they agree on is written once.
struct LoopConfig {
  std::string mode = "lockstep";   // "lockstep" | "realtime"
  double control_rate_Hz = 200e3;  // one sample and one drive frame per period
  double time_scale = 1.0;         // realtime: device seconds per wall second
  std::string link = "sample";     // "sample" | "frontend" (docs/frontend.md)
  bool lockstep() const { return mode == "lockstep"; }
  bool frontend() const { return link == "frontend"; }
};

// The `[frontend]` table: the front-end link's rates and record transfer
// (docs/frontend.md §6, §7).  Read by the runner and the emulator alike.
struct FrontEndLinkConfig {
  double loop_rate_Hz = 2000;          // ticks: one telemetry and one AngleRate each
  double inner_rate_Hz = 200000;       // the front end's inner samples (and the record's)
  std::uint32_t block_bytes = 2048;    // record payload per ISO-TP block (256 samples)
  std::uint32_t st_min_us = 600;       // ISO-TP STmin between data frames
  std::uint32_t transfer_telemetry_every = 10;  // ticks per telemetry during a transfer
  double retrim_rate_Hz = 50;          // DcVoltages at most this often in OPERATE (50: the angle after a 1 % step, docs/frontend.md §8)
};

const params::Table<BusConfig>& bus_table();
const params::Table<LoopConfig>& loop_table();
const params::Table<FrontEndLinkConfig>& frontend_table();
// Reads [bus] / [loop] / [frontend] of a document (absent: the defaults).  Throws gyro::ConfigError.
BusConfig read_bus_config(const params::Document& doc);
LoopConfig read_loop_config(const params::Document& doc);
FrontEndLinkConfig read_frontend_config(const params::Document& doc);

// Reads the `[bus]` table of a TOML document (other tables are left to their owners);
// no `[bus]` table gives the defaults.  Throws gyro::ConfigError.
BusConfig parse_bus_config(const std::string& toml_text, const std::string& source);
BusConfig load_bus_config(const std::string& path);

}  // namespace gyro::bus
