// The record transfer of front-end mode (docs/frontend.md §6): a ring-down record cut
// into blocks, one ISO-TP message each, and the runner's side that puts them back
// together and asks again for the ones that went missing.  Transport-independent: it
// sees whole messages, from any MessageChannel.
//
// A block:  u8 0x52 ('R') | u8 record id | u16 block index | u16 block count |
//           u16 payload length n | n bytes | u32 CRC-32 over the 8 + n bytes before it
// (little-endian; CRC-32 IEEE 802.3 as zlib's crc32).  Block 0's payload is the 32-byte
// record header; blocks 1..count-1 hold the samples x0, y0, x1, y1, .. as f32 metres,
// block_bytes each (the last one shorter).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <map>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace gyro::bus {

inline constexpr std::uint8_t kRecordBlockType = 0x52;
inline constexpr std::uint32_t kRecordMagic = 0x43525947;  // "GYRC" little-endian
inline constexpr std::size_t kRecordHeaderBytes = 32;
inline constexpr std::size_t kBlockHeadBytes = 8;          // type .. payload length
inline constexpr std::size_t kBlockOverheadBytes = 12;     // head + CRC-32
inline constexpr std::size_t kMaxBlocks = 65535;           // the u16 block count

// CRC-32 (IEEE 802.3, reflected 0xEDB88320, init and final xor 0xFFFFFFFF), chainable as
// zlib's crc32(crc, buf, len): crc32_ieee(b) == crc32_ieee(b2, crc32_ieee(b1)) for b = b1 b2.
// check("123456789") = 0xCBF43926.  Pure, real-time safe.
std::uint32_t crc32_ieee(std::span<const std::uint8_t> bytes, std::uint32_t crc = 0);

struct RecordHeader {
  std::uint32_t n_samples = 0;  // sample pairs (x, y)
  double fs_Hz = 0.0;           // the inner sample rate
  std::uint64_t release_ns = 0; // device_time_ns of the release
  double zero_x_m = 0.0;        // the settle phase's zero (sent as f32)
  double zero_y_m = 0.0;
};

std::array<std::uint8_t, kRecordHeaderBytes> encode_record_header(const RecordHeader& h);
// False when the size is not 32 or the magic is wrong.
bool decode_record_header(std::span<const std::uint8_t> bytes, RecordHeader& out);

// Blocks of a record of n_samples with block_bytes of samples a block (header included).
// Throws std::invalid_argument when block_bytes is not a positive multiple of 8 or the
// count passes 65535.
std::size_t record_block_count(std::size_t n_samples, std::size_t block_bytes);

// One block into the caller's buffer; returns its size, 0 when `out` is too small or the
// payload is longer than 65535.  Pure, real-time safe.
std::size_t encode_block_into(std::span<std::uint8_t> out, std::uint8_t record_id,
                              std::uint16_t index, std::uint16_t count,
                              std::span<const std::uint8_t> payload);
std::vector<std::uint8_t> encode_block(std::uint8_t record_id, std::uint16_t index,
                                       std::uint16_t count, std::span<const std::uint8_t> payload);
// Block `index` of a record (for a re-send): the header for 0, else that slice of xy.
// xy holds 2 n_samples floats (x0, y0, x1, ..).  Throws std::invalid_argument when
// xy.size() != 2 h.n_samples, on a bad block_bytes, or index >= the block count.
std::vector<std::uint8_t> encode_record_block(std::uint8_t record_id, const RecordHeader& h,
                                              std::span<const float> xy, std::size_t block_bytes,
                                              std::size_t index);
// Every block of the record, in order.
std::vector<std::vector<std::uint8_t>> encode_record_blocks(std::uint8_t record_id,
                                                            const RecordHeader& h,
                                                            std::span<const float> xy,
                                                            std::size_t block_bytes);

// What a received message was found to be.
enum class BlockResult : std::uint8_t {
  Accepted,        // a new block of the record
  Duplicate,       // a block already held (ignored)
  NotCollecting,   // start() not called, or the record is complete or failed
  WrongType,       // byte 0 is not 0x52
  Truncated,       // shorter than its length field says
  LengthMismatch,  // longer than its length field says
  CrcMismatch,     // the CRC-32 does not match
  WrongRecord,     // another record id
  BadIndex,        // index >= count, or count 0
  CountMismatch,   // a count that differs from the record's earlier blocks
  BadHeaderBlock,  // block 0 without the 32-byte header or its magic
  BadSampleBlock,  // a sample block whose payload is empty or not whole (x, y) pairs
};
std::string_view to_string(BlockResult r);

// The parts of a block, without checks beyond the length (used by the assembler and tests).
struct BlockView {
  std::uint8_t type = 0, record_id = 0;
  std::uint16_t index = 0, count = 0;
  std::span<const std::uint8_t> payload;
};
// Accepted when the type, length and CRC hold; else the first check that failed.
BlockResult decode_block(std::span<const std::uint8_t> message, BlockView& out);

struct RecordAssemblerConfig {
  double gap_s = 0.05;  // runner.transfer_gap_s: silence that ends a pass
  int retries = 3;      // runner.transfer_retries: request rounds before failing
};

// The runner's side.  Not real-time safe: it allocates as blocks arrive (call it from
// the thread that handles the record, not from the tick).  Throws std::invalid_argument
// on a bad config.
class RecordAssembler {
 public:
  explicit RecordAssembler(const RecordAssemblerConfig& cfg = {});

  // Forgets any earlier record and waits for this one; now_s starts the gap timer.
  void start(std::uint8_t record_id, double now_s);
  // One received ISO-TP message.  Any message counts as activity for the gap timer.
  BlockResult on_message(std::span<const std::uint8_t> message, double now_s);
  // Activity below the message level (an ISO-TP segment arrived): restarts the gap timer.
  void note_activity(double now_s);
  // The link's last error (e.g. "wrong sequence number"), named in the failure reason
  // of blocks that never arrived.
  void note_link_error(std::string_view what);

  // The request policy.  After the last block of a pass arrived (block count-1, or the
  // last block asked for), or after gap_s without a message, it hands out the runs of
  // missing blocks, one run a call, as RequestBlocks(first, count).  Each such round is
  // one request; after `retries` rounds the next boundary fails the record.  Before any
  // block arrived the count is unknown: the run is (0, 65535), "every block".
  bool next_request(double now_s, std::uint16_t& first, std::uint16_t& count);

  bool collecting() const { return started_ && !complete_ && !failed_; }
  bool complete() const { return complete_; }
  bool failed() const { return failed_; }
  // E.g. "record 3: block 7 of 17 missing after 3 requests (CRC mismatch)".
  const std::string& failure_reason() const { return reason_; }
  std::vector<std::uint16_t> missing() const;  // indices; empty while the count is unknown

  std::uint8_t record_id() const { return record_id_; }
  std::size_t block_count() const { return slots_.size(); }  // 0 until a block arrived
  std::size_t blocks_received() const { return received_; }
  int requests_made() const { return requests_; }
  BlockResult last_result() const { return last_result_; }

  // The result, once complete().
  const RecordHeader& header() const { return header_; }
  const std::vector<double>& x_m() const { return x_m_; }
  const std::vector<double>& y_m() const { return y_m_; }

 private:
  struct Slot {
    bool have = false;
    BlockResult last_problem = BlockResult::Accepted;  // Accepted: none seen
    std::vector<std::uint8_t> payload;
  };
  BlockResult check_block(const BlockView& b);
  void remember_problem(std::span<const std::uint8_t> message, BlockResult r);
  void see_index(std::uint16_t index);
  void finish();
  void fail(std::string reason);
  std::string missing_reason(std::size_t index) const;
  std::vector<std::pair<std::uint16_t, std::uint16_t>> missing_runs() const;

  RecordAssemblerConfig cfg_;
  bool started_ = false, complete_ = false, failed_ = false;
  std::uint8_t record_id_ = 0;
  std::vector<Slot> slots_;
  std::map<std::uint16_t, BlockResult> early_problems_;  // before the count was known
  std::size_t received_ = 0;
  int requests_ = 0;
  double last_activity_s_ = 0.0;
  long pass_end_ = -1;          // the index that ends this pass; -1: the record's last
  bool pass_end_seen_ = false;
  std::vector<std::pair<std::uint16_t, std::uint16_t>> pending_;  // runs still to hand out
  std::string link_error_;
  std::string reason_;
  BlockResult last_result_ = BlockResult::Accepted;
  RecordHeader header_;
  std::vector<double> x_m_, y_m_;
};

}  // namespace gyro::bus
