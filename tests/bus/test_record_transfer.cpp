// The record transfer (drivers/bus/src/record_transfer.cpp): the block format, CRC-32,
// and the runner's assembler with its re-requests, end to end through IsoTpSender ->
// fault shim -> IsoTpReceiver on a fake clock.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <deque>

#include "gyro/bus/record_transfer.hpp"
#include "isotp_sim.hpp"

using namespace gyro::bus;
using gyro::bus::test::FaultShim;

namespace {

std::span<const std::uint8_t> bytes_of(const char* s) {
  return {reinterpret_cast<const std::uint8_t*>(s), std::strlen(s)};
}

// 4000 samples (32000 bytes): the header block and 16 sample blocks of 2048 (the last 1280).
struct Record {
  RecordHeader h;
  std::vector<float> xy;
};
Record make_record(std::uint32_t n = 4000) {
  Record r;
  r.h.n_samples = n;
  r.h.fs_Hz = 200000.0;
  r.h.release_ns = 123456789012345ULL;
  r.h.zero_x_m = 1.5e-9;
  r.h.zero_y_m = -2.25e-9;
  for (std::uint32_t i = 0; i < n; ++i) {
    const double t = i / r.h.fs_Hz;
    r.xy.push_back(static_cast<float>(2e-6 * std::exp(-t / 0.01) * std::cos(2 * M_PI * 10e3 * t)));
    r.xy.push_back(static_cast<float>(1e-7 * std::sin(2 * M_PI * 10e3 * t)));
  }
  return r;
}

IsoTpConfig link_cfg(std::uint32_t tx, std::uint32_t rx) {
  IsoTpConfig c;
  c.tx_id = tx;
  c.rx_id = rx;
  return c;
}

// The front end (sender on 0x700) and the runner (receiver, FC on 0x701) on one fake
// clock.  RequestBlocks travels instantly (it is a FeCommand frame in the real thing).
// `fault` hits CF 5 of block `block` on its first `times` sends.
struct TransferSim {
  std::vector<std::vector<std::uint8_t>> blocks;
  IsoTpSender tx{link_cfg(0x700, 0x701)};
  IsoTpReceiver rx{link_cfg(0x701, 0x700)};
  RecordAssembler assembler{RecordAssemblerConfig{}};
  FaultShim shim;
  FaultShim::Fault fault = FaultShim::Fault::None;
  int fault_block = -1, fault_times = 0, sends_of_fault_block = 0;
  std::deque<std::size_t> queue;
  std::vector<std::pair<int, int>> requests;
  std::uint64_t errors_seen = 0;
  double t = 0;

  explicit TransferSim(const Record& r, std::uint8_t id = 3) {
    blocks = encode_record_blocks(id, r.h, r.xy, 2048);
    for (std::size_t i = 0; i < blocks.size(); ++i) queue.push_back(i);
  }
  void start_next() {
    const std::size_t i = queue.front();
    queue.pop_front();
    const bool hit = static_cast<int>(i) == fault_block && sends_of_fault_block++ < fault_times;
    shim.set(hit ? fault : FaultShim::Fault::None, 5);
    ASSERT_EQ(tx.start(blocks[i]), IsoTpTxStatus::InProgress);
  }
  void step() {
    if (!tx.busy() && !queue.empty()) start_next();
    CanFrame f;
    while (tx.poll(t, f))
      for (const CanFrame& g : shim.pass(f))
        if (rx.on_frame(g, t)) assembler.note_activity(t);
    rx.poll(t);
    if (rx_errors() != errors_seen) {
      errors_seen = rx_errors();
      assembler.note_link_error(to_string(rx.last_error()));
    }
    while (rx.pop_tx(f)) tx.on_frame(f, t);
    std::vector<std::uint8_t> m;
    while (rx.pop_message(m)) assembler.on_message(m, t);
    std::uint16_t first, count;
    while (assembler.next_request(t, first, count)) {
      requests.emplace_back(first, count);
      for (std::size_t i = first; i < std::size_t{first} + count && i < blocks.size(); ++i)
        queue.push_back(i);
    }
  }
  std::uint64_t rx_errors() const {
    std::uint64_t n = 0;
    for (auto e : rx.counters().errors) n += e;
    return n;
  }
  // Runs until the assembler completes or fails (or 30 s of fake time).
  void run(std::uint8_t id = 3) {
    assembler.start(id, t);
    for (; t < 30.0 && !assembler.complete() && !assembler.failed(); t += 50e-6) step();
  }
};

}  // namespace

TEST(DriversRecordTransfer, Crc32CheckValue) {
  EXPECT_EQ(crc32_ieee(bytes_of("123456789")), 0xCBF43926u);
  EXPECT_EQ(crc32_ieee({}), 0u);
  // Chains as zlib's crc32(crc, ...).
  EXPECT_EQ(crc32_ieee(bytes_of("6789"), crc32_ieee(bytes_of("12345"))), 0xCBF43926u);
  EXPECT_EQ(crc32_ieee(bytes_of("The quick brown fox jumps over the lazy dog")), 0x414FA339u);
}

TEST(DriversRecordTransfer, HeaderLayout) {
  const Record r = make_record(10);
  const auto b = encode_record_header(r.h);
  const std::uint8_t magic[4] = {0x47, 0x59, 0x52, 0x43};  // "GYRC"
  EXPECT_TRUE(std::equal(magic, magic + 4, b.begin()));
  EXPECT_EQ(b[4], 10);
  double fs;
  std::memcpy(&fs, &b[8], 8);  // little-endian host
  EXPECT_EQ(fs, 200000.0);
  RecordHeader back;
  ASSERT_TRUE(decode_record_header(b, back));
  EXPECT_EQ(back.n_samples, 10u);
  EXPECT_EQ(back.release_ns, r.h.release_ns);
  EXPECT_EQ(back.zero_x_m, static_cast<double>(static_cast<float>(r.h.zero_x_m)));
  auto bad = b;
  bad[0] ^= 1;
  EXPECT_FALSE(decode_record_header(bad, back));
  EXPECT_FALSE(decode_record_header(std::span(b).first(31), back));
}

TEST(DriversRecordTransfer, BlockLayout) {
  const Record r = make_record();
  const auto blocks = encode_record_blocks(3, r.h, r.xy, 2048);
  ASSERT_EQ(blocks.size(), 17u);
  EXPECT_EQ(record_block_count(4000, 2048), 17u);
  EXPECT_EQ(record_block_count(0, 2048), 1u);
  EXPECT_EQ(blocks[0].size(), 12u + 32u);
  EXPECT_EQ(blocks[1].size(), 12u + 2048u);
  EXPECT_EQ(blocks[16].size(), 12u + 32000u - 15u * 2048u);
  const auto& b = blocks[7];
  EXPECT_EQ(b[0], 0x52);
  EXPECT_EQ(b[1], 3);
  EXPECT_EQ(b[2] | (b[3] << 8), 7);
  EXPECT_EQ(b[4] | (b[5] << 8), 17);
  EXPECT_EQ(b[6] | (b[7] << 8), 2048);
  const std::uint32_t crc = b[2056] | (b[2057] << 8) | (b[2058] << 16) | (std::uint32_t{b[2059]} << 24);
  EXPECT_EQ(crc, crc32_ieee(std::span(b).first(2056)));
  float x0;
  std::memcpy(&x0, &b[8], 4);
  EXPECT_EQ(x0, r.xy[6 * 512]);  // block 7 starts at sample 6 * 256
  EXPECT_EQ(encode_record_block(3, r.h, r.xy, 2048, 7), b);
  EXPECT_THROW(encode_record_block(3, r.h, r.xy, 2048, 17), std::invalid_argument);
  EXPECT_THROW(encode_record_blocks(3, r.h, r.xy, 2047), std::invalid_argument);
  EXPECT_THROW(encode_record_blocks(3, r.h, std::span(r.xy).first(7), 2048), std::invalid_argument);
  EXPECT_THROW(record_block_count(8000000, 8), std::invalid_argument);
  std::uint8_t small[10];
  EXPECT_EQ(encode_block_into(small, 1, 0, 1, std::span(b).first(4)), 0u);
}

TEST(DriversRecordTransfer, CleanTransferThroughIsoTp) {
  const Record r = make_record();
  TransferSim sim(r);
  sim.run();
  ASSERT_TRUE(sim.assembler.complete()) << sim.assembler.failure_reason();
  EXPECT_EQ(sim.assembler.requests_made(), 0);
  EXPECT_TRUE(sim.requests.empty());
  EXPECT_EQ(sim.assembler.block_count(), 17u);
  EXPECT_EQ(sim.assembler.header().n_samples, 4000u);
  EXPECT_EQ(sim.assembler.header().fs_Hz, 200000.0);
  EXPECT_EQ(sim.assembler.header().release_ns, r.h.release_ns);
  ASSERT_EQ(sim.assembler.x_m().size(), 4000u);
  ASSERT_EQ(sim.assembler.y_m().size(), 4000u);
  for (std::size_t i = 0; i < 4000; ++i) {
    ASSERT_EQ(sim.assembler.x_m()[i], r.xy[2 * i]) << i;
    ASSERT_EQ(sim.assembler.y_m()[i], r.xy[2 * i + 1]) << i;
  }
  // 17 messages, 517 frames, 500 of them CFs at STmin 600 us: about 0.3 s.
  EXPECT_GT(sim.t, 0.28);
  EXPECT_LT(sim.t, 0.34);
}

struct FaultCase {
  FaultShim::Fault fault;
  const char* reason;  // of the persistent failure
};
class DriversRecordTransferFaults : public ::testing::TestWithParam<FaultCase> {};

// A segment broken once: the block is asked for again and the record completes.
TEST_P(DriversRecordTransferFaults, OnceRecoversAfterARequest) {
  const Record r = make_record();
  TransferSim sim(r);
  sim.fault = GetParam().fault;
  sim.fault_block = 7;
  sim.fault_times = 1;
  sim.run();
  ASSERT_TRUE(sim.assembler.complete()) << sim.assembler.failure_reason();
  EXPECT_EQ(sim.assembler.requests_made(), 1);
  ASSERT_EQ(sim.requests.size(), 1u);
  EXPECT_EQ(sim.requests[0], std::make_pair(7, 1));
  EXPECT_EQ(sim.assembler.x_m()[6 * 256], r.xy[2 * 6 * 256]);
  EXPECT_EQ(sim.sends_of_fault_block, 2);
}

// Broken on every send: three requests, then the named failure.
TEST_P(DriversRecordTransferFaults, PersistentFailsWithTheNamedReason) {
  TransferSim sim(make_record());
  sim.fault = GetParam().fault;
  sim.fault_block = 7;
  sim.fault_times = 1000;
  sim.run();
  ASSERT_TRUE(sim.assembler.failed());
  EXPECT_FALSE(sim.assembler.complete());
  EXPECT_EQ(sim.assembler.failure_reason(), GetParam().reason);
  EXPECT_EQ(sim.assembler.requests_made(), 3);
  EXPECT_EQ(sim.requests.size(), 3u);
  EXPECT_EQ(sim.sends_of_fault_block, 4);
  EXPECT_EQ(sim.assembler.missing(), std::vector<std::uint16_t>{7});
  std::uint16_t a, b;
  EXPECT_FALSE(sim.assembler.next_request(sim.t + 10, a, b));
}

INSTANTIATE_TEST_SUITE_P(
    Segments, DriversRecordTransferFaults,
    ::testing::Values(
        FaultCase{FaultShim::Fault::Drop,
                  "record 3: block 7 of 17 missing after 3 requests (not received; last link "
                  "error: wrong sequence number)"},
        FaultCase{FaultShim::Fault::Reorder,
                  "record 3: block 7 of 17 missing after 3 requests (not received; last link "
                  "error: wrong sequence number)"},
        FaultCase{FaultShim::Fault::Duplicate,
                  "record 3: block 7 of 17 missing after 3 requests (not received; last link "
                  "error: wrong sequence number)"},
        FaultCase{FaultShim::Fault::FlipPci,
                  "record 3: block 7 of 17 missing after 3 requests (not received; last link "
                  "error: wrong sequence number)"},
        FaultCase{FaultShim::Fault::FlipData,
                  "record 3: block 7 of 17 missing after 3 requests (CRC mismatch)"}),
    [](const auto& info) { return std::string(FaultShim::name(info.param.fault)); });

TEST(DriversRecordTransfer, WrongRecordIdIsIgnored) {
  const Record r = make_record(600);
  const auto other = encode_record_blocks(4, r.h, r.xy, 2048);
  const auto mine = encode_record_blocks(3, r.h, r.xy, 2048);
  RecordAssembler a;
  a.start(3, 0);
  for (const auto& b : other) EXPECT_EQ(a.on_message(b, 0), BlockResult::WrongRecord);
  EXPECT_EQ(a.blocks_received(), 0u);
  for (const auto& b : mine) EXPECT_EQ(a.on_message(b, 0), BlockResult::Accepted);
  EXPECT_TRUE(a.complete());
  EXPECT_EQ(a.x_m().size(), 600u);
}

TEST(DriversRecordTransfer, TruncatedAndMalformedBlocks) {
  const Record r = make_record(600);
  const auto blocks = encode_record_blocks(3, r.h, r.xy, 2048);
  RecordAssembler a;
  EXPECT_EQ(a.on_message(blocks[0], 0), BlockResult::NotCollecting);
  a.start(3, 0);
  auto cut = blocks[1];
  cut.resize(cut.size() - 5);
  EXPECT_EQ(a.on_message(cut, 0), BlockResult::Truncated);
  EXPECT_EQ(a.on_message(std::span(blocks[1]).first(7), 0), BlockResult::Truncated);
  auto longer = blocks[1];
  longer.push_back(0);
  EXPECT_EQ(a.on_message(longer, 0), BlockResult::LengthMismatch);
  auto flipped = blocks[1];
  flipped[100] ^= 0x80;
  EXPECT_EQ(a.on_message(flipped, 0), BlockResult::CrcMismatch);
  EXPECT_EQ(a.on_message(std::vector<std::uint8_t>{0x41, 1, 2}, 0), BlockResult::WrongType);
  const std::uint8_t pay[4] = {1, 2, 3, 4};
  ASSERT_EQ(blocks.size(), 4u);  // 4800 bytes of samples: 2048, 2048, 704
  EXPECT_EQ(a.on_message(encode_block(3, 5, 4, pay), 0), BlockResult::BadIndex);
  EXPECT_EQ(a.on_message(encode_block(3, 0, 4, pay), 0), BlockResult::BadHeaderBlock);
  EXPECT_EQ(a.on_message(encode_block(3, 1, 4, pay), 0), BlockResult::BadSampleBlock);
  EXPECT_EQ(a.on_message(blocks[0], 0), BlockResult::Accepted);
  EXPECT_EQ(a.on_message(blocks[0], 0), BlockResult::Duplicate);  // duplicates are fine
  EXPECT_EQ(a.on_message(encode_block(3, 1, 9, pay), 0), BlockResult::CountMismatch);
  EXPECT_EQ(a.block_count(), 4u);
  EXPECT_EQ(a.missing(), (std::vector<std::uint16_t>{1, 2, 3}));
  EXPECT_EQ(a.on_message(blocks[3], 0), BlockResult::Accepted);
  EXPECT_EQ(a.on_message(blocks[2], 0), BlockResult::Accepted);
  EXPECT_EQ(a.on_message(blocks[1], 0), BlockResult::Accepted);  // reordered is fine
  EXPECT_TRUE(a.complete());
  EXPECT_EQ(a.on_message(blocks[1], 0), BlockResult::NotCollecting);
}

TEST(DriversRecordTransfer, RequestRunsAndGapTimer) {
  const Record r = make_record(4000);
  const auto blocks = encode_record_blocks(9, r.h, r.xy, 2048);
  RecordAssembler a({0.05, 2});
  std::uint16_t first = 0, count = 0;
  a.start(9, 10.0);
  // Nothing yet: after the gap, "every block".
  EXPECT_FALSE(a.next_request(10.049, first, count));
  ASSERT_TRUE(a.next_request(10.05, first, count));
  EXPECT_EQ(first, 0);
  EXPECT_EQ(count, 0xFFFF);
  for (std::size_t i : {0, 1, 5, 6, 7, 8, 10, 11, 12, 13, 14, 15, 16}) a.on_message(blocks[i], 10.1);
  // The last block arrived: the runs of missing blocks at once, one a call.
  ASSERT_TRUE(a.next_request(10.1, first, count));
  EXPECT_EQ(first, 2);
  EXPECT_EQ(count, 3);
  ASSERT_TRUE(a.next_request(10.1, first, count));
  EXPECT_EQ(first, 9);
  EXPECT_EQ(count, 1);
  EXPECT_FALSE(a.next_request(10.1, first, count));
  EXPECT_EQ(a.requests_made(), 2);
  // Blocks 2..4 come back, 9 does not; the end of the pass is block 9, so the gap ends it.
  for (std::size_t i : {2, 3, 4}) a.on_message(blocks[i], 10.2);
  EXPECT_FALSE(a.next_request(10.249, first, count));
  EXPECT_FALSE(a.next_request(10.25, first, count));  // retries (2) used up
  ASSERT_TRUE(a.failed());
  EXPECT_EQ(a.failure_reason(), "record 9: block 9 of 17 missing after 2 requests (not received)");
}

TEST(DriversRecordTransfer, InconsistentHeaderFails) {
  Record r = make_record(600);
  auto blocks = encode_record_blocks(3, r.h, r.xy, 2048);
  RecordHeader wrong = r.h;
  wrong.n_samples = 599;
  blocks[0] = encode_block(3, 0, static_cast<std::uint16_t>(blocks.size()), encode_record_header(wrong));
  RecordAssembler a;
  a.start(3, 0);
  for (const auto& b : blocks) a.on_message(b, 0);
  ASSERT_TRUE(a.failed());
  EXPECT_EQ(a.failure_reason(),
            "record 3: the sample blocks hold 4800 bytes, the header says 599 samples (4792 bytes)");
}

TEST(DriversRecordTransfer, ZeroRetriesFailsAtTheFirstBoundary) {
  const Record r = make_record(600);
  const auto blocks = encode_record_blocks(3, r.h, r.xy, 2048);
  RecordAssembler a({0.05, 0});
  a.start(3, 0);
  a.on_message(blocks[0], 0);
  auto bad = blocks[3];
  bad[20] ^= 4;
  a.on_message(bad, 0);  // the last block, broken: the pass is over
  std::uint16_t f, c;
  EXPECT_FALSE(a.next_request(0, f, c));
  EXPECT_EQ(a.failure_reason(),
            "record 3: block 1 of 4 missing after 0 requests (not received); 3 blocks missing in all");
  EXPECT_THROW(RecordAssembler({0, 1}), std::invalid_argument);
  EXPECT_THROW(RecordAssembler({0.05, -1}), std::invalid_argument);
}
