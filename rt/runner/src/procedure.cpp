#include "gyro/runner/procedure.hpp"

namespace gyro {

void drive_safe(bus::DriveVoltages& d) {
  d.mode = bus::DriveMode::Safe;
  d.V.fill(0.0);
}

void drive_voltages(bus::DriveVoltages& d, const DriveVoltages& v, double limit_V, bus::DriveMode mode,
                    std::uint64_t& clamps) {
  const ElectrodeVoltages V = electrode_voltages(v);
  for (int k = 0; k < 4; ++k) {
    d.V[k] = V.Vx[k];
    d.V[4 + k] = V.Vy[k];
  }
  for (auto& x : d.V) {
    if (!std::isfinite(x)) x = 0.0;
    if (std::abs(x) > limit_V) {
      x = std::clamp(x, -limit_V, limit_V);
      ++clamps;
    }
  }
  d.mode = mode;
}

}  // namespace gyro
