// The model's configuration tables.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "gyro/model/config.hpp"

using namespace gyro;

TEST(Config, ParsesPaperDeviceAndRotation) {
  const auto c = parse_model_config(R"(
[device]
h_rel = 0.10
alpha_deg = 10
Q = 5000
[electrodes]
N = 52
[rotation]
rate_rad_per_s = 100
[[rotation.sine]]
amplitude_rad_per_s = 5
freq_Hz = 50
)", "t.toml");
  EXPECT_NEAR(c.device.h_N_per_m, 0.155, 1e-15);
  EXPECT_NEAR(c.device.Q(), 5000, 1e-9);
  EXPECT_EQ(c.rotation.terms().size(), 2u);
}

TEST(Config, BadInputNamesTheField) {
  auto msg = [](const std::string& text) {
    try {
      parse_model_config(text, "bad.toml");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(msg("[device]\nm_kg = -1e-10\n").find("m_kg"), std::string::npos);
  EXPECT_NE(msg("[electrodes]\nd_m = 0\n").find("d_m"), std::string::npos);
  EXPECT_NE(msg("[electrodes]\nd_m = -2e-6\n").find("d_m"), std::string::npos);
  EXPECT_NE(msg("[device]\nkn_N_per_m = nan\n").find("kn_N_per_m: is NaN"), std::string::npos);
  EXPECT_NE(msg("[device]\nkn_N_per_mm = 1.5\n").find("bad.toml:2: device.kn_N_per_mm: unknown key"), std::string::npos);
  EXPECT_NE(msg("[devise]\n").find("devise"), std::string::npos);
  EXPECT_NE(msg("[device]\nm_kg = \"heavy\"\n").find("must be a number"), std::string::npos);
  EXPECT_NE(msg("[device\n").find("bad.toml:1"), std::string::npos);
  EXPECT_NE(msg("[[rotation.step]]\nrate_rad_per_s = 1\nrise_s = 0\n").find("rise_s"), std::string::npos);
  EXPECT_NE(msg("[device]\nh_rel = 1.2\n").find("h_N_per_m"), std::string::npos);
}
