// CAN FD frame times and bus load (drivers/bus/bitrate.hpp).
#include <gtest/gtest.h>

#include "gyro/bus/bitrate.hpp"

using namespace gyro::bus;

TEST(DriversBitrate, CanFdFrameTimes) {
  // 48 bytes at 1/8 Mbit/s: 31 us arbitration + (5+384+4+21)*1.25/8 us data = ~95.7 us.
  EXPECT_NEAR(gyro::bus::canfd_frame_time_s(48) * 1e6, 31 + 517.5 / 8, 1e-9);
  // The project's lockstep at 200 kHz (a sample and a drive frame a period) is ~38x what
  // a 1/8 Mbit/s CAN FD bus carries: only vcan (or the UDP bus) can.
  EXPECT_GT(gyro::bus::canfd_bus_load(2 * 200e3, 48), 30.0);
  // ... while a 5 kHz loop fits.
  EXPECT_LT(gyro::bus::canfd_bus_load(2 * 5e3, 48), 1.0);
  // A classic 8-byte-class short frame is faster than a long one.
  EXPECT_LT(gyro::bus::canfd_frame_time_s(8), gyro::bus::canfd_frame_time_s(64));
}
