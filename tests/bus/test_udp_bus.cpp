// The UDP bus on in-process sockets (drivers/bus/src/udp_bus.cpp).
#include <gtest/gtest.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cstring>

#include "gyro/bus/cannelloni.hpp"
#include "gyro/bus/codec.hpp"
#include "gyro/bus/sequence.hpp"
#include "gyro/bus/udp_bus.hpp"
#include "frames.hpp"

using namespace gyro::bus;
using namespace gyro::bus::testing;
using namespace std::chrono_literals;

namespace {

// A raw socket for writing arbitrary datagrams at a bus node.
struct RawSender {
  int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  ~RawSender() { ::close(fd); }
  void send(std::uint16_t port, const std::vector<std::uint8_t>& d) const {
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(::sendto(fd, d.data(), d.size(), 0, reinterpret_cast<sockaddr*>(&a), sizeof a),
              static_cast<ssize_t>(d.size()));
  }
};

}  // namespace

TEST(DriversUdpBus, RoundTripOfEveryFrameType) {
  std::string err;
  auto g = UdpBus::open_group(2, err);
  ASSERT_EQ(g.size(), 2u) << err;
  Transport& a = *g[0];
  Transport& b = *g[1];
  const FrameCodec codec;
  const Message msgs[] = {sample(), drive(), status(), params(), angle(), command()};
  for (const auto& m : msgs) {
    CanFrame f, got;
    ASSERT_EQ(codec.encode(m, f), CodecStatus::Ok);
    ASSERT_EQ(a.send(f), IoStatus::Ok) << a.last_error();
    std::int64_t t = 0;
    ASSERT_EQ(b.receive(got, 1s, &t), IoStatus::Ok);
    EXPECT_EQ(got, f);
    EXPECT_GT(t, 1600000000LL * 1000000000LL);  // wall-clock receive time
    Message back;
    EXPECT_EQ(codec.decode(got, back), CodecStatus::Ok);
    EXPECT_EQ(back.index(), m.index());
    // and the other way
    ASSERT_EQ(b.send(f), IoStatus::Ok);
    ASSERT_EQ(a.receive(got, 1s), IoStatus::Ok);
    EXPECT_EQ(got, f);
  }
  // classic, extended, RTR and error frames pass as well
  CanFrame rtr = make_classic_frame(0x1FFFFFFF, bytes({}), true);
  rtr.rtr = true;
  rtr.len = 2;
  CanFrame e;
  e.error = true;
  e.id = 0x40;
  e.len = 8;
  for (const CanFrame& f : {make_classic_frame(0x7FF, bytes({1, 2, 3})), rtr, e}) {
    CanFrame got;
    ASSERT_EQ(a.send(f), IoStatus::Ok);
    ASSERT_EQ(b.receive(got, 1s), IoStatus::Ok);
    EXPECT_EQ(got, f);
  }
  const TransportStats sa = a.stats(), sb = b.stats();
  EXPECT_EQ(sa.frames_sent, 9u);
  EXPECT_EQ(sb.frames_received, 9u);
  EXPECT_EQ(sa.frames_received, 6u);
  EXPECT_EQ(sb.bad_datagrams + sb.datagrams_lost + sb.send_errors + sb.receive_errors, 0u);
  EXPECT_NE(a.describe().find("udp 127.0.0.1:"), std::string::npos);
}

TEST(DriversUdpBus, EveryNodeSeesEveryOtherNodesFrames) {
  std::string err;
  auto g = UdpBus::open_group(3, err);
  ASSERT_EQ(g.size(), 3u) << err;
  for (std::size_t i = 0; i < 3; ++i) {
    ASSERT_EQ(g[i]->send(make_fd_frame(0x100 + i, bytes({int(i)}))), IoStatus::Ok);
  }
  for (std::size_t i = 0; i < 3; ++i) {
    std::vector<std::uint32_t> ids;
    CanFrame f;
    while (g[i]->receive(f, 20ms) == IoStatus::Ok) ids.push_back(f.id);
    std::sort(ids.begin(), ids.end());
    std::vector<std::uint32_t> want;
    for (std::size_t j = 0; j < 3; ++j)
      if (j != i) want.push_back(0x100 + j);  // not its own, as a CAN_RAW socket
    EXPECT_EQ(ids, want) << "node " << i;
  }
}

TEST(DriversUdpBus, TimeoutAndNonBlockingReceive) {
  std::string err;
  auto g = UdpBus::open_group(2, err);
  ASSERT_EQ(g.size(), 2u) << err;
  CanFrame f;
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(g[1]->receive(f, 0ns), IoStatus::Timeout);
  EXPECT_EQ(g[1]->receive(f, 10ms), IoStatus::Timeout);
  const auto dt = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(dt, 10ms);
  EXPECT_LT(dt, 500ms);
  ASSERT_EQ(g[0]->send(make_fd_frame(0x120, bytes({1}))), IoStatus::Ok);
  EXPECT_EQ(g[1]->receive(f, 0ns), IoStatus::Ok);  // already there: no wait needed
  CanFrame invalid;
  invalid.len = 9;
  EXPECT_EQ(g[0]->send(invalid), IoStatus::InvalidFrame);
  EXPECT_EQ(g[0]->stats().frames_sent, 1u);
}

TEST(DriversUdpBus, BadDatagramsAreCountedNotDelivered) {
  std::string err;
  auto g = UdpBus::open_group(2, err);
  ASSERT_EQ(g.size(), 2u) << err;
  UdpBus& rx = *g[1];
  RawSender raw;
  const auto good = bytes({2, 0, 0, 0, 1, 0, 0, 1, 0x23, 1, 0x55});
  raw.send(rx.local_port(), bytes({}));                           // empty: truncated
  raw.send(rx.local_port(), bytes({2, 0, 0}));                    // short header
  raw.send(rx.local_port(), bytes({2, 0, 0, 0, 1, 0, 0, 1}));     // frame cut short
  raw.send(rx.local_port(), bytes({1, 0, 0, 0, 1, 0, 0, 1, 0x23, 1, 0x55}));  // version 1
  raw.send(rx.local_port(), bytes({2, 0, 0, 0, 1, 0, 0, 1, 0x23, 12, 1, 2, 3, 4, 5, 6, 7, 8,
                                   9, 10, 11, 12}));               // classic len 12
  auto trailing = good;
  trailing.push_back(0xEE);
  raw.send(rx.local_port(), trailing);
  raw.send(rx.local_port(), good);
  CanFrame f;
  ASSERT_EQ(rx.receive(f, 1s), IoStatus::Ok);
  EXPECT_EQ(f, make_classic_frame(0x123, bytes({0x55})));
  EXPECT_EQ(rx.receive(f, 0ns), IoStatus::Timeout);
  const TransportStats s = rx.stats();
  EXPECT_EQ(s.bad_datagrams, 6u);
  EXPECT_EQ(s.bad_truncated, 3u);
  EXPECT_EQ(s.bad_version, 1u);
  EXPECT_EQ(s.bad_frame, 1u);
  EXPECT_EQ(s.bad_trailing, 1u);
  EXPECT_EQ(s.frames_received, 1u);
}

TEST(DriversUdpBus, DatagramCountersAndMultiFrameDatagrams) {
  std::string err;
  auto g = UdpBus::open_group(2, err);
  ASSERT_EQ(g.size(), 2u) << err;
  UdpBus& rx = *g[1];
  RawSender raw;
  for (int seq : {0, 1, 5, 3, 5}) {  // 2, 4 lost; 3 late; 5 repeated
    raw.send(rx.local_port(), bytes({2, 0, seq, 0, 2, 0, 0, 1, 0x23, 1, seq,  // two frames
                                     0, 0, 1, 0x24, 0}));
  }
  CanFrame f;
  int n = 0;
  while (rx.receive(f, 20ms) == IoStatus::Ok) ++n;
  EXPECT_EQ(n, 10);
  EXPECT_EQ(rx.stats().datagrams_lost, 2u);
}

TEST(DriversUdpBus, ConfiguredPortsAndBindErrors) {
  std::string err;
  // take two free ports, release them, then open a bus on them from a BusConfig; another
  // process may grab a released port in between, so try a few times
  std::uint16_t p0 = 0, p1 = 0;
  BusConfig cfg;
  std::unique_ptr<UdpBus> a, b;
  for (int attempt = 0; attempt < 5 && !(a && b); ++attempt) {
    {
      auto g = UdpBus::open_group(2, err);
      ASSERT_EQ(g.size(), 2u) << err;
      p0 = g[0]->local_port();
      p1 = g[1]->local_port();
    }
    cfg.udp_ports = {p0, p1};
    a = UdpBus::open(cfg, 0, err);
    b = a ? UdpBus::open(cfg, 1, err) : nullptr;
    if (!(a && b)) a.reset();
  }
  ASSERT_TRUE(a && b) << err;
  EXPECT_EQ(a->local_port(), p0);
  ASSERT_EQ(a->send(make_fd_frame(0x120, bytes({9}))), IoStatus::Ok);
  CanFrame f;
  ASSERT_EQ(b->receive(f, 1s), IoStatus::Ok);
  EXPECT_EQ(f.data[0], 9);

  auto clash = UdpBus::open(cfg, 0, err);  // port already bound
  EXPECT_FALSE(clash);
  EXPECT_NE(err.find("cannot bind 127.0.0.1:" + std::to_string(p0)), std::string::npos) << err;
  EXPECT_FALSE(UdpBus::open(cfg, 2, err));
  EXPECT_NE(err.find("node index 2"), std::string::npos) << err;
  UdpBusOptions o;
  o.host = "not-an-address";
  EXPECT_FALSE(UdpBus::open(o, err));
  EXPECT_NE(err.find("bad host address"), std::string::npos) << err;
}

TEST(DriversUdpBus, LockstepPingPongIsFastAndLossless) {
  // 5000 request/answer round trips in lockstep, counters checked at both ends.
  std::string err;
  auto g = UdpBus::open_group(2, err);
  ASSERT_EQ(g.size(), 2u) << err;
  const FrameCodec codec;
  SequenceTracker at_emulator(16), at_runner(16);
  CapacitanceSample s = sample();
  DriveVoltages d = drive();
  CanFrame f;
  for (int i = 0; i < 5000; ++i) {
    s.seq = static_cast<std::uint16_t>(i);
    ASSERT_EQ(codec.encode(s, f), CodecStatus::Ok);
    ASSERT_EQ(g[0]->send(f), IoStatus::Ok);
    ASSERT_EQ(g[1]->receive(f, 1s), IoStatus::Ok);
    CapacitanceSample got;
    ASSERT_EQ(codec.decode(f, got), CodecStatus::Ok);
    at_runner.update(got.seq);
    d.seq = static_cast<std::uint16_t>(i + 100);
    d.answers_seq = got.seq;
    ASSERT_EQ(codec.encode(d, f), CodecStatus::Ok);
    ASSERT_EQ(g[1]->send(f), IoStatus::Ok);
    ASSERT_EQ(g[0]->receive(f, 1s), IoStatus::Ok);
    DriveVoltages dg;
    ASSERT_EQ(codec.decode(f, dg), CodecStatus::Ok);
    EXPECT_EQ(dg.answers_seq, s.seq);
    at_emulator.update(dg.seq);
  }
  EXPECT_EQ(at_runner.stats().in_order, 4999u);
  EXPECT_EQ(at_emulator.stats().lost, 0u);
  EXPECT_EQ(g[0]->stats().datagrams_lost + g[1]->stats().datagrams_lost, 0u);
}
