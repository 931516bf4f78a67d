#include "gyro/bus/record_transfer.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <stdexcept>

namespace gyro::bus {

namespace {

constexpr std::array<std::uint32_t, 256> make_crc_table() {
  std::array<std::uint32_t, 256> t{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1U) ? 0xEDB88320U ^ (c >> 1) : c >> 1;
    t[i] = c;
  }
  return t;
}
constexpr std::array<std::uint32_t, 256> kCrcTable = make_crc_table();

// Little-endian fields, byte by byte (independent of the host's order).
void put_le(std::uint8_t* p, std::uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
std::uint64_t get_le(const std::uint8_t* p, int bytes) {
  std::uint64_t v = 0;
  for (int i = 0; i < bytes; ++i) v |= std::uint64_t{p[i]} << (8 * i);
  return v;
}
void put_f32(std::uint8_t* p, float v) { put_le(p, std::bit_cast<std::uint32_t>(v), 4); }
float get_f32(const std::uint8_t* p) {
  return std::bit_cast<float>(static_cast<std::uint32_t>(get_le(p, 4)));
}

void check_block_bytes(std::size_t block_bytes) {
  if (block_bytes == 0 || block_bytes % 8 != 0 || block_bytes > 0xFFFF - 7)
    throw std::invalid_argument("record transfer: block_bytes must be a positive multiple of 8 "
                                "up to 65528 (whole x, y pairs of f32)");
}

std::string plural(long n, const char* word) {
  return std::to_string(n) + " " + word + (n == 1 ? "" : "s");
}

}  // namespace

std::uint32_t crc32_ieee(std::span<const std::uint8_t> bytes, std::uint32_t crc) {
  crc = ~crc;
  for (std::uint8_t b : bytes) crc = kCrcTable[(crc ^ b) & 0xFFU] ^ (crc >> 8);
  return ~crc;
}

std::array<std::uint8_t, kRecordHeaderBytes> encode_record_header(const RecordHeader& h) {
  std::array<std::uint8_t, kRecordHeaderBytes> b{};
  put_le(&b[0], kRecordMagic, 4);
  put_le(&b[4], h.n_samples, 4);
  put_le(&b[8], std::bit_cast<std::uint64_t>(h.fs_Hz), 8);
  put_le(&b[16], h.release_ns, 8);
  put_f32(&b[24], static_cast<float>(h.zero_x_m));
  put_f32(&b[28], static_cast<float>(h.zero_y_m));
  return b;
}

bool decode_record_header(std::span<const std::uint8_t> b, RecordHeader& out) {
  if (b.size() != kRecordHeaderBytes || get_le(&b[0], 4) != kRecordMagic) return false;
  out.n_samples = static_cast<std::uint32_t>(get_le(&b[4], 4));
  out.fs_Hz = std::bit_cast<double>(get_le(&b[8], 8));
  out.release_ns = get_le(&b[16], 8);
  out.zero_x_m = get_f32(&b[24]);
  out.zero_y_m = get_f32(&b[28]);
  return true;
}

std::size_t record_block_count(std::size_t n_samples, std::size_t block_bytes) {
  check_block_bytes(block_bytes);
  const std::size_t bytes = n_samples * 8;
  const std::size_t count = 1 + (bytes + block_bytes - 1) / block_bytes;
  if (count > kMaxBlocks)
    throw std::invalid_argument("record transfer: " + std::to_string(n_samples) +
                                " samples need " + std::to_string(count) +
                                " blocks; the block count is a u16 (raise block_bytes)");
  return count;
}

std::size_t encode_block_into(std::span<std::uint8_t> out, std::uint8_t record_id,
                              std::uint16_t index, std::uint16_t count,
                              std::span<const std::uint8_t> payload) {
  const std::size_t n = payload.size();
  if (n > 0xFFFF || out.size() < n + kBlockOverheadBytes) return 0;
  out[0] = kRecordBlockType;
  out[1] = record_id;
  put_le(&out[2], index, 2);
  put_le(&out[4], count, 2);
  put_le(&out[6], n, 2);
  std::copy(payload.begin(), payload.end(), out.begin() + kBlockHeadBytes);
  const std::uint32_t crc = crc32_ieee(out.first(kBlockHeadBytes + n));
  put_le(&out[kBlockHeadBytes + n], crc, 4);
  return n + kBlockOverheadBytes;
}

std::vector<std::uint8_t> encode_block(std::uint8_t record_id, std::uint16_t index,
                                       std::uint16_t count, std::span<const std::uint8_t> payload) {
  if (payload.size() > 0xFFFF)
    throw std::invalid_argument("record transfer: a block payload is at most 65535 bytes");
  std::vector<std::uint8_t> out(payload.size() + kBlockOverheadBytes);
  encode_block_into(out, record_id, index, count, payload);
  return out;
}

std::vector<std::uint8_t> encode_record_block(std::uint8_t record_id, const RecordHeader& h,
                                              std::span<const float> xy, std::size_t block_bytes,
                                              std::size_t index) {
  if (xy.size() != 2 * std::size_t{h.n_samples})
    throw std::invalid_argument("record transfer: xy holds " + std::to_string(xy.size()) +
                                " values, the header says " + std::to_string(h.n_samples) +
                                " (x, y) samples");
  const std::size_t count = record_block_count(h.n_samples, block_bytes);
  if (index >= count)
    throw std::invalid_argument("record transfer: block " + std::to_string(index) + " of " +
                                std::to_string(count) + " does not exist");
  const auto c = static_cast<std::uint16_t>(count);
  const auto i = static_cast<std::uint16_t>(index);
  if (index == 0) return encode_block(record_id, 0, c, encode_record_header(h));
  const std::size_t per_block = block_bytes / 4;  // floats
  const std::size_t first = (index - 1) * per_block;
  const std::size_t n = std::min(per_block, xy.size() - first);
  std::vector<std::uint8_t> payload(4 * n);
  for (std::size_t k = 0; k < n; ++k) put_f32(&payload[4 * k], xy[first + k]);
  return encode_block(record_id, i, c, payload);
}

std::vector<std::vector<std::uint8_t>> encode_record_blocks(std::uint8_t record_id,
                                                            const RecordHeader& h,
                                                            std::span<const float> xy,
                                                            std::size_t block_bytes) {
  const std::size_t count = record_block_count(h.n_samples, block_bytes);
  std::vector<std::vector<std::uint8_t>> blocks;
  blocks.reserve(count);
  for (std::size_t i = 0; i < count; ++i)
    blocks.push_back(encode_record_block(record_id, h, xy, block_bytes, i));
  return blocks;
}

std::string_view to_string(BlockResult r) {
  switch (r) {
    case BlockResult::Accepted: return "accepted";
    case BlockResult::Duplicate: return "duplicate";
    case BlockResult::NotCollecting: return "not collecting";
    case BlockResult::WrongType: return "not a record block";
    case BlockResult::Truncated: return "truncated";
    case BlockResult::LengthMismatch: return "longer than its length field";
    case BlockResult::CrcMismatch: return "CRC mismatch";
    case BlockResult::WrongRecord: return "wrong record id";
    case BlockResult::BadIndex: return "bad block index";
    case BlockResult::CountMismatch: return "block count mismatch";
    case BlockResult::BadHeaderBlock: return "bad header block";
    case BlockResult::BadSampleBlock: return "bad sample block";
  }
  return "unknown";
}

BlockResult decode_block(std::span<const std::uint8_t> m, BlockView& out) {
  if (m.empty() || m[0] != kRecordBlockType) return BlockResult::WrongType;
  if (m.size() < kBlockOverheadBytes) return BlockResult::Truncated;
  const std::size_t n = get_le(&m[6], 2);
  if (m.size() < n + kBlockOverheadBytes) return BlockResult::Truncated;
  if (m.size() > n + kBlockOverheadBytes) return BlockResult::LengthMismatch;
  const auto crc = static_cast<std::uint32_t>(get_le(&m[kBlockHeadBytes + n], 4));
  if (crc32_ieee(m.first(kBlockHeadBytes + n)) != crc) return BlockResult::CrcMismatch;
  out.type = m[0];
  out.record_id = m[1];
  out.index = static_cast<std::uint16_t>(get_le(&m[2], 2));
  out.count = static_cast<std::uint16_t>(get_le(&m[4], 2));
  out.payload = m.subspan(kBlockHeadBytes, n);
  return BlockResult::Accepted;
}

// --- the assembler -------------------------------------------------------------------------

RecordAssembler::RecordAssembler(const RecordAssemblerConfig& cfg) : cfg_(cfg) {
  if (!(cfg_.gap_s > 0.0 && std::isfinite(cfg_.gap_s)))
    throw std::invalid_argument("record transfer: gap_s must be > 0");
  if (cfg_.retries < 0) throw std::invalid_argument("record transfer: retries must be >= 0");
}

void RecordAssembler::start(std::uint8_t record_id, double now_s) {
  *this = RecordAssembler(cfg_);
  started_ = true;
  record_id_ = record_id;
  last_activity_s_ = now_s;
}

void RecordAssembler::note_activity(double now_s) { last_activity_s_ = now_s; }
void RecordAssembler::note_link_error(std::string_view what) { link_error_ = what; }

BlockResult RecordAssembler::on_message(std::span<const std::uint8_t> m, double now_s) {
  last_activity_s_ = now_s;
  if (!collecting()) return last_result_ = BlockResult::NotCollecting;
  BlockView b;
  BlockResult r = decode_block(m, b);
  if (r == BlockResult::Accepted) r = check_block(b);
  else remember_problem(m, r);
  // Any message that names an index of this record can end the pass, even a broken one.
  if (m.size() >= 6 && m[0] == kRecordBlockType && m[1] == record_id_)
    see_index(static_cast<std::uint16_t>(get_le(&m[2], 2)));
  last_result_ = r;
  if (r == BlockResult::Accepted && received_ == slots_.size()) finish();
  return r;
}

BlockResult RecordAssembler::check_block(const BlockView& b) {
  if (b.record_id != record_id_) return BlockResult::WrongRecord;
  if (b.count == 0 || b.index >= b.count) return BlockResult::BadIndex;
  if (!slots_.empty() && b.count != slots_.size()) return BlockResult::CountMismatch;
  BlockResult r = BlockResult::Accepted;
  RecordHeader h;
  if (b.index == 0 && !decode_record_header(b.payload, h)) r = BlockResult::BadHeaderBlock;
  if (b.index > 0 && (b.payload.empty() || b.payload.size() % 8 != 0))
    r = BlockResult::BadSampleBlock;
  if (slots_.empty()) {
    // Only a good block sets the count; a bad one before it is remembered by index.
    if (r != BlockResult::Accepted) {
      early_problems_[b.index] = r;
      return r;
    }
    slots_.resize(b.count);
    for (const auto& [i, p] : early_problems_)
      if (i < slots_.size()) slots_[i].last_problem = p;
    early_problems_.clear();
  }
  Slot& s = slots_[b.index];
  if (s.have) return BlockResult::Duplicate;
  if (r != BlockResult::Accepted) {
    s.last_problem = r;
    return r;
  }
  s.have = true;
  s.payload.assign(b.payload.begin(), b.payload.end());
  ++received_;
  return r;
}

// A broken message still names (likely) which block it was: remember why it is missing.
void RecordAssembler::remember_problem(std::span<const std::uint8_t> m, BlockResult r) {
  if (m.size() < 6 || m[0] != kRecordBlockType || m[1] != record_id_) return;
  const auto index = static_cast<std::uint16_t>(get_le(&m[2], 2));
  if (slots_.empty()) {
    early_problems_[index] = r;
  } else if (index < slots_.size() && !slots_[index].have) {
    slots_[index].last_problem = r;
  }
}

void RecordAssembler::see_index(std::uint16_t index) {
  if (pass_end_ >= 0) {
    if (index == pass_end_) pass_end_seen_ = true;
  } else if (!slots_.empty() && index + 1u == slots_.size()) {
    pass_end_seen_ = true;
  }
}

void RecordAssembler::fail(std::string reason) {
  failed_ = true;
  reason_ = std::move(reason);
  pending_.clear();
}

void RecordAssembler::finish() {
  const std::string rec = "record " + std::to_string(record_id_) + ": ";
  decode_record_header(slots_[0].payload, header_);
  std::size_t total = 0;
  const std::size_t first_len = slots_.size() > 1 ? slots_[1].payload.size() : 0;
  for (std::size_t i = 1; i < slots_.size(); ++i) {
    const std::size_t len = slots_[i].payload.size();
    if (i + 1 < slots_.size() ? len != first_len : len > first_len)
      return fail(rec + "block " + std::to_string(i) + " holds " + std::to_string(len) +
                  " bytes of samples, block 1 holds " + std::to_string(first_len));
    total += len;
  }
  if (total != 8 * std::size_t{header_.n_samples})
    return fail(rec + "the sample blocks hold " + std::to_string(total) + " bytes, the header says " +
                std::to_string(header_.n_samples) + " samples (" +
                std::to_string(8 * std::size_t{header_.n_samples}) + " bytes)");
  x_m_.clear();
  y_m_.clear();
  x_m_.reserve(header_.n_samples);
  y_m_.reserve(header_.n_samples);
  for (std::size_t i = 1; i < slots_.size(); ++i) {
    const auto& p = slots_[i].payload;
    for (std::size_t k = 0; k + 8 <= p.size(); k += 8) {
      x_m_.push_back(get_f32(&p[k]));
      y_m_.push_back(get_f32(&p[k + 4]));
    }
  }
  complete_ = true;
  pending_.clear();
}

std::vector<std::uint16_t> RecordAssembler::missing() const {
  std::vector<std::uint16_t> out;
  for (std::size_t i = 0; i < slots_.size(); ++i)
    if (!slots_[i].have) out.push_back(static_cast<std::uint16_t>(i));
  return out;
}

std::vector<std::pair<std::uint16_t, std::uint16_t>> RecordAssembler::missing_runs() const {
  std::vector<std::pair<std::uint16_t, std::uint16_t>> runs;
  if (slots_.empty()) return {{0, 0xFFFF}};
  for (std::size_t i = 0; i < slots_.size(); ++i) {
    if (slots_[i].have) continue;
    if (!runs.empty() && runs.back().first + runs.back().second == i) ++runs.back().second;
    else runs.emplace_back(static_cast<std::uint16_t>(i), 1);
  }
  return runs;
}

std::string RecordAssembler::missing_reason(std::size_t index) const {
  const BlockResult p = index < slots_.size() ? slots_[index].last_problem : BlockResult::Accepted;
  if (p != BlockResult::Accepted) return std::string(to_string(p));
  std::string s = "not received";
  if (!link_error_.empty()) s += "; last link error: " + link_error_;
  return s;
}

bool RecordAssembler::next_request(double now_s, std::uint16_t& first, std::uint16_t& count) {
  if (!collecting()) return false;
  if (pending_.empty()) {
    const bool quiet = now_s - last_activity_s_ >= cfg_.gap_s;
    if (!pass_end_seen_ && !quiet) return false;
    const auto runs = missing_runs();
    if (runs.empty()) return false;  // complete() already holds then; kept for safety
    if (requests_ >= cfg_.retries) {
      const std::string rec = "record " + std::to_string(record_id_) + ": ";
      const std::string after = " after " + plural(requests_, "request");
      if (slots_.empty()) {
        fail(rec + "no block received" + after + " (" + missing_reason(0) + ")");
        return false;
      }
      const std::size_t n_missing = missing().size();
      std::string why = rec + "block " + std::to_string(runs[0].first) + " of " +
                        std::to_string(slots_.size()) + " missing" + after + " (" +
                        missing_reason(runs[0].first) + ")";
      if (n_missing > 1) why += "; " + plural(static_cast<long>(n_missing), "block") + " missing in all";
      fail(why);
      return false;
    }
    ++requests_;
    pending_ = runs;
    const auto& last = runs.back();
    pass_end_ = slots_.empty() ? -1 : static_cast<long>(last.first) + last.second - 1;
    pass_end_seen_ = false;
    last_activity_s_ = now_s;
    std::reverse(pending_.begin(), pending_.end());  // hand out from the back
  }
  first = pending_.back().first;
  count = pending_.back().second;
  pending_.pop_back();
  return true;
}

}  // namespace gyro::bus
