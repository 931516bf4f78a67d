// The model's configuration tables: [device], [electrodes], [rotation].
#pragma once

#include <set>
#include <stdexcept>
#include <string>

#include "gyro/model/device.hpp"
#include "gyro/params/config_file.hpp"
#include "gyro/model/rotation.hpp"

namespace toml { inline namespace v3 { class table; } }

namespace gyro {

struct ModelConfig {
  DeviceParams device;
  RotationProfile rotation;
};

// Tables understood here: [device], [electrodes], [rotation] (with [[rotation.step]],
// [[rotation.ramp]], [[rotation.sine]]).  Other top-level tables must be listed in
// `other_tables` (they belong to another component), else they are an error, as is any
// unknown key inside a known table.
ModelConfig parse_model_config(const std::string& text, const std::string& source,
                               const std::set<std::string>& other_tables = {});
ModelConfig load_model_config(const std::string& path,
                              const std::set<std::string>& other_tables = {});

}  // namespace gyro
