// SocketCanBus without a CAN bus (unit tier): the kernel frame layout conversion, and
// open()'s clear errors, whether or not this kernel has AF_CAN.  The tests that need
// vcan0 are in tests/vcan/ (label vcan, run natively or in the QEMU VM).
#include <gtest/gtest.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstring>

#include "gyro/bus/codec.hpp"
#include "gyro/bus/socketcan.hpp"

using namespace gyro::bus;

namespace {

bool kernel_has_af_can() {
  const int fd = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  if (fd < 0) return false;
  ::close(fd);
  return true;
}

}  // namespace

TEST(SocketCanFrame, FdFrameToKernelAndBack) {
  std::uint8_t bytes[48];
  for (int i = 0; i < 48; ++i) bytes[i] = static_cast<std::uint8_t>(i * 7 + 1);
  CanFrame f = make_fd_frame(0x123, bytes, false, true);
  f.esi = true;
  canfd_frame k;
  ASSERT_EQ(to_kernel_frame(f, k), CANFD_MTU);
  EXPECT_EQ(k.can_id, 0x123U);
  EXPECT_EQ(k.len, 48);
  EXPECT_EQ(k.flags, CANFD_BRS | CANFD_ESI);
  EXPECT_EQ(std::memcmp(k.data, bytes, 48), 0);
  CanFrame back;
  ASSERT_TRUE(from_kernel_frame(k, CANFD_MTU, back));
  EXPECT_EQ(back, f);
}

TEST(SocketCanFrame, ExtendedClassicRtrAndErrorFrames) {
  const std::uint8_t b[3] = {1, 2, 3};
  CanFrame ext = make_classic_frame(0x1ABCDEF0, b, true);
  canfd_frame k;
  ASSERT_EQ(to_kernel_frame(ext, k), CAN_MTU);
  EXPECT_EQ(k.can_id, 0x1ABCDEF0U | CAN_EFF_FLAG);
  CanFrame back;
  ASSERT_TRUE(from_kernel_frame(k, CAN_MTU, back));
  EXPECT_EQ(back, ext);

  CanFrame rtr;
  rtr.id = 0x7FF;
  rtr.rtr = true;
  rtr.len = 4;
  ASSERT_EQ(to_kernel_frame(rtr, k), CAN_MTU);
  EXPECT_EQ(k.can_id, 0x7FFU | CAN_RTR_FLAG);
  ASSERT_TRUE(from_kernel_frame(k, CAN_MTU, back));
  EXPECT_EQ(back, rtr);

  // An error frame as the kernel delivers it: CAN_ERR_FLAG | class, 8 data bytes.
  canfd_frame e{};
  e.can_id = CAN_ERR_FLAG | 0x00000040U;  // CAN_ERR_BUSOFF
  e.len = 8;
  e.data[1] = 0x04;
  ASSERT_TRUE(from_kernel_frame(e, CAN_MTU, back));
  EXPECT_TRUE(back.error);
  EXPECT_EQ(back.id, 0x40U);
  EXPECT_EQ(back.len, 8);
  EXPECT_EQ(back.data[1], 0x04);
  // ... and the codec calls it an error frame, for the caller to count.
  FrameCodec codec;
  Message msg;
  EXPECT_EQ(codec.decode(back, msg), CodecStatus::ErrorFrame);
}

TEST(SocketCanFrame, RejectsBadSizesAndInvalidFrames) {
  canfd_frame k{};
  k.can_id = 0x100;
  k.len = 8;
  CanFrame out;
  EXPECT_FALSE(from_kernel_frame(k, 10, out));           // neither CAN_MTU nor CANFD_MTU
  EXPECT_FALSE(from_kernel_frame(k, CANFD_MTU + 1, out));
  k.len = 13;                                            // not an FD length
  EXPECT_FALSE(from_kernel_frame(k, CANFD_MTU, out));
  k.len = 99;
  EXPECT_FALSE(from_kernel_frame(k, CANFD_MTU, out));
  k.len = 8;
  k.can_id = 0x1000;                                     // 13 bits without EFF flag: masked
  ASSERT_TRUE(from_kernel_frame(k, CAN_MTU, out));
  EXPECT_EQ(out.id, 0x000U);

  CanFrame bad;
  bad.id = 0x800;  // beyond 11 bits
  EXPECT_EQ(to_kernel_frame(bad, k), 0U);
  bad.id = 0x100;
  bad.fd = true;
  bad.len = 13;
  EXPECT_EQ(to_kernel_frame(bad, k), 0U);
}

TEST(SocketCanFrame, ConfiguredIdsAreTheSix) {
  BusConfig cfg;
  const auto ids = configured_ids(cfg);
  ASSERT_EQ(ids.size(), 6U);
  EXPECT_EQ(ids[0], cfg.ids.command);
  EXPECT_EQ(ids[2], cfg.ids.sample);
}

// Without AF_CAN (this development machine, CI): a clear "not supported" error.  With
// AF_CAN (a CAN kernel, the VM): "no such interface" for a name that does not exist.
TEST(SocketCanOpen, MissingCanOrInterfaceGivesClearError) {
  std::string err;
  auto bus = SocketCanBus::open("gyrocan9", {0x120}, err);
  EXPECT_EQ(bus, nullptr);
  if (kernel_has_af_can()) {
    EXPECT_NE(err.find("no such interface gyrocan9"), std::string::npos) << err;
  } else {
    EXPECT_NE(err.find("AF_CAN not supported by this kernel"), std::string::npos) << err;
  }
}

TEST(SocketCanOpen, BadNamesAndIdsAreRefused) {
  std::string err;
  EXPECT_EQ(SocketCanBus::open("", {}, err), nullptr);
  EXPECT_NE(err.find("bad interface name"), std::string::npos) << err;
  err.clear();
  EXPECT_EQ(SocketCanBus::open("a_name_far_too_long_for_ifnamsiz", {}, err), nullptr);
  EXPECT_NE(err.find("bad interface name"), std::string::npos) << err;
  if (kernel_has_af_can()) {
    // "lo" exists but is no CAN interface.
    err.clear();
    EXPECT_EQ(SocketCanBus::open("lo", {}, err), nullptr);
    EXPECT_NE(err.find("not a CAN interface"), std::string::npos) << err;
  }
}
