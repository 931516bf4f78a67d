// CanFrame: FD lengths, validity, Linux CAN IDs, equality (drivers/bus/can_frame.hpp).
#include <gtest/gtest.h>

#include <cstring>

#include "gyro/bus/can_frame.hpp"
#include "frames.hpp"

using namespace gyro::bus;
using namespace gyro::bus::testing;

TEST(DriversCanFrame, FdLengthRules) {
  const std::vector<int> valid = {0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64};
  for (int n = 0; n <= 70; ++n) {
    const bool want = std::find(valid.begin(), valid.end(), n) != valid.end();
    EXPECT_EQ(is_valid_fd_length(n), want) << n;
  }
  for (std::uint8_t dlc = 0; dlc < 16; ++dlc) {
    EXPECT_EQ(fd_length_for_dlc(dlc), valid[dlc]);
    EXPECT_EQ(fd_dlc_for_length(valid[dlc]), dlc);
  }
  EXPECT_EQ(fd_round_up_length(9), 12);
  EXPECT_EQ(fd_round_up_length(33), 48);
  EXPECT_EQ(fd_round_up_length(64), 64);
  EXPECT_EQ(fd_round_up_length(65), 64);
}

TEST(DriversCanFrame, Validity) {
  CanFrame f;
  f.id = 0x7FF;
  f.len = 8;
  EXPECT_TRUE(f.valid());
  f.len = 9;
  EXPECT_FALSE(f.valid());  // classic: at most 8
  f.fd = true;
  EXPECT_FALSE(f.valid());  // 9 is no FD length
  f.len = 12;
  EXPECT_TRUE(f.valid());
  f.rtr = true;
  EXPECT_FALSE(f.valid());  // no remote request in FD
  f.rtr = false;
  f.id = 0x800;
  EXPECT_FALSE(f.valid());  // beyond 11 bits
  f.extended = true;
  EXPECT_TRUE(f.valid());
  f.id = 0x20000000;
  EXPECT_FALSE(f.valid());  // beyond 29 bits
  CanFrame c;
  c.brs = true;
  EXPECT_FALSE(c.valid());  // BRS only on FD
}

TEST(DriversCanFrame, LinuxCanIdRoundTrip) {
  CanFrame f;
  f.id = 0x1ABCDEF0;
  f.extended = true;
  EXPECT_EQ(f.linux_can_id(), 0x9ABCDEF0u);
  CanFrame g;
  g.set_linux_can_id(0x9ABCDEF0u);
  EXPECT_TRUE(g.extended);
  EXPECT_EQ(g.id, 0x1ABCDEF0u);
  g.set_linux_can_id(0x40000123u);
  EXPECT_TRUE(g.rtr);
  EXPECT_FALSE(g.extended);
  EXPECT_EQ(g.id, 0x123u);
  g.set_linux_can_id(0x20000004u);
  EXPECT_TRUE(g.error);
  EXPECT_EQ(g.id, 4u);
  EXPECT_EQ(g.linux_can_id(), 0x20000004u);
}

TEST(DriversCanFrame, EqualityIgnoresPadding) {
  auto a = make_fd_frame(0x120, bytes({1, 2, 3}));
  auto b = a;
  b.data[10] = 99;
  EXPECT_EQ(a, b);
  b.data[2] = 4;
  EXPECT_NE(a, b);
}
