// The model's configuration tables: [device], [electrodes], [rotation], declared once as
// parameter tables (gyro/params/param_table.hpp).
#pragma once

#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "gyro/model/device.hpp"
#include "gyro/model/rotation.hpp"
#include "gyro/params/config_file.hpp"
#include "gyro/params/param_table.hpp"

namespace gyro {

struct ModelConfig {
  DeviceParams device;
  RotationProfile rotation;
};

// [device] as written in the file (relative h, degrees, Q), turned into DeviceParams after
// reading.  Alternative forms: h_rel | h_N_per_m; (kn, h, alpha) | xi1..xi4; Q | tau1_s, tau2_s.
struct DeviceKeys {
  double m_kg = 4.10e-10;
  double kn_N_per_m = 1.55;
  double h_rel = 0;
  double h_N_per_m = 0;
  double alpha_deg = 0;
  double xi1_N_per_m = 1.55;
  double xi2_N_per_m = 0;
  double xi3_N_per_m = 0;
  double xi4_N_per_m = 0;
  double Q = kInf;
  double tau1_s = kInf;
  double tau2_s = kInf;
  double theta_tau_deg = 0;
  double perturb_h_rel = 0;
  double perturb_alpha_deg = 0;
  double k3_N_per_m3 = 0;
  double dkn_per_s = 0;
  double mu_per_m2 = 0;
};

struct RotationStepKeys { double rate_rad_per_s = 0, t_s = 0, rise_s = RotationTerm{}.rise; };
struct RotationRampKeys { double slope_rad_per_s2 = 0, t0_s = 0, t1_s = kInf; };
struct RotationSineKeys { double amplitude_rad_per_s = 0, freq_Hz = 0, phase_deg = 0; };
struct RotationKeys {
  double rate_rad_per_s = 0;
  std::vector<RotationStepKeys> step;
  std::vector<RotationRampKeys> ramp;
  std::vector<RotationSineKeys> sine;
};

const params::Table<DeviceKeys>& device_table();
const params::Table<ElectrodeGeometry>& electrodes_table();
const params::Table<RotationKeys>& rotation_table();
// [device], [electrodes], [rotation], in the order a file lists them.
std::vector<const params::TableBase*> model_tables();
inline const std::set<std::string> kModelTables{"device", "electrodes", "rotation"};

// Reads the model's three tables of `doc` (other tables are left to their owners).
ModelConfig read_model_config(const params::Document& doc);

// Tables understood here: [device], [electrodes], [rotation] (with [[rotation.step]],
// [[rotation.ramp]], [[rotation.sine]]).  Other top-level tables must be listed in
// `other_tables` (they belong to another component), else they are an error, as is any
// unknown key inside a known table.
ModelConfig parse_model_config(const std::string& text, const std::string& source,
                               const std::set<std::string>& other_tables = {},
                               const std::vector<params::Override>& overrides = {});
ModelConfig load_model_config(const std::string& path,
                              const std::set<std::string>& other_tables = {},
                              const std::vector<params::Override>& overrides = {});

}  // namespace gyro
