// The emulator tests' harness: a fake runner in process that decodes what the emulator
// sends and answers with drives, on fake wall time.  Header-only, test code.
#pragma once

#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <vector>

#include "gyro/emulator/emulator.hpp"
#include "gyro/model/electrostatics.hpp"
#include "gyro/model/readout.hpp"

namespace gyro::emu::test {

inline EmulatorConfig config(double h_rel = 0, double alpha_deg = 0) {
  EmulatorConfig c;
  c.model.device = paper_device(h_rel, alpha_deg);
  c.emulator.noise_m = 0;
  return c;
}

// A fake runner: decodes what the emulator sends, answers with drives.
struct Harness {
  explicit Harness(const EmulatorConfig& c) : emu(c), codec(c.bus) {}
  Emulator emu;
  bus::FrameCodec codec;
  double wall = 0;
  std::uint16_t drive_seq = 0;

  // Every sample due at `wall`, decoded (a frame that does not decode is counted in
  // bad); the DeviceTruth frames go to `truths`.
  std::vector<bus::CapacitanceSample> take() {
    std::vector<bus::CapacitanceSample> v;
    bus::CanFrame f;
    while (emu.pop_output(wall, f)) {
      bus::CapacitanceSample s;
      bus::DeviceTruth t;
      if (codec.kind(f) == bus::FrameKind::Truth && codec.decode(f, t) == bus::CodecStatus::Ok) truths.push_back(t);
      else if (codec.decode(f, s) == bus::CodecStatus::Ok) v.push_back(s);
      else ++bad;
    }
    return v;
  }
  std::vector<bus::DeviceTruth> truths;
  bus::CanFrame drive_frame(std::uint16_t answers, const std::array<double, 8>& V = {},
                            bus::DriveMode mode = bus::DriveMode::Operate) {
    bus::DriveVoltages d;
    d.seq = drive_seq++;
    d.answers_seq = answers;
    d.mode = mode;
    d.V = V;
    bus::CanFrame f;
    EXPECT_EQ(codec.encode(d, f), bus::CodecStatus::Ok);
    return f;
  }
  void drive(std::uint16_t answers, const std::array<double, 8>& V = {},
             bus::DriveMode mode = bus::DriveMode::Operate) {
    emu.on_frame(drive_frame(answers, V, mode), wall);
  }
  // Lockstep: answer the last sample, n times; returns the samples received.
  std::vector<bus::CapacitanceSample> run(int n, const std::array<double, 8>& V = {},
                                          bus::DriveMode mode = bus::DriveMode::Operate) {
    std::vector<bus::CapacitanceSample> all;
    for (int i = 0; i < n; ++i) {
      drive(emu.last_sample_seq(), V, mode);
      wall += 1e-5;
      for (auto& s : take()) all.push_back(s);
    }
    return all;
  }
  void command(bus::CommandCode code, std::uint8_t arg_u8 = 0, double a0 = 0, double a1 = 0,
               double a2 = 0) {
    bus::Command c;
    c.code = code;
    c.arg_u8 = arg_u8;
    c.arg = {a0, a1, a2};
    bus::CanFrame f;
    ASSERT_EQ(codec.encode(c, f), bus::CodecStatus::Ok);
    emu.on_frame(f, wall);
  }
  int bad = 0;
};

inline std::size_t bad(const Emulator& e, bus::CodecStatus s) {
  return e.stats().bad_frames[static_cast<std::size_t>(s)];
}

inline Eigen::Vector2d decoded_deflection(const ElectrodeGeometry& el, const bus::CapacitanceSample& s) {
  std::array<double, 8> C;
  for (int k = 0; k < 8; ++k) C[k] = s.C_fF[k] * 1e-15;
  return deflection_from_capacitances(el, C);
}

}  // namespace gyro::emu::test
