// Bus configuration: frame IDs, scalings, electrode mapping and the transport, from the
// `[bus]` table of a TOML file.  Every key has a default (the emulator's own board); an
// unknown key, a wrong type, an ID outside its width, duplicate IDs or a mapping that is
// not a permutation is a gyro::ConfigError naming the file, line and key.
//
//   [bus]
//   transport = "udp"            # "udp" (cannelloni v2 framing on loopback) | "socketcan"
//   interface = "vcan0"          # SocketCAN interface; also the name in candump logs
//   udp_host = "127.0.0.1"
//   udp_ports = [47100, 47101]   # one port per node; every node sends to all the others
//   extended_ids = false         # 29-bit identifiers
//   brs = true                   # send FD frames with bit rate switch
//   command_id = 0x050           # IDs: lower = higher priority on a physical bus
//   drive_id = 0x110
//   sample_id = 0x120
//   status_id = 0x200
//   params_id = 0x210
//   angle_id = 0x220
//   capacitance_lsb_fF = 1e-6    # C_fF = raw * lsb + offset (int32 raw on the wire)
//   capacitance_offset_fF = 0.0
//   voltage_lsb_V = 1e-6         # V = raw * lsb (int32 raw on the wire)
//   voltage_limit_V = 50.0       # |V| beyond this is OutOfRange (encode and decode)
//   sense_map = [0,1,2,3,4,5,6,7] # wire slot k carries electrode sense_map[k]
//   drive_map = [0,1,2,3,4,5,6,7] # (electrodes 0..3 = x1..x4, 4..7 = y1..y4)
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace toml { inline namespace v3 { class table; } }

namespace gyro::bus {

struct FrameIds {
  std::uint32_t command = 0x050;
  std::uint32_t drive = 0x110;
  std::uint32_t sample = 0x120;
  std::uint32_t status = 0x200;
  std::uint32_t params = 0x210;
  std::uint32_t angle = 0x220;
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
};

// Reads the `[bus]` table of a TOML document (other tables are left to their owners);
// no `[bus]` table gives the defaults.  Throws gyro::ConfigError.
BusConfig parse_bus_config(const std::string& toml_text, const std::string& source);
BusConfig load_bus_config(const std::string& path);
// Reads one already parsed `[bus]` table.
BusConfig read_bus_table(const toml::table& bus, const std::string& source);

}  // namespace gyro::bus
