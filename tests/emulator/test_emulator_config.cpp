// plant_emulator/emulator/src/emulator_config.cpp: the [emulator] table, its errors naming
// file, line and field, and the demo configuration.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "emulator_harness.hpp"
#include "gyro/emulator/free_run.hpp"

using namespace gyro;
using namespace gyro::emu;
using namespace gyro::emu::test;

namespace fs = std::filesystem;

// --- configuration -------------------------------------------------------------------

namespace {
std::string config_error(const std::string& text) {
  try {
    parse_emulator_config(text, "emu.toml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}
}  // namespace

TEST(EmulatorConfig, ReadsEveryKeyAndSkipsOtherComponentsTables) {
  const auto c = parse_emulator_config(R"(
[device]
h_rel = 0.05
alpha_deg = 20
Q = 5000
[rotation]
rate_rad_per_s = 42
[bus]
udp_ports = [40000, 40001, 40002]
[loop]
mode = "realtime"
control_rate_Hz = 100000
time_scale = 0.1
[emulator]
noise_m = 2e-9
capacitance_quantum_fF = 1e-5
deadline_s = 0.25
voltage_limit_V = 12
seed = 7
x0_m = 1e-7
node = 2
[runner]
anything = 1
[demo]
also = "fine"
)",
                                       "emu.toml");
  EXPECT_EQ(c.emulator.mode, Mode::Realtime);
  EXPECT_EQ(c.emulator.control_rate_Hz, 100000);
  EXPECT_EQ(c.emulator.noise_m, 2e-9);
  EXPECT_EQ(c.emulator.capacitance_quantum_fF, 1e-5);
  EXPECT_EQ(c.emulator.time_scale, 0.1);
  EXPECT_EQ(c.emulator.deadline_s, 0.25);
  EXPECT_EQ(c.emulator.voltage_limit_V, 12);
  EXPECT_EQ(c.emulator.seed, 7u);
  EXPECT_EQ(c.emulator.x0_m, 1e-7);
  EXPECT_EQ(c.emulator.node, 2u);
  EXPECT_EQ(c.bus.udp_ports.size(), 3u);
  EXPECT_NEAR(c.model.device.h_N_per_m / c.model.device.kn_N_per_m, 0.05, 1e-12);
  EXPECT_DOUBLE_EQ(c.model.rotation.rate(0), 42);
  // No [emulator] table: the defaults.
  const auto d = parse_emulator_config("", "empty.toml");
  EXPECT_EQ(d.emulator.mode, Mode::Lockstep);
  EXPECT_EQ(d.emulator.control_rate_Hz, 200000);
  EXPECT_EQ(d.emulator.node, 1u);
}

TEST(EmulatorConfig, ErrorsNameTheFileLineAndField) {
  EXPECT_EQ(config_error("[loop]\nmode = \"fast\"\n").rfind("emu.toml:2: loop.mode:", 0), 0u)
      << config_error("[loop]\nmode = \"fast\"\n");
  EXPECT_NE(config_error("[emulator]\nbogus = 1\n").find("emu.toml:2: emulator.bogus: unknown key"),
            std::string::npos);
  EXPECT_NE(config_error("[loop]\ncontrol_rate_Hz = -5\n").find("loop.control_rate_Hz"),
            std::string::npos);
  EXPECT_NE(config_error("[loop]\ncontrol_rate_Hz = \"fast\"\n").find("must be a number"),
            std::string::npos);
  // A finite but absurd rate is a named error, not a count that overflows (fuzz_config).
  EXPECT_NE(config_error("[loop]\ncontrol_rate_Hz = 1e300\n").find("emu.toml:2: loop.control_rate_Hz: must be > 0 and <= 100000000"),
            std::string::npos)
      << config_error("[loop]\ncontrol_rate_Hz = 1e300\n");
  // A slow device at a fast rate: its mechanical period would hold too many samples.
  EXPECT_NE(config_error("[device]\nm_kg = 4\n").find("emu.toml: loop.control_rate_Hz: 200000.000000 Hz gives"),
            std::string::npos)
      << config_error("[device]\nm_kg = 4\n");  // fuzz_config found it (f_n 0.1 Hz)
  EXPECT_NE(config_error("[device]\nm_kg = 4\n[loop]\nlink = \"frontend\"\ncontrol_rate_Hz = 1000\n")
                .find("frontend.inner_rate_Hz: 200000.000000 Hz gives"),
            std::string::npos)
      << config_error("[device]\nm_kg = 4\n[loop]\nlink = \"frontend\"\ncontrol_rate_Hz = 1000\n");
  EXPECT_NE(config_error("[emulator]\nnoise_m = nan\n").find("emulator.noise_m"), std::string::npos);
  EXPECT_NE(config_error("[loop]\ntime_scale = 0\n").find("loop.time_scale"),
            std::string::npos);
  EXPECT_NE(config_error("[emulator]\ndeadline_s = inf\n").find("emulator.deadline_s"),
            std::string::npos);
  EXPECT_NE(config_error("[emulator]\nvoltage_limit_V = -1\n").find("emulator.voltage_limit_V"),
            std::string::npos);
  EXPECT_NE(config_error("[emulator]\nseed = 1.5\n").find("emulator.seed"), std::string::npos);
  EXPECT_NE(config_error("[emulator]\nx0_m = 1.5e-6\n").find("emulator.x0_m"), std::string::npos);
  EXPECT_NE(config_error("[emulator]\nnode = 2\n").find("emulator.node: must index bus.udp_ports"),
            std::string::npos);
  EXPECT_NE(config_error("emulator = 3\n").find("emulator: must be a table"), std::string::npos);
  // The other tables' errors come through too.
  EXPECT_NE(config_error("[device]\nm_kg = -1\n").find("m_kg"), std::string::npos);
  EXPECT_NE(config_error("[bus]\ndrive_id = 0x999\n").find("bus.drive_id"), std::string::npos);
  EXPECT_NE(config_error("[emulatr]\nmode = \"lockstep\"\n").find("emulatr: unknown table"),
            std::string::npos);
  EXPECT_NE(config_error("[emulator\n").find("emu.toml:1"), std::string::npos);
  try {
    load_emulator_config("/nonexistent/emu.toml");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot open"), std::string::npos);
  }
}

// [emulator]'s read-out chain keys, their ranges, and what they do to a record: the
// same free vibration with the chain on reads x + ox and g (y cos s + x sin s) + oy.
TEST(EmulatorConfig, ReadoutChainKeysShapeTheRecord) {
  const auto c = parse_emulator_config(
      "[emulator]\nreadout_offset_x_m = 3e-9\nreadout_offset_y_m = -2e-9\npickoff_gain_y = 1.1\n"
      "pickoff_skew_deg = 5\n",
      "emu.toml");
  const ReadoutChain rc = c.emulator.readout_chain();
  EXPECT_DOUBLE_EQ(rc.offset_x_m, 3e-9);
  EXPECT_DOUBLE_EQ(rc.offset_y_m, -2e-9);
  EXPECT_DOUBLE_EQ(rc.gain_y, 1.1);
  EXPECT_NEAR(rc.skew_rad, deg2rad(5), 1e-15);
  EXPECT_NE(config_error("[emulator]\npickoff_gain_y = 0\n").find("emulator.pickoff_gain_y"), std::string::npos);
  EXPECT_NE(config_error("[emulator]\npickoff_skew_deg = 60\n").find("emulator.pickoff_skew_deg"), std::string::npos);
  EXPECT_NE(config_error("[emulator]\nreadout_offset_y_m = 1e-6\n").find("below a tenth of the gap"),
            std::string::npos)
      << config_error("[emulator]\nreadout_offset_y_m = 1e-6\n");

  EmulatorConfig plain = parse_emulator_config("[emulator]\nx0_m = 1e-7\nnoise_m = 0\n[device]\nalpha_deg = 30\n", "a");
  EmulatorConfig chained = plain;
  chained.emulator.readout_offset_x_m = 3e-9;
  chained.emulator.readout_offset_y_m = -2e-9;
  chained.emulator.pickoff_gain_y = 1.1;
  chained.emulator.pickoff_skew_deg = 5;
  const auto a = run_free_vibration(plain, 2e-3), b = run_free_vibration(chained, 2e-3);
  ASSERT_EQ(a.x_m.size(), b.x_m.size());
  double worst = 0, moved = 0;
  for (std::size_t k = 0; k < a.x_m.size(); ++k) {
    const Eigen::Vector2d want = chained.emulator.readout_chain().apply({a.x_m[k], a.y_m[k]});
    worst = std::max(worst, std::hypot(b.x_m[k] - want.x(), b.y_m[k] - want.y()));
    moved = std::max(moved, std::hypot(b.x_m[k] - a.x_m[k], b.y_m[k] - a.y_m[k]));
  }
  EXPECT_LT(worst, 5e-13);  // the capacitances' quantum (1e-6 fF): 0.16 pm here
  EXPECT_GT(moved, 5e-9);   // and the chain did something
}

TEST(EmulatorConfig, TheDemoConfigurationIsThePapersDevice) {
  const fs::path p = fs::path(__FILE__).parent_path().parent_path().parent_path() / "config/gyro-hil.toml";
  const auto c = load_emulator_config(p.string());
  const DeviceParams& d = c.model.device;
  EXPECT_NEAR(d.h_N_per_m / d.kn_N_per_m, 0.10, 1e-12);
  EXPECT_NEAR(rad2deg(d.alpha_rad), 10.0, 1e-12);
  EXPECT_NEAR(d.Q(), 10000, 1e-6);
  EXPECT_NEAR(d.natural_frequency_Hz(), 9785, 5);
  EXPECT_DOUBLE_EQ(c.model.rotation.rate(0.003), 300.0);
  EXPECT_EQ(c.emulator.mode, Mode::Lockstep);
  EXPECT_EQ(c.emulator.control_rate_Hz, 200000);
  EXPECT_EQ(c.bus.transport, "udp");
  EXPECT_EQ(c.emulator.node, 1u);
  Emulator e(c);  // and it runs
  e.start(0);
  EXPECT_EQ(e.outbox_size(), 1u);
}
