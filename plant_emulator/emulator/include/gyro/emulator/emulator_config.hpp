// The emulator's parameters ([emulator] in the configuration file) and the reader of the
// whole document it runs from.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "gyro/bus/bus_config.hpp"
#include "gyro/model/config.hpp"
#include "gyro/model/readout.hpp"

namespace gyro::emu {

enum class Mode { Lockstep, Realtime };
const char* to_string(Mode m);

// The [emulator] table, plus the [loop] keys it shares with the runner (mode,
// control_rate_Hz, time_scale: copied from [loop] by the reader).
struct EmulatorOptions {
  Mode mode = Mode::Lockstep;           // [loop] mode
  double control_rate_Hz = 200000;      // [loop] device periods per device second
  double noise_m = 1e-9;                // rms position-equivalent read-out noise, x and y
  double capacitance_quantum_fF = 1e-6; // read-out quantisation (0: none beyond the wire LSB)
  // The read-out chain's offsets, the y pick-off's gain over x and its skew (gyro::ReadoutChain),
  // applied to the deflection before the noise and the capacitances.
  double readout_offset_x_m = 0, readout_offset_y_m = 0;
  double pickoff_gain_y = 1, pickoff_skew_deg = 0;
  ReadoutChain readout_chain() const;
  double time_scale = 1.0;              // [loop] realtime: device seconds per wall second
  double deadline_s = 0.5;              // wall seconds without a valid drive -> safe
  double voltage_limit_V = 20;          // |V| applied to any electrode
  std::uint64_t seed = 1;               // noise and fault draws
  double x0_m = 0;                      // initial deflection along x (released at rest)
  std::size_t node = 1;                 // this node's index in bus.udp_ports
  double resend_s = 0.1;                // lockstep re-send interval
  // A DeviceTruth frame every this many periods (0: none): device periods in sample mode
  // (the default is runner.angle_every's, so the truth and the angle frames share times),
  // ticks in front-end mode.
  std::uint64_t truth_every = 200;
  bool frontend = false;                // [loop] link = "frontend": FrontEndEmulator

  double dt_s() const { return 1.0 / control_rate_Hz; }
  double period_wall_s() const { return dt_s() / time_scale; }
};

struct EmulatorConfig {
  ModelConfig model;     // [device], [electrodes], [rotation]
  bus::BusConfig bus;    // [bus]
  bus::FrontEndLinkConfig frontend;  // [frontend] (docs/frontend.md)
  EmulatorOptions emulator;
};

const params::Table<EmulatorOptions>& emulator_table();
// The tables of the emulator's file, in order: [device] [electrodes] [rotation] [bus]
// [loop] [frontend] [emulator].
std::vector<const params::TableBase*> emulator_tables();
// Top-level tables the emulator leaves to the other programs.
inline const std::set<std::string> kEmulatorSkips{"runner", "demo", "analyze"};

EmulatorConfig read_emulator_config(const params::Document& doc);
// One TOML document with [device], [electrodes], [rotation], [bus], [loop] and
// [emulator] ([runner], [demo] and [analyze] belong to others and are skipped).  Throws
// gyro::ConfigError naming file, line and field.
EmulatorConfig parse_emulator_config(const std::string& text, const std::string& source,
                                     const std::vector<params::Override>& overrides = {});
// path empty: no file (the defaults and the overrides).
EmulatorConfig load_emulator_config(const std::string& path,
                                    const std::vector<params::Override>& overrides = {});

}  // namespace gyro::emu
