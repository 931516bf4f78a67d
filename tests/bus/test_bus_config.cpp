// The [bus] configuration table (drivers/bus/src/bus_config.cpp).
#include <gtest/gtest.h>

#include <sstream>

#include "gyro/bus/bus_config.hpp"
#include "gyro/params/config_file.hpp"
#include "frames.hpp"

using namespace gyro::bus;
using namespace gyro::bus::testing;

TEST(DriversBusConfig, DefaultsWithoutBusTable) {
  const BusConfig c = parse_bus_config("[device]\nm_kg = 1e-9\n", "x.toml");
  EXPECT_EQ(c.transport, "udp");
  EXPECT_EQ(c.ids.sample, 0x120u);
  EXPECT_EQ(c.udp_ports.size(), 2u);
}

TEST(DriversBusConfig, ReadsEveryKey) {
  const BusConfig c = parse_bus_config(R"(
[bus]
transport = "socketcan"
interface = "can1"
udp_host = "127.0.0.2"
udp_ports = [40000, 40001, 40002]
extended_ids = true
brs = false
command_id = 0x18000050
drive_id = 0x18000110
sample_id = 0x18000120
status_id = 0x18000200
params_id = 0x18000210
angle_id = 0x18000220
capacitance_lsb_fF = 1e-3
capacitance_offset_fF = 1000.0
voltage_lsb_V = 0.0005
voltage_limit_V = 100
sense_map = [1, 0, 3, 2, 5, 4, 7, 6]
drive_map = [0, 1, 2, 3, 7, 6, 5, 4]
)", "board.toml");
  EXPECT_EQ(c.transport, "socketcan");
  EXPECT_EQ(c.interface, "can1");
  EXPECT_EQ(c.udp_host, "127.0.0.2");
  EXPECT_EQ(c.udp_ports, (std::vector<std::uint16_t>{40000, 40001, 40002}));
  EXPECT_TRUE(c.extended_ids);
  EXPECT_FALSE(c.brs);
  EXPECT_EQ(c.ids.command, 0x18000050u);
  EXPECT_EQ(c.ids.angle, 0x18000220u);
  EXPECT_EQ(c.capacitance_lsb_fF, 1e-3);
  EXPECT_EQ(c.capacitance_offset_fF, 1000.0);
  EXPECT_EQ(c.voltage_lsb_V, 0.0005);
  EXPECT_EQ(c.voltage_limit_V, 100.0);
  EXPECT_EQ(c.sense_map[0], 1);
  EXPECT_EQ(c.drive_map[4], 7);
}

TEST(DriversBusConfig, BadInputNamesFileLineAndKey) {
  auto fails = [](const std::string& body, const std::string& want) {
    try {
      parse_bus_config("[bus]\n" + body, "b.toml");
      ADD_FAILURE() << "accepted: " << body;
    } catch (const gyro::ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(want), std::string::npos)
          << e.what() << " (wanted '" << want << "')";
    }
  };
  fails("sample_idd = 0x120\n", "b.toml:2: bus.sample_idd: unknown key");
  fails("sample_id = 0x800\n", "b.toml:2: bus.sample_id: must be an integer in 0..2047");
  fails("sample_id = 1.5\n", "bus.sample_id: must be an integer");
  fails("sample_id = 0x110\n", "bus.sample_id: duplicate frame ID");
  fails("brs = \"yes\"\n", "bus.brs: must be true or false");
  fails("transport = \"serial\"\n", "bus.transport: must be \"udp\" or \"socketcan\"");
  fails("voltage_lsb_V = 0\n", "bus.voltage_lsb_V: must be > 0");
  fails("voltage_lsb_V = 1e-9\n", "bus.voltage_limit_V: exceeds the int32 range");
  fails("sense_map = [0, 1, 2, 3, 4, 5, 6]\n", "b.toml:2: bus.sense_map: must list 8");
  fails("drive_map = [0, 1, 2, 3, 4, 5, 6, 6]\n", "bus.drive_map: must be a permutation");
  fails("drive_map = [0, 1, 2, 3, 4, 5, 6, \"7\"]\n", "bus.drive_map: elements must be integers");
  fails("udp_ports = [47000]\n", "bus.udp_ports: needs at least two ports");
  fails("udp_ports = [47000, 47000]\n", "bus.udp_ports: duplicate port 47000");
  fails("udp_ports = [47000, 70000]\n", "bus.udp_ports: ports must be in 1..65535");
  fails("sample_id = \n", "b.toml:2:");  // TOML syntax error
  try {
    parse_bus_config("bus = 3\n", "c.toml");
    ADD_FAILURE();
  } catch (const gyro::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("c.toml:1: bus: must be a table"), std::string::npos)
        << e.what();
  }
  EXPECT_THROW(load_bus_config("/nonexistent/bus.toml"), gyro::ConfigError);
}
