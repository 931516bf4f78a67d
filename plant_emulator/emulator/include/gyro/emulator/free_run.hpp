// The emulator run in process as a bench records a ring-down: every sample it sends is
// answered at once with all electrodes at 0 V (DriveMode::Free), so the device vibrates
// freely from emulator.x0_m under the configured rotation.  The samples go through the
// bus codec and the front end's capacitance-to-deflection conversion the runner uses,
// so the record carries the emulator's noise, quantisation and wire scaling.
// Used by `gyro-emulator --record-csv` and the discrepancy tests.  Not real-time.
#pragma once

#include <vector>

#include "gyro/emulator/emulator.hpp"

namespace gyro::emu {

struct FreeRun {
  std::vector<double> t_s, x_m, y_m;   // device time, front-end deflection
  std::vector<double> omega_rad_per_s; // applied rate at each sample
  EmulatorStats stats;
};

// `seconds` of device time (at least one sample).  Throws std::invalid_argument for a
// non-positive duration; stops early (fewer samples) if the mass reaches the gap.
FreeRun run_free_vibration(const EmulatorConfig& cfg, double seconds);

}  // namespace gyro::emu
