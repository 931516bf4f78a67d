#include "gyro/bus/isotp.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace gyro::bus {

namespace {

constexpr std::uint8_t kPciSingle = 0x0, kPciFirst = 0x1, kPciConsecutive = 0x2, kPciFlow = 0x3;
constexpr std::uint8_t kFcCts = 0, kFcWait = 1, kFcOverflow = 2;
constexpr std::size_t kFf12Max = 4095;  // longest length in the 12-bit FF form
// Times compare with this slack, so a frame due at t is due when poll() is called at a
// t that float rounding put a hair earlier.
constexpr double kTimeSlack_s = 1e-9;

std::uint32_t id_mask(bool extended) { return extended ? kCanEffMask : kCanSffMask; }

// A frame on `id` with `used` bytes of `data` already written, padded to a valid length.
CanFrame make_frame(const IsoTpConfig& cfg, std::size_t used) {
  CanFrame f;
  f.id = cfg.tx_id;
  f.extended = cfg.extended;
  f.fd = cfg.fd;
  f.brs = cfg.fd && cfg.brs;
  const std::size_t len = cfg.fd ? fd_round_up_length(std::max<std::size_t>(used, 8)) : 8;
  f.len = static_cast<std::uint8_t>(len);
  for (std::size_t i = 0; i < kCanFdMaxLen; ++i) f.data[i] = cfg.padding;
  return f;
}

bool for_us(const IsoTpConfig& cfg, const CanFrame& f) {
  return !f.error && !f.rtr && f.id == cfg.rx_id && f.extended == cfg.extended && f.len > 0;
}

}  // namespace

void validate(const IsoTpConfig& c) {
  auto bad = [](const std::string& what) { throw std::invalid_argument("isotp: " + what); };
  if (c.tx_id > id_mask(c.extended)) bad("tx_id does not fit the identifier width");
  if (c.rx_id > id_mask(c.extended)) bad("rx_id does not fit the identifier width");
  if (c.tx_id == c.rx_id) bad("tx_id and rx_id must differ");
  if (c.fd ? (c.frame_len < 8 || !is_valid_fd_length(c.frame_len)) : c.frame_len != 8)
    bad("frame_len must be 8, 12, 16, 20, 24, 32, 48 or 64 (8 for classic CAN)");
  if (!(c.st_min_s >= 0.0 && c.st_min_s <= 0.127)) bad("st_min_s must be in 0 .. 0.127 s");
  if (!(c.n_bs_timeout_s > 0.0 && std::isfinite(c.n_bs_timeout_s)))
    bad("n_bs_timeout_s must be > 0");
  if (!(c.n_cr_timeout_s > 0.0 && std::isfinite(c.n_cr_timeout_s)))
    bad("n_cr_timeout_s must be > 0");
  if (c.max_message < 1 || c.max_message > 0xFFFFFFFFu)
    bad("max_message must be in 1 .. 4294967295");
}

std::uint8_t encode_st_min(double s) {
  if (!(s > 0.0)) return 0;
  if (s <= 900e-6 + kTimeSlack_s) {
    const double n = std::ceil(s / 100e-6 - 1e-6);
    return static_cast<std::uint8_t>(0xF0 + std::clamp(n, 1.0, 9.0));
  }
  const double ms = std::ceil(s * 1e3 - 1e-6);
  return static_cast<std::uint8_t>(std::clamp(ms, 1.0, 127.0));
}

double decode_st_min(std::uint8_t code) {
  if (code <= 0x7F) return code * 1e-3;
  if (code >= 0xF1 && code <= 0xF9) return (code - 0xF0) * 100e-6;
  return 0.127;
}

std::size_t single_frame_capacity(const IsoTpConfig& cfg) {
  return cfg.frame_len > 8 ? cfg.frame_len - 2u : 7u;
}

std::string_view to_string(IsoTpTxStatus s) {
  switch (s) {
    case IsoTpTxStatus::Idle: return "idle";
    case IsoTpTxStatus::InProgress: return "in progress";
    case IsoTpTxStatus::Done: return "done";
    case IsoTpTxStatus::Busy: return "busy: a message is in progress";
    case IsoTpTxStatus::EmptyMessage: return "empty message";
    case IsoTpTxStatus::TooLong: return "message longer than max_message";
    case IsoTpTxStatus::FcTimeout: return "timeout waiting for flow control (N_Bs)";
    case IsoTpTxStatus::Overflow: return "overflow from the receiver (FC OVFLW)";
    case IsoTpTxStatus::TooManyWaits: return "too many WAIT flow controls";
    case IsoTpTxStatus::BadFlowControl: return "flow control with a reserved flow status";
    case IsoTpTxStatus::Aborted: return "aborted";
  }
  return "unknown";
}

std::string_view to_string(IsoTpRxError e) {
  switch (e) {
    case IsoTpRxError::None: return "none";
    case IsoTpRxError::WrongSequence: return "wrong sequence number";
    case IsoTpRxError::Timeout: return "timeout waiting for a consecutive frame (N_Cr)";
    case IsoTpRxError::Unexpected: return "unexpected consecutive frame";
    case IsoTpRxError::TooLong: return "message longer than max_message";
    case IsoTpRxError::BadPci: return "bad PCI";
    case IsoTpRxError::BadLength: return "bad frame length";
    case IsoTpRxError::Interrupted: return "message interrupted by a new one";
    case IsoTpRxError::QueueFull: return "receive queue full";
  }
  return "unknown";
}

// --- sender ------------------------------------------------------------------------------

IsoTpSender::IsoTpSender(const IsoTpConfig& cfg) : cfg_(cfg) {
  validate(cfg_);
  buf_.resize(cfg_.max_message);
}

IsoTpTxStatus IsoTpSender::start(std::span<const std::uint8_t> message) {
  if (busy()) return IsoTpTxStatus::Busy;
  if (message.empty()) return IsoTpTxStatus::EmptyMessage;
  if (message.size() > buf_.size()) return IsoTpTxStatus::TooLong;
  std::copy(message.begin(), message.end(), buf_.begin());
  len_ = message.size();
  offset_ = 0;
  waits_ = 0;
  phase_ = len_ <= single_frame_capacity(cfg_) ? Phase::Single : Phase::First;
  status_ = IsoTpTxStatus::InProgress;
  return status_;
}

void IsoTpSender::fail(IsoTpTxStatus s) {
  phase_ = Phase::Idle;
  status_ = s;
  ++counters_.messages_failed;
}

void IsoTpSender::abort() {
  if (busy()) fail(IsoTpTxStatus::Aborted);
}

void IsoTpSender::frame_not_sent() {
  if (status_ == IsoTpTxStatus::Done) {
    --counters_.messages_sent;  // it was counted when its last frame was yielded
    fail(IsoTpTxStatus::Aborted);
  } else {
    abort();
  }
}

double IsoTpSender::next_due_s() const {
  switch (phase_) {
    case Phase::Single:
    case Phase::First: return -std::numeric_limits<double>::infinity();
    case Phase::Consecutive: return next_due_s_;
    default: return std::numeric_limits<double>::infinity();
  }
}

bool IsoTpSender::on_frame(const CanFrame& f, double now_s) {
  if (!for_us(cfg_, f) || (f.data[0] >> 4) != kPciFlow) return false;
  if (phase_ != Phase::WaitFc || f.len < 3) {
    ++counters_.fc_unexpected;
    return true;
  }
  ++counters_.fc_received;
  switch (f.data[0] & 0x0F) {
    case kFcCts:
      block_size_ = f.data[1];
      st_min_s_ = decode_st_min(f.data[2]);
      cf_in_block_ = 0;
      waits_ = 0;
      phase_ = Phase::Consecutive;
      next_due_s_ = now_s;  // the first CF of a block goes at once
      break;
    case kFcWait:
      ++counters_.fc_wait;
      if (++waits_ > cfg_.max_wait_frames) fail(IsoTpTxStatus::TooManyWaits);
      else wait_since_s_ = now_s;
      break;
    case kFcOverflow: fail(IsoTpTxStatus::Overflow); break;
    default: fail(IsoTpTxStatus::BadFlowControl); break;
  }
  return true;
}

void IsoTpSender::make_first(CanFrame& out) {
  out = make_frame(cfg_, cfg_.frame_len);
  std::size_t pci;
  if (len_ <= kFf12Max) {
    out.data[0] = static_cast<std::uint8_t>((kPciFirst << 4) | (len_ >> 8));
    out.data[1] = static_cast<std::uint8_t>(len_ & 0xFF);
    pci = 2;
  } else {
    out.data[0] = kPciFirst << 4;
    out.data[1] = 0;
    for (int i = 0; i < 4; ++i) out.data[2 + i] = static_cast<std::uint8_t>(len_ >> (24 - 8 * i));
    pci = 6;
  }
  const std::size_t n = cfg_.frame_len - pci;  // len_ > SF capacity, so the FF is full
  std::copy_n(buf_.begin(), n, out.data.begin() + static_cast<std::ptrdiff_t>(pci));
  offset_ = n;
  sn_ = 1;
}

void IsoTpSender::make_consecutive(CanFrame& out, double now_s) {
  const std::size_t n = std::min<std::size_t>(cfg_.frame_len - 1u, len_ - offset_);
  out = make_frame(cfg_, n + 1);
  out.data[0] = static_cast<std::uint8_t>((kPciConsecutive << 4) | sn_);
  std::copy_n(buf_.begin() + static_cast<std::ptrdiff_t>(offset_), n, out.data.begin() + 1);
  offset_ += n;
  sn_ = (sn_ + 1) & 0x0F;
  next_due_s_ = now_s + st_min_s_;
}

bool IsoTpSender::poll(double now_s, CanFrame& out) {
  switch (phase_) {
    case Phase::Idle: return false;
    case Phase::Single: {
      const bool escape = cfg_.frame_len > 8 && len_ > 7;
      const std::size_t pci = escape ? 2 : 1;
      out = make_frame(cfg_, pci + len_);
      out.data[0] = escape ? 0 : static_cast<std::uint8_t>(len_);
      if (escape) out.data[1] = static_cast<std::uint8_t>(len_);
      std::copy_n(buf_.begin(), len_, out.data.begin() + static_cast<std::ptrdiff_t>(pci));
      phase_ = Phase::Idle;
      status_ = IsoTpTxStatus::Done;
      ++counters_.messages_sent;
      break;
    }
    case Phase::First:
      make_first(out);
      phase_ = Phase::WaitFc;
      wait_since_s_ = now_s;
      break;
    case Phase::WaitFc:
      if (now_s - wait_since_s_ >= cfg_.n_bs_timeout_s) fail(IsoTpTxStatus::FcTimeout);
      return false;
    case Phase::Consecutive:
      if (now_s + kTimeSlack_s < next_due_s_) return false;
      make_consecutive(out, now_s);
      if (offset_ == len_) {
        phase_ = Phase::Idle;
        status_ = IsoTpTxStatus::Done;
        ++counters_.messages_sent;
      } else if (block_size_ != 0 && ++cf_in_block_ == block_size_) {
        phase_ = Phase::WaitFc;
        wait_since_s_ = now_s;
      }
      break;
  }
  ++counters_.frames_sent;
  return true;
}

// --- receiver ----------------------------------------------------------------------------

IsoTpReceiver::IsoTpReceiver(const IsoTpConfig& cfg, std::size_t queue_messages) : cfg_(cfg) {
  validate(cfg_);
  if (queue_messages < 1) throw std::invalid_argument("isotp: queue_messages must be >= 1");
  st_min_code_ = encode_st_min(cfg_.st_min_s);
  slots_.assign(queue_messages, std::vector<std::uint8_t>(cfg_.max_message));
  slot_len_.assign(queue_messages, 0);
}

void IsoTpReceiver::error(IsoTpRxError e) {
  ++counters_.errors[static_cast<std::size_t>(e)];
  last_error_ = e;
}

void IsoTpReceiver::abort_reception(IsoTpRxError e) {
  receiving_ = false;
  discarding_ = true;
  error(e);
}

void IsoTpReceiver::queue_fc(std::uint8_t flow_status) {
  if (fc_queued_ == fc_.size()) return;  // only one FC is ever due at a time
  CanFrame f = make_frame(cfg_, 3);
  f.data[0] = static_cast<std::uint8_t>((kPciFlow << 4) | flow_status);
  f.data[1] = flow_status == kFcCts ? cfg_.block_size : 0;
  f.data[2] = flow_status == kFcCts ? st_min_code_ : 0;
  fc_[(fc_head_ + fc_queued_) % fc_.size()] = f;
  ++fc_queued_;
  ++counters_.fc_sent;
}

bool IsoTpReceiver::pop_tx(CanFrame& out) {
  if (fc_queued_ == 0) return false;
  out = fc_[fc_head_];
  fc_head_ = (fc_head_ + 1) % fc_.size();
  --fc_queued_;
  return true;
}

void IsoTpReceiver::finish_message() {
  receiving_ = false;
  slot_len_[(head_ + queued_) % slots_.size()] = len_;
  ++queued_;
  ++counters_.messages_received;
}

bool IsoTpReceiver::on_frame(const CanFrame& f, double now_s) {
  if (!for_us(cfg_, f)) return false;
  const std::uint8_t type = f.data[0] >> 4;
  if (type == kPciFlow) return false;
  ++counters_.frames_taken;
  poll(now_s);
  switch (type) {
    case kPciSingle: on_single(f); break;
    case kPciFirst: on_first(f, now_s); break;
    case kPciConsecutive: on_consecutive(f, now_s); break;
    default: error(IsoTpRxError::BadPci); break;  // reserved: ignored, as ISO says
  }
  return true;
}

void IsoTpReceiver::poll(double now_s) {
  if (receiving_ && now_s - last_frame_s_ > cfg_.n_cr_timeout_s + kTimeSlack_s)
    abort_reception(IsoTpRxError::Timeout);
}

void IsoTpReceiver::on_single(const CanFrame& f) {
  // CAN_DL <= 8: the length is in the PCI's low nibble.  CAN_DL > 8: only the escape
  // (low nibble 0, length in byte 1) is valid, as the kernel reads it.
  std::size_t len = f.data[0] & 0x0F, pci = 1;
  if (f.len > 8) {
    if (len != 0) return error(IsoTpRxError::BadPci);
    len = f.data[1];
    pci = 2;
  }
  if (len == 0 || len + pci > f.len) return error(IsoTpRxError::BadPci);
  if (receiving_) abort_reception(IsoTpRxError::Interrupted);
  if (len > cfg_.max_message) return error(IsoTpRxError::TooLong);
  if (queued_ == slots_.size()) return error(IsoTpRxError::QueueFull);
  std::copy_n(f.data.begin() + static_cast<std::ptrdiff_t>(pci), len, write_slot().begin());
  len_ = len;
  discarding_ = false;
  finish_message();
}

void IsoTpReceiver::on_first(const CanFrame& f, double now_s) {
  // The FF sets RX_DL: 8 or a CAN FD length above 8.
  if (f.len < 8 || (f.len > 8 && !f.fd)) return error(IsoTpRxError::BadPci);
  std::size_t len = (std::size_t{f.data[0] & 0x0Fu} << 8) | f.data[1], pci = 2;
  if (len == 0) {
    len = (std::size_t{f.data[2]} << 24) | (std::size_t{f.data[3]} << 16) |
          (std::size_t{f.data[4]} << 8) | f.data[5];
    pci = 6;
    if (len <= kFf12Max) return error(IsoTpRxError::BadPci);  // the escape is for > 4095
  }
  // A message that fits a single frame of this length must not come as FF.
  const std::size_t sf_cap = f.len > 8 ? f.len - 2u : 7u;
  if (len <= sf_cap) return error(IsoTpRxError::BadPci);
  if (receiving_) abort_reception(IsoTpRxError::Interrupted);
  if (len > cfg_.max_message) {
    error(IsoTpRxError::TooLong);
    return queue_fc(kFcOverflow);
  }
  if (queued_ == slots_.size()) {
    error(IsoTpRxError::QueueFull);
    return queue_fc(kFcOverflow);
  }
  const std::size_t n = f.len - pci;
  std::copy_n(f.data.begin() + static_cast<std::ptrdiff_t>(pci), n, write_slot().begin());
  len_ = len;
  got_ = n;
  rx_dl_ = f.len;
  sn_ = 1;
  cf_in_block_ = 0;
  receiving_ = true;
  discarding_ = false;
  last_frame_s_ = now_s;
  queue_fc(kFcCts);
}

void IsoTpReceiver::on_consecutive(const CanFrame& f, double now_s) {
  if (!receiving_) {
    // The rest of a message that broke is no news; a CF out of nowhere is.
    if (discarding_) ++counters_.cf_discarded;
    else error(IsoTpRxError::Unexpected);
    return;
  }
  if ((f.data[0] & 0x0F) != sn_) return abort_reception(IsoTpRxError::WrongSequence);
  const std::size_t left = len_ - got_;
  const std::size_t room = rx_dl_ - 1u;
  // Every CF but the last fills RX_DL; the last carries at least the bytes left.
  if (left > room ? f.len != rx_dl_ : f.len < left + 1)
    return abort_reception(IsoTpRxError::BadLength);
  const std::size_t n = std::min(left, room);
  std::copy_n(f.data.begin() + 1, n, write_slot().begin() + static_cast<std::ptrdiff_t>(got_));
  got_ += n;
  sn_ = (sn_ + 1) & 0x0F;
  last_frame_s_ = now_s;
  if (got_ == len_) return finish_message();
  if (cfg_.block_size != 0 && ++cf_in_block_ == cfg_.block_size) {
    cf_in_block_ = 0;
    queue_fc(kFcCts);
  }
}

bool IsoTpReceiver::pop_message(std::vector<std::uint8_t>& out) {
  if (queued_ == 0) return false;
  const auto& s = slots_[head_];
  out.assign(s.begin(), s.begin() + static_cast<std::ptrdiff_t>(slot_len_[head_]));
  head_ = (head_ + 1) % slots_.size();
  --queued_;
  return true;
}

std::size_t IsoTpReceiver::pop_message_into(std::span<std::uint8_t> out) {
  if (queued_ == 0) return 0;
  const std::size_t len = slot_len_[head_];
  std::copy_n(slots_[head_].begin(), std::min(len, out.size()), out.begin());
  head_ = (head_ + 1) % slots_.size();
  --queued_;
  return len;
}

}  // namespace gyro::bus
