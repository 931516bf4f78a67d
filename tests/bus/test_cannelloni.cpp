// cannelloni v2 datagrams (drivers/bus/src/cannelloni.cpp).
#include <gtest/gtest.h>

#include "gyro/bus/cannelloni.hpp"
#include "frames.hpp"

using namespace gyro::bus;
using namespace gyro::bus::testing;

TEST(DriversCannelloni, EncodesTheV2Layout) {
  std::array<std::uint8_t, kCannelloniMaxFrameDatagram> buf{};
  auto classic = make_classic_frame(0x123, bytes({0xAA, 0xBB}));
  ASSERT_EQ(encode_cannelloni(classic, 7, buf), 12u);
  EXPECT_EQ(std::vector<std::uint8_t>(buf.begin(), buf.begin() + 12),
            bytes({2, 0, 7, 0, 1, 0x00, 0x00, 0x01, 0x23, 2, 0xAA, 0xBB}));
  auto fd = make_fd_frame(0x1ABCDEF0, bytes({1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12}), true);
  ASSERT_EQ(encode_cannelloni(fd, 255, buf), 5u + 6u + 12u);
  EXPECT_EQ(std::vector<std::uint8_t>(buf.begin(), buf.begin() + 11),
            bytes({2, 0, 255, 0, 1, 0x9A, 0xBC, 0xDE, 0xF0, 0x80 | 12, 0x01}));
  CanFrame rtr;
  rtr.id = 0x10;
  rtr.rtr = true;
  rtr.len = 4;
  ASSERT_EQ(encode_cannelloni(rtr, 0, buf), 10u);  // no data for remote requests
  EXPECT_EQ(buf[5], 0x40);
  CanFrame invalid;
  invalid.len = 9;
  EXPECT_EQ(encode_cannelloni(invalid, 0, buf), 0u);
  std::array<std::uint8_t, 8> small{};
  EXPECT_EQ(encode_cannelloni(classic, 0, small), 0u);
}

TEST(DriversCannelloni, DecodesAndRejects) {
  std::array<CanFrame, 4> out{};
  CannelloniDatagram info;
  // two frames in one datagram (what cannelloni itself sends under load)
  const auto two = bytes({2, 0, 9, 0, 2, 0, 0, 1, 0x23, 1, 0x55,            // classic
                          0x80, 0, 0, 0x42, 0x80 | 8, 0x03, 1, 2, 3, 4, 5, 6, 7, 8});  // FD
  ASSERT_EQ(decode_cannelloni(two, out, info), DatagramStatus::Ok);
  EXPECT_EQ(info.seq_no, 9);
  EXPECT_EQ(info.count, 2);
  EXPECT_EQ(info.stored, 2u);
  EXPECT_EQ(out[0], make_classic_frame(0x123, bytes({0x55})));
  EXPECT_TRUE(out[1].fd && out[1].extended && out[1].brs && out[1].esi);
  EXPECT_EQ(out[1].id, 0x42u);
  EXPECT_EQ(out[1].len, 8);
  // capacity smaller than the count: validated, first frames kept
  ASSERT_EQ(decode_cannelloni(two, std::span<CanFrame>(out.data(), 1), info), DatagramStatus::Ok);
  EXPECT_EQ(info.stored, 1u);

  for (std::size_t cut = 0; cut < two.size(); ++cut)
    EXPECT_EQ(decode_cannelloni({two.data(), cut}, out, info), DatagramStatus::Truncated) << cut;
  auto v1 = two;
  v1[0] = 1;
  EXPECT_EQ(decode_cannelloni(v1, out, info), DatagramStatus::BadVersion);
  auto ack = two;
  ack[1] = 1;
  EXPECT_EQ(decode_cannelloni(ack, out, info), DatagramStatus::BadVersion);
  auto trailing = two;
  trailing.push_back(0);
  EXPECT_EQ(decode_cannelloni(trailing, out, info), DatagramStatus::Trailing);
  auto badlen = bytes({2, 0, 0, 0, 1, 0, 0, 1, 0x23, 9, 1, 2, 3, 4, 5, 6, 7, 8, 9});
  EXPECT_EQ(decode_cannelloni(badlen, out, info), DatagramStatus::BadFrame);
  auto badfd = bytes({2, 0, 0, 0, 1, 0, 0, 1, 0x23, 0x80 | 13, 0});
  EXPECT_EQ(decode_cannelloni(badfd, out, info), DatagramStatus::BadFrame);
  EXPECT_EQ(info.stored, 0u);
  // empty DATA packet is well formed
  EXPECT_EQ(decode_cannelloni(bytes({2, 0, 0, 0, 0}), out, info), DatagramStatus::Ok);
  EXPECT_EQ(info.count, 0);
}
