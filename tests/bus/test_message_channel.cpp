// FrameIsoTpChannel (drivers/bus/src/message_channel.cpp): the user-space ISO-TP over a
// Transport, here the in-process MemoryBus between two nodes on a fake clock.
#include <gtest/gtest.h>

#include "gyro/bus/memory_bus.hpp"
#include "gyro/bus/message_channel.hpp"
#include "gyro/bus/record_transfer.hpp"

using namespace gyro::bus;
using namespace std::chrono_literals;

namespace {

IsoTpConfig cfg(std::uint32_t tx, std::uint32_t rx) {
  IsoTpConfig c;
  c.tx_id = tx;
  c.rx_id = rx;
  return c;
}

std::vector<std::uint8_t> pattern(std::size_t n, unsigned seed) {
  std::vector<std::uint8_t> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = static_cast<std::uint8_t>(i * 7 + seed + (i >> 9));
  return v;
}

// Steps both channels every 50 us until `done` or `t_end`; returns the time reached.
template <class Done>
double run(MessageChannel& a, MessageChannel& b, double t, double t_end, Done done) {
  for (; t < t_end && !done(); t += 50e-6) {
    a.poll(t);
    b.poll(t);
  }
  return t;
}

// A transport whose sends fail, for the error path.
class FailingTransport final : public Transport {
 public:
  TransportStats stats() const override { return {}; }
  std::string describe() const override { return "failing"; }
  std::string last_error() const override { return "send on test0: No buffer space available"; }

 protected:
  IoStatus do_send(const CanFrame&) override { return IoStatus::Error; }
  IoStatus do_receive(CanFrame&, std::chrono::nanoseconds, std::int64_t*) override {
    return IoStatus::Timeout;
  }
};

}  // namespace

TEST(DriversMessageChannel, MemoryBus32000Bytes) {
  MemoryBus bus(2);
  FrameIsoTpChannel fe(bus.node(0), cfg(0x700, 0x701));
  FrameIsoTpChannel runner(bus.node(1), cfg(0x701, 0x700));
  const auto msg = pattern(32000, 1);
  ASSERT_EQ(fe.send_message(msg), MsgStatus::Ok);
  EXPECT_TRUE(fe.sending());
  EXPECT_EQ(fe.send_message(msg), MsgStatus::Busy);
  std::vector<std::uint8_t> got;
  const double t = run(fe, runner, 0, 5, [&] { return runner.receive_message(got, 0ns) == MsgStatus::Ok; });
  EXPECT_EQ(got, msg);
  EXPECT_FALSE(fe.sending());
  // 508 CFs at STmin 600 us.
  EXPECT_GT(t, 0.30);
  EXPECT_LT(t, 0.32);
  const MessageChannelStats a = fe.stats(), b = runner.stats();
  EXPECT_EQ(a.messages_sent, 1u);
  EXPECT_EQ(a.frames_sent, 509u);  // FF + 508 CFs
  EXPECT_EQ(a.frames_received, 1u);  // the FC
  EXPECT_EQ(b.messages_received, 1u);
  EXPECT_EQ(b.frames_sent, 1u);
  EXPECT_EQ(b.frames_received, 509u);
  EXPECT_EQ(a.send_errors + a.receive_errors + b.send_errors + b.receive_errors, 0u);
  EXPECT_EQ(fe.last_error(), "");
  EXPECT_NE(fe.describe().find("tx 0x700 rx 0x701 CAN FD frames of 64 bytes over memory node 0"),
            std::string::npos)
      << fe.describe();
}

TEST(DriversMessageChannel, BothWaysAtOnce) {
  MemoryBus bus(2);
  FrameIsoTpChannel fe(bus.node(0), cfg(0x700, 0x701));
  FrameIsoTpChannel runner(bus.node(1), cfg(0x701, 0x700));
  const auto up = pattern(5000, 2), down = pattern(3000, 3);
  ASSERT_EQ(fe.send_message(up), MsgStatus::Ok);
  ASSERT_EQ(runner.send_message(down), MsgStatus::Ok);
  std::vector<std::uint8_t> got_up, got_down;
  run(fe, runner, 0, 5, [&] {
    if (got_up.empty()) runner.receive_message(got_up, 0ns);
    if (got_down.empty()) fe.receive_message(got_down, 0ns);
    return !got_up.empty() && !got_down.empty();
  });
  EXPECT_EQ(got_up, up);
  EXPECT_EQ(got_down, down);
}

TEST(DriversMessageChannel, RecordOverTheBusBesideOtherFrames) {
  MemoryBus bus(3);
  FrameIsoTpChannel fe(bus.node(0), cfg(0x700, 0x701));
  FrameIsoTpChannel runner(bus.node(1), cfg(0x701, 0x700));
  RecordHeader h;
  h.n_samples = 1000;
  h.fs_Hz = 100e3;
  std::vector<float> xy(2000);
  for (std::size_t i = 0; i < xy.size(); ++i) xy[i] = static_cast<float>(i) * 1e-9f;
  const auto blocks = encode_record_blocks(5, h, xy, 2048);
  RecordAssembler assembler;
  assembler.start(5, 0);
  std::size_t next = 0;
  const std::uint8_t telemetry[48] = {};
  std::vector<std::uint8_t> m;
  int tick = 0;
  run(fe, runner, 0, 5, [&] {
    if (++tick % 10 == 0) bus.node(2).send(make_fd_frame(0x130, telemetry));  // 2 kHz telemetry
    if (next < blocks.size() && fe.send_message(blocks[next]) == MsgStatus::Ok) ++next;
    while (runner.receive_message(m, 0ns) == MsgStatus::Ok) assembler.on_message(m, 0);
    return assembler.complete();
  });
  ASSERT_TRUE(assembler.complete());
  EXPECT_EQ(assembler.x_m()[999], xy[1998]);
  EXPECT_GT(runner.stats().frames_ignored, 0u);  // the telemetry frames
  EXPECT_EQ(runner.stats().receive_errors, 0u);
}

TEST(DriversMessageChannel, CallerDispatchesFrames) {
  MemoryBus bus(2);
  FrameIsoTpChannel fe(bus.node(0), cfg(0x700, 0x701));
  FrameIsoTpChannel runner(bus.node(1), cfg(0x701, 0x700), /*read_transport=*/false);
  const auto msg = pattern(700, 4);
  ASSERT_EQ(fe.send_message(msg), MsgStatus::Ok);
  std::vector<std::uint8_t> got;
  for (double t = 0; t < 1 && got.empty(); t += 50e-6) {
    fe.poll(t);
    CanFrame f;
    while (bus.node(1).receive(f, 0ns) == IoStatus::Ok) EXPECT_TRUE(runner.on_frame(f, t));
    runner.poll(t);
    runner.receive_message(got, 0ns);
  }
  EXPECT_EQ(got, msg);
}

TEST(DriversMessageChannel, RefusalsAndErrors) {
  IsoTpConfig c = cfg(0x700, 0x701);
  c.max_message = 100;
  c.n_bs_timeout_s = 0.5;
  MemoryBus bus(2);
  FrameIsoTpChannel lonely(bus.node(0), c);
  EXPECT_EQ(lonely.send_message(pattern(101, 0)), MsgStatus::TooLong);
  EXPECT_EQ(lonely.send_message({}), MsgStatus::Error);
  EXPECT_EQ(lonely.last_error(), "isotp send: empty message");
  // Nobody answers the FF: N_Bs runs out.
  ASSERT_EQ(lonely.send_message(pattern(100, 0)), MsgStatus::Ok);
  lonely.poll(0);
  lonely.poll(0.6);
  EXPECT_FALSE(lonely.sending());
  EXPECT_EQ(lonely.stats().tx_fc_timeouts, 1u);
  EXPECT_EQ(lonely.stats().send_errors, 1u);
  EXPECT_EQ(lonely.last_error(), "isotp send: timeout waiting for flow control (N_Bs)");
  // A transport that fails: the message stops and the error names the transport's.
  FailingTransport failing;
  FrameIsoTpChannel ch(failing, c);
  ASSERT_EQ(ch.send_message(pattern(50, 0)), MsgStatus::Ok);
  ch.poll(0);
  EXPECT_FALSE(ch.sending());
  EXPECT_EQ(ch.sender().status(), IsoTpTxStatus::Aborted);
  EXPECT_EQ(ch.stats().send_errors, 1u);
  EXPECT_EQ(ch.last_error(), "transport: send on test0: No buffer space available");
  EXPECT_THROW(FrameIsoTpChannel(failing, cfg(0x700, 0x700)), std::invalid_argument);
}
