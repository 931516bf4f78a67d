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

TEST(DriversBusConfig, FrontEndIdsRatesAndLoad) {
  const BusConfig d;
  EXPECT_EQ(d.ids.fe_command, 0x060u);
  EXPECT_EQ(d.ids.telemetry, 0x130u);
  EXPECT_EQ(d.ids.dc, 0x140u);
  EXPECT_EQ(d.ids.angle_rate, 0x222u);
  EXPECT_EQ(d.ids.truth, 0x230u);
  EXPECT_EQ(d.ids.isotp_data, 0x700u);
  EXPECT_EQ(d.ids.isotp_fc, 0x701u);
  EXPECT_EQ(d.nominal_bitrate_bps, 1e6);
  EXPECT_EQ(d.data_bitrate_bps, 5e6);
  EXPECT_EQ(d.max_load, 0.5);
  const BusConfig c = parse_bus_config(R"(
[bus]
fe_command_id = 0x061
telemetry_id = 0x131
dc_id = 0x141
angle_rate_id = 0x223
truth_id = 0x231
isotp_data_id = 0x710
isotp_fc_id = 0x711
nominal_bitrate_bps = 500e3
data_bitrate_bps = 2e6
max_load = 1
)", "fe.toml");
  EXPECT_EQ(c.ids.fe_command, 0x061u);
  EXPECT_EQ(c.ids.telemetry, 0x131u);
  EXPECT_EQ(c.ids.dc, 0x141u);
  EXPECT_EQ(c.ids.angle_rate, 0x223u);
  EXPECT_EQ(c.ids.truth, 0x231u);
  EXPECT_EQ(c.ids.isotp_data, 0x710u);
  EXPECT_EQ(c.ids.isotp_fc, 0x711u);
  EXPECT_EQ(c.nominal_bitrate_bps, 500e3);
  EXPECT_EQ(c.data_bitrate_bps, 2e6);
  EXPECT_EQ(c.max_load, 1.0);

  auto fails = [](const std::string& body, const std::string& want) {
    try {
      parse_bus_config("[bus]\n" + body, "b.toml");
      ADD_FAILURE() << "accepted: " << body;
    } catch (const gyro::ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(want), std::string::npos) << e.what() << " (wanted '" << want << "')";
    }
  };
  fails("telemetry_id = 0x120\n", "bus.telemetry_id: duplicate frame ID");
  fails("isotp_fc_id = 0x700\n", "bus.isotp_fc_id: duplicate frame ID");
  fails("truth_id = 0x800\n", "bus.truth_id: must be an integer in 0..2047");
  fails("max_load = 0\n", "bus.max_load: must be");
  fails("max_load = 1.01\n", "bus.max_load: must be");
  fails("data_bitrate_bps = 500e3\n", "bus.data_bitrate_bps: must be at least nominal_bitrate_bps");
}

TEST(DriversBusConfig, FrontEndTableAndLoopLink) {
  const gyro::params::Document none("", "x.toml");
  const FrontEndLinkConfig d = read_frontend_config(none);
  EXPECT_EQ(d.loop_rate_Hz, 2000);
  EXPECT_EQ(d.inner_rate_Hz, 200000);
  EXPECT_EQ(d.block_bytes, 2048u);
  EXPECT_EQ(d.st_min_us, 600u);
  EXPECT_EQ(d.transfer_telemetry_every, 10u);
  EXPECT_EQ(d.retrim_rate_Hz, 50);
  EXPECT_FALSE(read_loop_config(none).frontend());
  EXPECT_EQ(read_loop_config(none).link, "sample");

  const gyro::params::Document doc(R"(
[loop]
link = "frontend"
[frontend]
loop_rate_Hz = 1000
inner_rate_Hz = 100000
block_bytes = 1024
st_min_us = 2000
transfer_telemetry_every = 5
retrim_rate_Hz = 0
)", "fe.toml");
  EXPECT_TRUE(read_loop_config(doc).frontend());
  const FrontEndLinkConfig c = read_frontend_config(doc);
  EXPECT_EQ(c.loop_rate_Hz, 1000);
  EXPECT_EQ(c.inner_rate_Hz, 100000);
  EXPECT_EQ(c.block_bytes, 1024u);
  EXPECT_EQ(c.st_min_us, 2000u);
  EXPECT_EQ(c.transfer_telemetry_every, 5u);
  EXPECT_EQ(c.retrim_rate_Hz, 0);

  auto fails = [](const std::string& text, const std::string& want) {
    try {
      const gyro::params::Document doc(text, "f.toml");
      read_frontend_config(doc);
      read_loop_config(doc);
      ADD_FAILURE() << "accepted: " << text;
    } catch (const gyro::ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(want), std::string::npos) << e.what() << " (wanted '" << want << "')";
    }
  };
  fails("[frontend]\nst_min_us = 650\n", "f.toml:2: frontend.st_min_us: must be an ISO-TP STmin");
  fails("[frontend]\nst_min_us = 1500\n", "frontend.st_min_us: must be an ISO-TP STmin");
  fails("[frontend]\nblock_bytes = 2044\n", "frontend.block_bytes: must be a multiple of 8");
  fails("[frontend]\nblock_bytes = 8192\n", "frontend.block_bytes: must be");
  fails("[frontend]\ntransfer_telemetry_every = 0\n", "frontend.transfer_telemetry_every: must be");
  fails("[frontend]\ninner_rate_Hz = 1000\n", "frontend.inner_rate_Hz: must be at least loop_rate_Hz");
  fails("[frontend]\nretrim_rate_Hz = 3000\n", "frontend.retrim_rate_Hz: must be at most loop_rate_Hz");
  fails("[frontend]\ntruth_rate_Hz = 100\n", "frontend.truth_rate_Hz: unknown key");
  fails("[loop]\nlink = \"fast\"\n", "loop.link: must be");
}
