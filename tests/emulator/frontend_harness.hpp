// The front-end emulator's tests' harness: a fake runner in process that decodes what
// the FrontEndEmulator sends, answers its telemetry with AngleRates, sends FeCommands,
// DcVoltages and Commands, and receives the record with the user-space ISO-TP receiver
// and the RecordAssembler, on fake wall time.  Header-only, test code.
#pragma once

#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <vector>

#include "gyro/bus/isotp.hpp"
#include "gyro/bus/record_transfer.hpp"
#include "gyro/emulator/frontend_emulator.hpp"

namespace gyro::emu::test {

inline EmulatorConfig fe_config(double h_rel = 0, double alpha_deg = 0) {
  EmulatorConfig c;
  c.model.device = paper_device(h_rel, alpha_deg);
  c.emulator.noise_m = 0;
  c.emulator.frontend = true;
  c.emulator.truth_every = 0;
  return c;
}

struct FeHarness {
  explicit FeHarness(const EmulatorConfig& c) : emu(c), codec(c.bus), rx(rx_config(c)) {}
  static bus::IsoTpConfig rx_config(const EmulatorConfig& c) {
    bus::IsoTpConfig i;
    i.tx_id = c.bus.ids.isotp_fc;
    i.rx_id = c.bus.ids.isotp_data;
    i.st_min_s = 0;  // as fast as the sender goes (the tests step wall time coarsely)
    return i;
  }
  FrontEndEmulator emu;
  bus::FrameCodec codec;
  bus::IsoTpReceiver rx;
  // A short gap (the segments come at once: STmin 0) and more rounds than the runner's 3,
  // so that the fault tests can use rates at which a block breaks often.
  bus::RecordAssembler assembler{bus::RecordAssemblerConfig{0.01, 8}};
  double wall = 0;
  std::uint8_t fe_seq = 0, angle_seq = 0;
  std::uint16_t dc_seq = 0;
  std::vector<bus::FeTelemetry> telemetry;  // everything received, in order
  std::vector<bus::DeviceTruth> truth;
  int segments = 0, bad = 0, blocks = 0;
  std::vector<std::uint8_t> message = std::vector<std::uint8_t>(65535);

  // Everything due at `wall`: telemetry and truth decoded, ISO-TP frames to the
  // receiver (its flow control back), complete messages to the assembler.  Returns the
  // telemetry frames received now.
  std::vector<bus::FeTelemetry> take() {
    std::vector<bus::FeTelemetry> now;
    bus::CanFrame f;
    while (emu.pop_output(wall, f)) {
      if (f.id == emu.config().bus.ids.isotp_data) {
        ++segments;
        rx.on_frame(f, wall);
        continue;
      }
      bus::Message m;
      if (codec.decode(f, m) != bus::CodecStatus::Ok) {
        ++bad;
        continue;
      }
      if (auto* t = std::get_if<bus::FeTelemetry>(&m)) now.push_back(*t);
      if (auto* d = std::get_if<bus::DeviceTruth>(&m)) truth.push_back(*d);
    }
    bus::CanFrame fc;
    while (rx.pop_tx(fc)) emu.on_frame(fc, wall);
    while (std::size_t n = rx.pop_message_into(message)) {
      ++blocks;
      assembler.on_message(std::span(message).first(n), wall);
    }
    telemetry.insert(telemetry.end(), now.begin(), now.end());
    return now;
  }
  void send(const bus::CanFrame& f) { emu.on_frame(f, wall); }
  void answer(std::uint16_t seq) {
    bus::AngleRate a;
    a.seq = angle_seq++;
    a.answers_seq = seq;
    bus::CanFrame f;
    ASSERT_EQ(codec.encode(a, f), bus::CodecStatus::Ok);
    send(f);
  }
  void fe(bus::FeCommandCode code, std::uint8_t u8 = 0, double a0 = 0, double a1 = 0, double a2 = 0) {
    bus::FeCommand c;
    c.seq = fe_seq++;
    c.code = code;
    c.arg_u8 = u8;
    c.arg = {a0, a1, a2};
    bus::CanFrame f;
    ASSERT_EQ(codec.encode(c, f), bus::CodecStatus::Ok);
    send(f);
  }
  void dc(const std::array<double, 8>& V) {
    bus::DcVoltages d;
    d.seq = dc_seq++;
    d.V = V;
    bus::CanFrame f;
    ASSERT_EQ(codec.encode(d, f), bus::CodecStatus::Ok);
    send(f);
  }
  void command(bus::CommandCode code, std::uint8_t u8 = 0, double a0 = 0, double a1 = 0, double a2 = 0) {
    bus::Command c;
    c.code = code;
    c.arg_u8 = u8;
    c.arg = {a0, a1, a2};
    bus::CanFrame f;
    ASSERT_EQ(codec.encode(c, f), bus::CodecStatus::Ok);
    send(f);
  }
  // Lockstep: answers the newest telemetry n times, `step_s` of wall time apart (the
  // ISO-TP segments and flow control flow in between).
  void run(int n, double step_s = 1e-4) {
    for (int i = 0; i < n; ++i) {
      take();
      ASSERT_FALSE(telemetry.empty());
      answer(telemetry.back().seq);
      wall += step_s;
      emu.poll(wall);
      take();
    }
  }
};

inline std::array<double, 8> bias(double V) { return {V, V, V, V, V, V, V, V}; }

}  // namespace gyro::emu::test
