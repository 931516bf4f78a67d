#include "gyro/emulator/free_run.hpp"

#include <cmath>
#include <stdexcept>

#include "gyro/bus/lockstep.hpp"
#include "gyro/model/electrostatics.hpp"

namespace gyro::emu {

FreeRun run_free_vibration(const EmulatorConfig& cfg, double seconds) {
  if (!(seconds > 0) || !std::isfinite(seconds)) throw std::invalid_argument("free run: seconds must be > 0");
  EmulatorConfig c = cfg;
  c.emulator.mode = Mode::Lockstep;
  Emulator emu(c);
  const bus::FrameCodec codec(c.bus);
  const auto periods = static_cast<std::uint64_t>(std::llround(seconds * c.emulator.control_rate_Hz));
  FreeRun run;
  run.t_s.reserve(periods + 1);
  run.x_m.reserve(periods + 1);
  run.y_m.reserve(periods + 1);
  double wall = 0;
  std::uint16_t drive_seq = 0;
  emu.start(wall);
  for (;;) {
    bus::CanFrame f;
    bool got = false;
    bus::CapacitanceSample s;
    while (emu.pop_output(wall, f))
      if (codec.decode(f, s) == bus::CodecStatus::Ok) got = true;
    if (!got) break;  // nothing new: the emulator stopped answering (cannot happen at 0 V)
    std::array<double, 8> C_F;
    for (int i = 0; i < 8; ++i) C_F[i] = s.C_fF[i] * 1e-15;
    const Eigen::Vector2d q = deflection_from_capacitances(c.model.device.el, C_F);
    run.t_s.push_back(1e-9 * static_cast<double>(s.device_time_ns));
    run.x_m.push_back(q.x());
    run.y_m.push_back(q.y());
    run.omega_rad_per_s.push_back(c.model.rotation.rate(run.t_s.back()));
    if (emu.periods() >= periods || (s.status & kSamplePullIn)) break;
    bus::DriveVoltages d;
    d.seq = drive_seq++;
    d.answers_seq = bus::lockstep::answers(s.seq);
    d.mode = bus::DriveMode::Free;
    bus::CanFrame out;
    codec.encode(d, out);
    wall += 1e-6;  // fake wall time: far inside every deadline
    emu.on_frame(out, wall);
  }
  run.stats = emu.stats();
  return run;
}

}  // namespace gyro::emu
