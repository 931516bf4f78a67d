// CAN frame lengths after the Linux kernel's include/linux/can/length.h, frame times at
// two bit rates, bus load, and front-end mode's budget (drivers/bus/bitrate.hpp,
// drivers/bus/src/bitrate.cpp, docs/frontend.md §7).
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <stdexcept>

#include "gyro/bus/bitrate.hpp"
#include "gyro/bus/codec.hpp"

using namespace gyro::bus;

TEST(DriversBitrate, KernelFrameBits) {
  // The kernel's CANFD_FRAME_LEN_MAX-style figures: 64-byte FD, 11-bit ID.
  EXPECT_EQ(can_frame_bits(true, false, 64, false), 579u);
  EXPECT_EQ(can_frame_bits(true, false, 64, true), 712u);
  // Classic 8-byte, 11-bit ID.
  EXPECT_EQ(can_frame_bits(false, false, 8, false), 111u);
  EXPECT_EQ(can_frame_bits(false, false, 8, true), 135u);
  // 29-bit IDs: classic 39+64+15 stuffed, +10+3; FD 41+512 stuffed, +33+9+3.
  EXPECT_EQ(can_frame_bits(false, true, 8, false), 131u);
  EXPECT_EQ(can_frame_bits(false, true, 8, true), 118u + 117u / 4 + 13u);
  EXPECT_EQ(can_frame_bits(true, true, 64, true), 553u + 552u / 4 + 45u);
  // the CRC field grows past 16 bytes
  EXPECT_EQ(can_frame_bits(true, false, 20, false) - can_frame_bits(true, false, 16, false), 32u + 5u);
  EXPECT_EQ(can_bitstuffing_len(17), 21u);
  EXPECT_EQ(can_bitstuffing_len(1), 1u);
  EXPECT_THROW(can_frame_bits(false, false, 9, true), std::invalid_argument);
  EXPECT_THROW(can_frame_bits(true, false, 65, true), std::invalid_argument);
  static_assert(can_frame_bits(true, false, 64, true) == 712);
}

TEST(DriversBitrate, NominalDataSplit) {
  // FD with BRS: 17 arbitration bits stuffed to 21, CRC delimiter, 9 footer, 3 IFS.
  const CanFrameBits b = can_frame_bit_split(true, false, 48, true);
  EXPECT_EQ(b.nominal, 34u);
  EXPECT_EQ(b.nominal + b.data, can_frame_bits(true, false, 48, true));
  EXPECT_EQ(can_frame_bit_split(true, false, 48, false).nominal, 30u);
  // classic, or FD without BRS: every bit nominal
  EXPECT_EQ(can_frame_bit_split(false, false, 8, true).data, 0u);
  EXPECT_EQ(can_frame_bit_split(true, false, 48, true, false).data, 0u);
  // docs/frontend.md §7's figures at 1 / 5 Mbit/s
  const CanFdTiming t{1e6, 5e6};
  EXPECT_NEAR(frame_time_s(true, false, 48, true, t) * 1e6, 137.6, 1e-9);
  EXPECT_NEAR(frame_time_s(true, false, 16, true, t) * 1e6, 72.6, 1e-9);
  // classic at 1 Mbit/s: 135 us worst case
  EXPECT_NEAR(frame_time_s(false, false, 8, true, t) * 1e6, 135.0, 1e-9);
}

TEST(DriversBitrate, BusLoadOfFlows) {
  const CanFdTiming t{1e6, 5e6};
  const std::array<BusFlow, 2> flows{{{"a", 48, 1000}, {"b", 16, 2000}}};
  EXPECT_NEAR(bus_load(flows, t), 1000 * 137.6e-6 + 2000 * 72.6e-6, 1e-12);
  EXPECT_EQ(bus_load(std::span<const BusFlow>{}, t), 0.0);
}

TEST(DriversBitrate, SampleModeBudget) {
  // gyro-rt's sample-mode figures: FD, 11-bit, BRS, worst-case stuffing at 1 / 8 Mbit/s.
  // 48 bytes: 34 nominal bits + 518 data bits = 98.75 us (the former approximation gave
  // 95.7 us: it counted 31 nominal bits and stuffed the CRC field).
  EXPECT_NEAR(canfd_frame_time_s(48) * 1e6, 34 + 518.0 / 8, 1e-9);
  EXPECT_EQ(canfd_frame_bits(48), 552.0);
  // The project's lockstep at 200 kHz (a sample and a drive frame a period) is ~40x what
  // a 1/8 Mbit/s CAN FD bus carries: only vcan (or the UDP bus) can.
  EXPECT_GT(canfd_bus_load(2 * 200e3, 48), 30.0);
  EXPECT_NEAR(2 * 200e3 * canfd_frame_bits(kSampleLen) * 1e-6, 220.8, 1e-9);  // Mbit/s
  // ... while a 5 kHz loop fits.
  EXPECT_LT(canfd_bus_load(2 * 5e3, 48), 1.0);
  EXPECT_LT(canfd_frame_time_s(8), canfd_frame_time_s(64));
}

TEST(DriversBitrate, FrontEndBudgetAtTheDefaults) {
  const FrontEndLinkConfig fe;
  const CanFdTiming t{1e6, 5e6};
  const FrontEndBudget b = frontend_bus_budget(fe, t, 50, 100);
  // one FeTelemetry (137.6 us) and one AngleRate (72.6 us) per 500 us tick
  EXPECT_NEAR(b.tick_load * 100, 42.0, 0.1);
  EXPECT_NEAR(b.tick_load, 2000 * (137.6e-6 + 72.6e-6), 1e-12);
  // Status at 50 Hz and truth at 100 Hz (32 bytes: 105.6 us), a re-trim's DcVoltages and
  // two FeCommands at the default 50 Hz: ~3.1 %
  EXPECT_NEAR(b.operate_load - b.tick_load,
              150 * 105.6e-6 + 50 * (2 * frame_time_s(true, false, 20, true, t) + 137.6e-6), 1e-12);
  EXPECT_LT(b.operate_load, 0.46);
  // transfer: the 64-byte data frames (169.6 us) every 600 us add 28.3 %; the telemetry
  // drops to one tick in 10 (4.2 %); one flow control frame a block of 33 frames
  EXPECT_EQ(isotp_frames_per_block(2048), 33u);
  const double data = 169.6e-6 / 600e-6;
  EXPECT_NEAR(data * 100, 28.27, 0.01);
  EXPECT_NEAR(b.transfer_load - (b.operate_load - b.tick_load), b.tick_load / 10 + data * (1 + 1.0 / 33), 1e-12);
  EXPECT_EQ(b.worst_load(), b.operate_load);
  EXPECT_EQ(b.operate_flows.size(), 6u);
  EXPECT_EQ(b.transfer_flows.size(), 8u);
  EXPECT_STREQ(b.transfer_flows[2].name, "ISO-TP data");
}

TEST(DriversBitrate, FrontEndBudgetEdges) {
  FrontEndLinkConfig fe;
  const CanFdTiming t{1e6, 5e6};
  // STmin 0: the data frames go back to back, the wire is full
  fe.st_min_us = 0;
  EXPECT_GT(frontend_bus_budget(fe, t, 0, 0).transfer_load, 1.0);
  // a faster loop is what max_load catches
  fe = {};
  fe.loop_rate_Hz = 4000;
  EXPECT_GT(frontend_bus_budget(fe, t, 0, 0).operate_load, 0.8);
  EXPECT_EQ(isotp_frames_per_block(8), 1u);   // 20 bytes: a single first frame's room
  EXPECT_EQ(isotp_frames_per_block(50), 1u);  // 62 bytes
  EXPECT_EQ(isotp_frames_per_block(51), 2u);
  EXPECT_THROW(frontend_bus_budget({}, t, -1, 0), std::invalid_argument);
  EXPECT_THROW(frontend_bus_budget({}, t, 0, std::nan("")), std::invalid_argument);
}
