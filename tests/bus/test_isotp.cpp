// ISO 15765-2 in user space (drivers/bus/src/isotp.cpp): frame forms, round trips,
// STmin pacing, block size, flow control, and each way a message breaks.
#include <gtest/gtest.h>

#include <numeric>

#include "isotp_sim.hpp"

using namespace gyro::bus;
using gyro::bus::test::FaultShim;
using gyro::bus::test::run_link;

namespace {

// The front end's side (data on 0x700) and the runner's (flow control on 0x701).
IsoTpConfig sender_cfg() {
  IsoTpConfig c;
  c.tx_id = 0x700;
  c.rx_id = 0x701;
  return c;
}
IsoTpConfig receiver_cfg() {
  IsoTpConfig c;
  c.tx_id = 0x701;
  c.rx_id = 0x700;
  return c;
}

std::vector<std::uint8_t> pattern(std::size_t n, unsigned seed = 1) {
  std::vector<std::uint8_t> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = static_cast<std::uint8_t>((i * 131 + seed * 7 + (i >> 8)) & 0xFF);
  return v;
}

// Sends `msg` through the shim; returns the message the receiver got (empty: none).
std::vector<std::uint8_t> transfer(IsoTpSender& tx, IsoTpReceiver& rx, FaultShim& shim,
                                   const std::vector<std::uint8_t>& msg, double t0 = 0.0,
                                   test::LinkRun* run = nullptr) {
  EXPECT_EQ(tx.start(msg), IsoTpTxStatus::InProgress);
  test::LinkRun r = run_link(tx, rx, shim, t0, 50e-6, t0 + 30.0);
  if (run) *run = r;
  std::vector<std::uint8_t> got;
  rx.pop_message(got);
  return got;
}

}  // namespace

class DriversIsoTpRoundTrip : public ::testing::TestWithParam<std::size_t> {};

TEST_P(DriversIsoTpRoundTrip, MessageArrivesWhole) {
  const std::size_t n = GetParam();
  IsoTpSender tx(sender_cfg());
  IsoTpReceiver rx(receiver_cfg());
  FaultShim shim;
  const auto msg = pattern(n);
  test::LinkRun run;
  EXPECT_EQ(transfer(tx, rx, shim, msg, 0.0, &run), msg);
  EXPECT_TRUE(tx.done());
  EXPECT_EQ(rx.counters().messages_received, 1u);
  EXPECT_EQ(rx.last_error(), IsoTpRxError::None);
  // Frames: one SF up to 62 bytes; else FF (62 or 58 bytes) + 63-byte CFs.
  const std::size_t ff_data = n <= 4095 ? 62 : 58;
  const std::size_t want = n <= 62 ? 1 : 1 + (n - ff_data + 62) / 63;
  EXPECT_EQ(run.frames.size(), want);
  for (std::size_t i = 0; i < run.frames.size(); ++i) {
    const CanFrame& f = run.frames[i];
    EXPECT_TRUE(f.valid());
    EXPECT_TRUE(f.fd && f.brs);
    EXPECT_EQ(f.id, 0x700u);
    if (i + 1 < run.frames.size()) {
      EXPECT_EQ(f.len, 64) << "frame " << i;
    }
  }
  EXPECT_EQ(run.fc_times_s.size(), n <= 62 ? 0u : 1u);  // BS 0: one FC after the FF
}

INSTANTIATE_TEST_SUITE_P(Lengths, DriversIsoTpRoundTrip,
                         ::testing::Values(1, 7, 8, 62, 63, 4095, 4096, 32000, 65535),
                         [](const auto& info) { return std::to_string(info.param) + "_bytes"; });

TEST(DriversIsoTp, FrameFormsAndPadding) {
  IsoTpSender tx(sender_cfg());
  CanFrame f;
  // 3 bytes: short SF, padded to 8 with 0xCC.
  const std::vector<std::uint8_t> three = {0xA1, 0xA2, 0xA3};
  tx.start(three);
  ASSERT_TRUE(tx.poll(0, f));
  EXPECT_EQ(f.len, 8);
  const std::uint8_t sf[8] = {0x03, 0xA1, 0xA2, 0xA3, 0xCC, 0xCC, 0xCC, 0xCC};
  EXPECT_TRUE(std::equal(sf, sf + 8, f.data.begin()));
  // 20 bytes: escape SF (0x00, 20), 22 bytes padded to 24.
  tx.start(pattern(20));
  ASSERT_TRUE(tx.poll(0, f));
  EXPECT_EQ(f.len, 24);
  EXPECT_EQ(f.data[0], 0x00);
  EXPECT_EQ(f.data[1], 20);
  EXPECT_EQ(f.data[22], 0xCC);
  // 4095 bytes: 12-bit FF.  4096: the 32-bit escape, big-endian.
  tx.start(pattern(4095));
  ASSERT_TRUE(tx.poll(0, f));
  EXPECT_EQ(f.data[0], 0x1F);
  EXPECT_EQ(f.data[1], 0xFF);
  tx.abort();
  tx.start(pattern(40000));
  ASSERT_TRUE(tx.poll(0, f));
  EXPECT_EQ(f.data[0], 0x10);
  EXPECT_EQ(f.data[1], 0x00);
  EXPECT_EQ((f.data[2] << 24) | (f.data[3] << 16) | (f.data[4] << 8) | f.data[5], 40000);
  EXPECT_EQ(f.data[6], pattern(40000)[0]);
}

TEST(DriversIsoTp, ClassicFramesRoundTrip) {
  IsoTpConfig a = sender_cfg(), b = receiver_cfg();
  a.fd = b.fd = false;
  a.frame_len = b.frame_len = 8;
  IsoTpSender tx(a);
  IsoTpReceiver rx(b);
  FaultShim shim;
  test::LinkRun run;
  const auto msg = pattern(100);
  EXPECT_EQ(transfer(tx, rx, shim, msg, 0.0, &run), msg);
  EXPECT_EQ(run.frames.size(), 1u + (100 - 6 + 6) / 7);  // FF 6 bytes, CFs 7
  for (const CanFrame& f : run.frames) EXPECT_TRUE(!f.fd && f.len == 8);
}

TEST(DriversIsoTp, StMinCodes) {
  EXPECT_EQ(encode_st_min(0), 0x00);
  EXPECT_EQ(encode_st_min(-1), 0x00);
  EXPECT_EQ(encode_st_min(50e-6), 0xF1);   // rounded up
  EXPECT_EQ(encode_st_min(100e-6), 0xF1);
  EXPECT_EQ(encode_st_min(600e-6), 0xF6);
  EXPECT_EQ(encode_st_min(900e-6), 0xF9);
  EXPECT_EQ(encode_st_min(950e-6), 0x01);
  EXPECT_EQ(encode_st_min(1e-3), 0x01);
  EXPECT_EQ(encode_st_min(2.5e-3), 0x03);
  EXPECT_EQ(encode_st_min(0.127), 0x7F);
  EXPECT_DOUBLE_EQ(decode_st_min(0xF6), 600e-6);
  EXPECT_DOUBLE_EQ(decode_st_min(0x05), 5e-3);
  EXPECT_DOUBLE_EQ(decode_st_min(0x80), 0.127);  // reserved: the longest
  EXPECT_DOUBLE_EQ(decode_st_min(0xFA), 0.127);
}

TEST(DriversIsoTp, StMinPacesConsecutiveFrames) {
  IsoTpSender tx(sender_cfg());
  IsoTpReceiver rx(receiver_cfg());  // STmin 600 us in its FC
  FaultShim shim;
  tx.start(pattern(2060));  // one default block: FF + 32 CFs
  test::LinkRun run = run_link(tx, rx, shim, 1.0, 10e-6, 3.0);
  ASSERT_EQ(run.frames.size(), 33u);
  ASSERT_EQ(run.fc_times_s.size(), 1u);
  EXPECT_NEAR(run.frame_times_s[0], 1.0, 1e-12);  // the FF at once
  EXPECT_EQ(run.fc_times_s[0], run.frame_times_s[0]);
  // The first CF right after the FC (the next 10 us step).
  EXPECT_LE(run.frame_times_s[1] - run.fc_times_s[0], 10e-6 + 1e-9);
  for (std::size_t i = 2; i < run.frame_times_s.size(); ++i) {
    const double gap = run.frame_times_s[i] - run.frame_times_s[i - 1];
    EXPECT_GE(gap, 600e-6 - 1e-9) << "CF " << i;
    EXPECT_LE(gap, 610e-6 + 1e-9) << "CF " << i;  // within one 10 us step
  }
  EXPECT_DOUBLE_EQ(tx.st_min_s(), 600e-6);
  std::vector<std::uint8_t> got;
  ASSERT_TRUE(rx.pop_message(got));
  EXPECT_EQ(got, pattern(2060));
}

TEST(DriversIsoTp, BlockSizeWaitsForEachFlowControl) {
  IsoTpConfig rc = receiver_cfg();
  rc.block_size = 4;
  rc.st_min_s = 0;
  IsoTpSender tx(sender_cfg());
  IsoTpReceiver rx(rc);
  // By hand: after the FF and each 4 CFs the sender stops until the next FC.
  tx.start(pattern(62 + 63 * 10));  // FF + 10 CFs
  CanFrame f, fc;
  ASSERT_TRUE(tx.poll(0, f));
  rx.on_frame(f, 0);
  EXPECT_FALSE(tx.poll(0, f));  // waiting for the FC
  int cfs = 0, fcs = 0;
  for (int round = 0; round < 3; ++round) {
    ASSERT_TRUE(rx.pop_tx(fc));
    ++fcs;
    EXPECT_EQ(fc.data[0], 0x30);
    EXPECT_EQ(fc.data[1], 4);
    EXPECT_EQ(fc.data[2], 0);
    EXPECT_EQ(fc.len, 8);
    EXPECT_EQ(fc.id, 0x701u);
    tx.on_frame(fc, 0);
    int in_block = 0;
    while (tx.poll(0, f)) {
      rx.on_frame(f, 0);
      ++cfs;
      ++in_block;
    }
    EXPECT_EQ(in_block, round < 2 ? 4 : 2);
  }
  EXPECT_EQ(cfs, 10);
  EXPECT_EQ(fcs, 3);
  EXPECT_FALSE(rx.pop_tx(fc));  // none after the last CF
  EXPECT_TRUE(tx.done());
  std::vector<std::uint8_t> got;
  ASSERT_TRUE(rx.pop_message(got));
  EXPECT_EQ(got, pattern(62 + 63 * 10));
}

// Each way a CF goes wrong breaks the message with a named error and delivers nothing.
struct BrokenCase {
  FaultShim::Fault fault;
  int cf;
  IsoTpRxError expect;
  IsoTpRxError also;  // a second error it causes (None: none)
};
class DriversIsoTpBroken : public ::testing::TestWithParam<BrokenCase> {};

TEST_P(DriversIsoTpBroken, NamedErrorNoMessageThenCleanRestart) {
  const BrokenCase c = GetParam();
  IsoTpSender tx(sender_cfg());
  IsoTpReceiver rx(receiver_cfg());
  FaultShim shim;
  shim.set(c.fault, c.cf);
  const auto msg = pattern(2060);
  EXPECT_TRUE(transfer(tx, rx, shim, msg).empty());
  EXPECT_EQ(shim.applied(), 1);
  EXPECT_EQ(rx.counters().messages_received, 0u);
  EXPECT_EQ(rx.count(c.expect), 1u) << to_string(c.expect);
  if (c.also != IsoTpRxError::None) {
    EXPECT_GE(rx.count(c.also), 1u) << to_string(c.also);
  }
  EXPECT_FALSE(rx.receiving());
  // The broken message's remaining CFs are discarded, not counted as unexpected.
  EXPECT_EQ(rx.count(IsoTpRxError::Unexpected), 0u);
  if (c.cf < 32) {
    EXPECT_GT(rx.counters().cf_discarded, 0u);
  }
  EXPECT_TRUE(tx.done());  // the sender cannot tell: it sent every frame
  // The next message (a new FF) starts cleanly.
  shim.set(FaultShim::Fault::None, 0);
  const auto msg2 = pattern(3000, 9);
  EXPECT_EQ(transfer(tx, rx, shim, msg2, 100.0), msg2);
  EXPECT_EQ(rx.counters().messages_received, 1u);
}

INSTANTIATE_TEST_SUITE_P(
    Faults, DriversIsoTpBroken,
    ::testing::Values(
        BrokenCase{FaultShim::Fault::Drop, 5, IsoTpRxError::WrongSequence, IsoTpRxError::None},
        BrokenCase{FaultShim::Fault::Reorder, 5, IsoTpRxError::WrongSequence, IsoTpRxError::None},
        BrokenCase{FaultShim::Fault::Duplicate, 5, IsoTpRxError::WrongSequence, IsoTpRxError::None},
        BrokenCase{FaultShim::Fault::FlipPci, 5, IsoTpRxError::BadPci, IsoTpRxError::WrongSequence},
        // The last CF (32) lost or unreadable: nothing more comes, N_Cr runs out.
        BrokenCase{FaultShim::Fault::Drop, 32, IsoTpRxError::Timeout, IsoTpRxError::None},
        BrokenCase{FaultShim::Fault::FlipPci, 32, IsoTpRxError::BadPci, IsoTpRxError::Timeout}),
    // "Drop_CF5", "FlipPci_CF32", ...: the fault and the consecutive frame it hits.
    [](const auto& info) {
      return std::string(FaultShim::name(info.param.fault)) + "_CF" + std::to_string(info.param.cf);
    });

TEST(DriversIsoTp, ErrorNames) {
  EXPECT_EQ(to_string(IsoTpRxError::WrongSequence), "wrong sequence number");
  EXPECT_EQ(to_string(IsoTpRxError::Timeout), "timeout waiting for a consecutive frame (N_Cr)");
  EXPECT_EQ(to_string(IsoTpTxStatus::FcTimeout), "timeout waiting for flow control (N_Bs)");
  EXPECT_EQ(to_string(IsoTpTxStatus::Overflow), "overflow from the receiver (FC OVFLW)");
  EXPECT_TRUE(is_failure(IsoTpTxStatus::Aborted));
  EXPECT_FALSE(is_failure(IsoTpTxStatus::Done));
}

TEST(DriversIsoTp, NoFlowControlTimesOut) {
  IsoTpSender tx(sender_cfg());
  tx.start(pattern(100));
  CanFrame f;
  ASSERT_TRUE(tx.poll(5.0, f));  // the FF
  EXPECT_FALSE(tx.poll(5.999, f));
  EXPECT_TRUE(tx.busy());
  EXPECT_FALSE(tx.poll(6.0, f));
  EXPECT_EQ(tx.status(), IsoTpTxStatus::FcTimeout);
  EXPECT_FALSE(tx.busy());
  EXPECT_EQ(tx.counters().messages_failed, 1u);
  EXPECT_EQ(tx.start(pattern(10)), IsoTpTxStatus::InProgress);  // usable again
}

TEST(DriversIsoTp, OverflowFromReceiver) {
  IsoTpConfig rc = receiver_cfg();
  rc.max_message = 1000;
  IsoTpSender tx(sender_cfg());
  IsoTpReceiver rx(rc);
  FaultShim shim;
  EXPECT_TRUE(transfer(tx, rx, shim, pattern(1001)).empty());
  EXPECT_EQ(tx.status(), IsoTpTxStatus::Overflow);
  EXPECT_EQ(rx.count(IsoTpRxError::TooLong), 1u);
  EXPECT_EQ(transfer(tx, rx, shim, pattern(1000), 10.0), pattern(1000));
}

TEST(DriversIsoTp, WaitFramesThenGiveUp) {
  IsoTpConfig sc = sender_cfg();
  sc.max_wait_frames = 2;
  IsoTpSender tx(sc);
  tx.start(pattern(100));
  CanFrame f;
  ASSERT_TRUE(tx.poll(0, f));
  const std::uint8_t wait[3] = {0x31, 0, 0};
  const CanFrame fc = make_fd_frame(0x701, wait);
  EXPECT_TRUE(tx.on_frame(fc, 0.9));
  EXPECT_FALSE(tx.poll(1.5, f));  // a WAIT restarts N_Bs
  EXPECT_TRUE(tx.busy());
  EXPECT_TRUE(tx.on_frame(fc, 1.6));
  EXPECT_TRUE(tx.busy());
  EXPECT_TRUE(tx.on_frame(fc, 1.7));
  EXPECT_EQ(tx.status(), IsoTpTxStatus::TooManyWaits);
  EXPECT_EQ(tx.counters().fc_wait, 3u);
  // A reserved flow status fails the message; an FC when none is awaited is counted.
  tx.start(pattern(100));
  ASSERT_TRUE(tx.poll(2, f));
  const std::uint8_t bad[3] = {0x37, 0, 0};
  EXPECT_TRUE(tx.on_frame(make_fd_frame(0x701, bad), 2));
  EXPECT_EQ(tx.status(), IsoTpTxStatus::BadFlowControl);
  EXPECT_TRUE(tx.on_frame(fc, 3));
  EXPECT_EQ(tx.counters().fc_unexpected, 1u);
  // Not flow control, or another ID: left alone.
  const std::uint8_t cf[3] = {0x21, 0, 0};
  EXPECT_FALSE(tx.on_frame(make_fd_frame(0x701, cf), 3));
  EXPECT_FALSE(tx.on_frame(make_fd_frame(0x702, wait), 3));
}

TEST(DriversIsoTp, StartRefusals) {
  IsoTpConfig c = sender_cfg();
  c.max_message = 100;
  IsoTpSender tx(c);
  EXPECT_EQ(tx.start({}), IsoTpTxStatus::EmptyMessage);
  EXPECT_EQ(tx.start(pattern(101)), IsoTpTxStatus::TooLong);
  EXPECT_EQ(tx.start(pattern(100)), IsoTpTxStatus::InProgress);
  EXPECT_EQ(tx.start(pattern(5)), IsoTpTxStatus::Busy);
  tx.abort();
  EXPECT_EQ(tx.status(), IsoTpTxStatus::Aborted);
}

TEST(DriversIsoTp, ReceiverRefusesMalformedFrames) {
  IsoTpReceiver rx(receiver_cfg());
  auto offer = [&](std::vector<std::uint8_t> bytes, double t = 0) {
    return rx.on_frame(make_fd_frame(0x700, bytes), t);
  };
  EXPECT_TRUE(offer({0x00, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC}));  // SF length 0
  EXPECT_EQ(rx.count(IsoTpRxError::BadPci), 1u);
  EXPECT_TRUE(offer({0x05, 1, 2}));  // SF of 5 in a 3-byte frame
  EXPECT_EQ(rx.count(IsoTpRxError::BadPci), 2u);
  std::vector<std::uint8_t> f12(12, 0xCC);
  f12[0] = 0x03;  // short SF in a frame over 8 bytes: only the escape is valid
  EXPECT_TRUE(offer(f12));
  EXPECT_EQ(rx.count(IsoTpRxError::BadPci), 3u);
  std::vector<std::uint8_t> ff(64, 0xCC);
  ff[0] = 0x10;
  ff[1] = 60;  // an FF for what fits a single frame
  EXPECT_TRUE(offer(ff));
  ff[1] = 0;  // the 32-bit escape for a length <= 4095
  ff[2] = ff[3] = ff[4] = 0;
  ff[5] = 100;
  EXPECT_TRUE(offer(ff));
  EXPECT_TRUE(offer({0x45, 0, 0}));  // reserved type 4
  EXPECT_EQ(rx.count(IsoTpRxError::BadPci), 6u);
  EXPECT_TRUE(offer({0x21, 1, 2, 3}));  // CF with nothing in progress
  EXPECT_EQ(rx.count(IsoTpRxError::Unexpected), 1u);
  // Flow control and other IDs are not the receiver's.
  EXPECT_FALSE(offer({0x30, 0, 0}));
  EXPECT_FALSE(rx.on_frame(make_fd_frame(0x123, std::vector<std::uint8_t>{0x01, 1}), 0));
  EXPECT_EQ(rx.counters().messages_received, 0u);
  CanFrame fc;
  EXPECT_FALSE(rx.pop_tx(fc));
}

TEST(DriversIsoTp, ShortConsecutiveFrameAndInterruption) {
  IsoTpReceiver rx(receiver_cfg());
  std::vector<std::uint8_t> ff(64, 0xAB);
  ff[0] = 0x10;
  ff[1] = 200;  // 200 bytes: FF 62 + CF 63 + CF 63 + CF 12
  rx.on_frame(make_fd_frame(0x700, ff), 0);
  EXPECT_TRUE(rx.receiving());
  std::vector<std::uint8_t> cf(32, 0xAB);
  cf[0] = 0x21;  // a middle CF must fill RX_DL (64)
  rx.on_frame(make_fd_frame(0x700, cf), 0);
  EXPECT_EQ(rx.count(IsoTpRxError::BadLength), 1u);
  EXPECT_FALSE(rx.receiving());
  rx.on_frame(make_fd_frame(0x700, ff), 1);
  const std::vector<std::uint8_t> sf = {0x02, 7, 8};
  rx.on_frame(make_fd_frame(0x700, sf), 1);  // an SF in the middle ends the message
  EXPECT_EQ(rx.count(IsoTpRxError::Interrupted), 1u);
  std::vector<std::uint8_t> got;
  ASSERT_TRUE(rx.pop_message(got));
  EXPECT_EQ(got, (std::vector<std::uint8_t>{7, 8}));
}

TEST(DriversIsoTp, QueueFullRefusesUntilPopped) {
  IsoTpReceiver rx(receiver_cfg(), 2);
  const std::vector<std::uint8_t> sf = {0x01, 42};
  for (int i = 0; i < 3; ++i) rx.on_frame(make_fd_frame(0x700, sf), 0);
  EXPECT_EQ(rx.messages_waiting(), 2u);
  EXPECT_EQ(rx.count(IsoTpRxError::QueueFull), 1u);
  std::uint8_t buf[4];
  EXPECT_EQ(rx.pop_message_into(buf), 1u);
  EXPECT_EQ(buf[0], 42);
  rx.on_frame(make_fd_frame(0x700, sf), 0);
  EXPECT_EQ(rx.messages_waiting(), 2u);
}

TEST(DriversIsoTp, BadConfigThrows) {
  IsoTpConfig c = sender_cfg();
  c.frame_len = 10;
  EXPECT_THROW(IsoTpSender{c}, std::invalid_argument);
  c = sender_cfg();
  c.rx_id = c.tx_id;
  EXPECT_THROW(IsoTpReceiver{c}, std::invalid_argument);
  c = sender_cfg();
  c.tx_id = 0x800;
  EXPECT_THROW(IsoTpSender{c}, std::invalid_argument);
  c.extended = true;
  c.rx_id = 0x18DA00F1;
  EXPECT_NO_THROW(IsoTpSender{c});
  c = sender_cfg();
  c.st_min_s = 0.2;
  EXPECT_THROW(IsoTpReceiver{c}, std::invalid_argument);
  c = sender_cfg();
  c.fd = false;  // classic needs frame_len 8
  EXPECT_THROW(IsoTpSender{c}, std::invalid_argument);
}
