// libFuzzer target: the TOML configuration readers on one document, as gyro-rt and
// gyro-emulator read their file: gyro::parse_model_config (with the other components'
// tables allowed), gyro::bus::parse_bus_config, gyro::emu::parse_emulator_config and
// gyro::parse_runner_setup (gyro-rt's reader, [runner] and [loop] included).
// Defined reaction: a value or a gyro::ConfigError naming the source; any other
// exception escapes and libFuzzer reports it as a crash.
// Invariants on success: the device passes DeviceParams::validate(); the bus IDs are
// distinct and the electrode maps permutations (the codec tells every frame type apart);
// an Emulator accepts the emulator configuration (documented in emulator.hpp); the
// runner's configuration passes validate(), as the Runner's constructor requires.
#include <array>
#include <cstddef>
#include <cstdint>
#include <set>
#include <string>

#include "fuzz_common.hpp"
#include "gyro/bus/codec.hpp"
#include "gyro/model/config.hpp"
#include "gyro/emulator/emulator.hpp"
#include "gyro/runner/runner_config.hpp"

using namespace gyro;

namespace {
const std::string kSource = "fuzz.toml";

bool names_source(const ConfigError& e) { return std::string(e.what()).rfind(kSource, 0) == 0; }

bool is_permutation(const std::array<std::uint8_t, 8>& m) {
  std::set<std::uint8_t> s(m.begin(), m.end());
  return s.size() == 8 && *s.rbegin() == 7;
}

void check_bus(const bus::BusConfig& c) {
  FUZZ_CHECK(is_permutation(c.sense_map) && is_permutation(c.drive_map));
  FUZZ_CHECK(c.udp_ports.size() >= 2);
  const bus::FrameCodec codec(c);
  const std::pair<std::uint32_t, bus::FrameKind> ids[] = {
      {c.ids.sample, bus::FrameKind::Sample}, {c.ids.drive, bus::FrameKind::Drive},
      {c.ids.status, bus::FrameKind::Status}, {c.ids.params, bus::FrameKind::Params},
      {c.ids.angle, bus::FrameKind::Angle},   {c.ids.command, bus::FrameKind::Command},
      {c.ids.fe_command, bus::FrameKind::FeCommand}, {c.ids.telemetry, bus::FrameKind::Telemetry},
      {c.ids.dc, bus::FrameKind::DcVoltages}, {c.ids.angle_rate, bus::FrameKind::AngleRate},
      {c.ids.truth, bus::FrameKind::Truth}};
  for (const auto& [id, kind] : ids) {
    bus::CanFrame f;
    f.id = id;
    f.extended = c.extended_ids;
    f.fd = true;
    FUZZ_CHECK(f.valid());
    FUZZ_CHECK(codec.kind(f) == kind);
  }
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);

  try {
    const ModelConfig m = parse_model_config(text, kSource, {"bus", "emulator", "runner", "demo"});
    m.device.validate();  // must not throw on a parsed device
  } catch (const ConfigError& e) {
    FUZZ_CHECK(names_source(e));
  }

  try {
    check_bus(bus::parse_bus_config(text, kSource));
  } catch (const ConfigError& e) {
    FUZZ_CHECK(names_source(e));
  }

  try {
    const emu::EmulatorConfig c = emu::parse_emulator_config(text, kSource);
    check_bus(c.bus);
    c.model.device.validate();
    const emu::Emulator emulator(c);  // "configs from parse_emulator_config are always accepted"
    (void)emulator;
  } catch (const ConfigError& e) {
    FUZZ_CHECK(names_source(e));
  }

  try {
    const RunnerSetup r = parse_runner_setup(text, kSource);
    check_bus(r.bus);
    validate(r.runner);  // std::invalid_argument here escapes: a reader/validation mismatch
  } catch (const ConfigError& e) {
    FUZZ_CHECK(names_source(e));
  }
  return 0;
}
