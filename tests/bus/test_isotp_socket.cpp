// KernelIsoTpChannel without a CAN bus (unit tier): open()'s clear errors, whether or
// not this kernel has AF_CAN and CAN_ISOTP.  The transfer on vcan0 is in
// tests/vcan/test_isotp_vcan.cpp (label vcan, in the QEMU VM).
#include <gtest/gtest.h>
#include <linux/can.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>

#include "gyro/bus/isotp_socket.hpp"

using namespace gyro::bus;

namespace {

// 0 when this kernel opens CAN_ISOTP sockets, else socket()'s errno.
int isotp_socket_errno() {
  const int fd = ::socket(PF_CAN, SOCK_DGRAM, CAN_ISOTP);
  if (fd < 0) return errno;
  ::close(fd);
  return 0;
}

IsoTpConfig cfg() {
  IsoTpConfig c;
  c.tx_id = 0x700;
  c.rx_id = 0x701;
  return c;
}

}  // namespace

TEST(DriversIsoTpSocket, OpenFailsWithAClearError) {
  std::string err;
  auto ch = KernelIsoTpChannel::open("gyro_none0", cfg(), err);
  EXPECT_EQ(ch, nullptr);
  const int e = isotp_socket_errno();
  if (e == EAFNOSUPPORT) {
    EXPECT_NE(err.find("isotp: AF_CAN not supported by this kernel"), std::string::npos) << err;
  } else if (e == EPROTONOSUPPORT) {
    EXPECT_NE(err.find("no CAN_ISOTP sockets"), std::string::npos) << err;
    EXPECT_NE(err.find("modprobe can-isotp"), std::string::npos) << err;
  } else {
    ASSERT_EQ(e, 0) << "socket(): " << err;
    EXPECT_NE(err.find("isotp: no such interface gyro_none0"), std::string::npos) << err;
  }
  std::cout << "open: " << err << "\n";
}

TEST(DriversIsoTpSocket, BadArgumentsNamed) {
  std::string err;
  EXPECT_EQ(KernelIsoTpChannel::open("", cfg(), err), nullptr);
  EXPECT_EQ(err, "isotp: bad interface name ''");
  IsoTpConfig c = cfg();
  c.frame_len = 13;
  EXPECT_EQ(KernelIsoTpChannel::open("vcan0", c, err), nullptr);
  EXPECT_NE(err.find("frame_len"), std::string::npos) << err;
}
