// ISO 15765-2 (ISO-TP) over CAN FD frames, in user space: one sender and one receiver
// with normal addressing (each side sends everything on its tx_id, data and flow
// control alike, and listens on its rx_id).  Used where the kernel's CAN_ISOTP socket is
// not there: the UDP bus and the memory bus (docs/frontend.md §6).
//
// The frames, as the Linux kernel's can-isotp makes them (so either side can talk to it):
//   SF  single frame   CAN_DL <= 8: byte 0 = 0x0L, L = 1..7
//                      CAN_DL  > 8: byte 0 = 0x00, byte 1 = L (the escape), L = 8..62
//   FF  first frame    byte 0 = 0x1H, byte 1 = low 8 bits of a 12-bit length (<= 4095);
//                      above 4095: bytes 0..1 = 0x10 0x00, bytes 2..5 = 32-bit length
//   CF  consecutive    byte 0 = 0x2N, N = sequence number 1, 2, .. 15, 0, 1 ..
//   FC  flow control   byte 0 = 0x3S (S: 0 CTS, 1 WAIT, 2 OVFLW), byte 1 = block size,
//                      byte 2 = STmin (0x00..0x7F ms, 0xF1..0xF9 = 100..900 us)
// Lengths are big-endian, as ISO says.  FF and all CFs but the last fill frame_len; the
// last CF, SFs and FCs are padded with `padding` to the next valid CAN FD length (at
// least 8).
//
// Pure: every call takes the time now_s (seconds, any monotonic origin) and none does
// I/O.  Real-time safe after construction: the buffers are sized there (max_message),
// so start(), on_frame(), poll(), pop_tx() and pop_message_into() never allocate, never
// throw and take no lock.  Constructors throw std::invalid_argument on a bad config.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

#include "gyro/bus/can_frame.hpp"

namespace gyro::bus {

struct IsoTpConfig {
  std::uint32_t tx_id = 0;         // this side's frames (data and flow control)
  std::uint32_t rx_id = 0;         // the peer's frames
  bool extended = false;           // 29-bit identifiers
  std::uint8_t frame_len = 64;     // TX_DL: 8 or a CAN FD length 12..64
  std::uint8_t padding = 0xCC;     // padding byte (0xCC limits bit stuffing)
  std::uint8_t block_size = 0;     // receiver: BS in its FC (0: no further FC)
  double st_min_s = 600e-6;        // receiver: STmin in its FC (rounded up to the code)
  double n_bs_timeout_s = 1.0;     // sender: longest wait for an FC
  double n_cr_timeout_s = 0.1;     // receiver: longest wait for the next CF
  std::size_t max_message = 65535; // longest message either side handles
  bool fd = true;                  // CAN FD frames (false: classic, frame_len 8)
  bool brs = true;                 // FD: bit rate switch
  std::uint8_t max_wait_frames = 10;  // sender: WAIT FCs in a row before it gives up (N_WFTmax)
};

// Throws std::invalid_argument naming the field when `cfg` is unusable.
void validate(const IsoTpConfig& cfg);

// STmin as the FC's byte: rounded up to the next code (0 for <= 0; 127 ms at most), and
// back (reserved codes read as 127 ms, as ISO 15765-2 says).
std::uint8_t encode_st_min(double st_min_s);
double decode_st_min(std::uint8_t code);

// Largest payload of a single frame for this frame length (7 classic, frame_len - 2 FD).
std::size_t single_frame_capacity(const IsoTpConfig& cfg);

// ---------------------------------------------------------------------------------------
enum class IsoTpTxStatus : std::uint8_t {
  Idle,            // nothing sent yet
  InProgress,      // start() accepted the message; frames are going out
  Done,            // the last frame of the message went out
  Busy,            // start() refused: a message is in progress
  EmptyMessage,    // start() refused: 0 bytes
  TooLong,         // start() refused: longer than max_message
  FcTimeout,       // no flow control within n_bs_timeout_s (N_Bs)
  Overflow,        // the receiver answered OVFLW: its buffer is too small
  TooManyWaits,    // more than max_wait_frames WAIT flow controls in a row
  BadFlowControl,  // a flow control with a reserved flow status
  Aborted,         // abort() (e.g. the transport failed)
};
std::string_view to_string(IsoTpTxStatus s);
// A failed message (FcTimeout .. Aborted).
constexpr bool is_failure(IsoTpTxStatus s) { return s >= IsoTpTxStatus::FcTimeout; }

struct IsoTpTxCounters {
  std::uint64_t messages_sent = 0;    // messages whose last frame went out
  std::uint64_t messages_failed = 0;  // FcTimeout .. Aborted
  std::uint64_t frames_sent = 0;      // frames yielded by poll()
  std::uint64_t fc_received = 0;      // flow controls taken
  std::uint64_t fc_wait = 0;          // of which WAIT
  std::uint64_t fc_unexpected = 0;    // flow controls while not waiting for one (ignored)
};

class IsoTpSender {
 public:
  explicit IsoTpSender(const IsoTpConfig& cfg);

  // Takes a copy of the message; InProgress when accepted, else the refusal.
  IsoTpTxStatus start(std::span<const std::uint8_t> message);
  // Offers a received frame.  True when it is a flow control on rx_id (taken, or counted
  // as unexpected); false for any other frame, which is left to others.
  bool on_frame(const CanFrame& f, double now_s);
  // The next frame due at now_s, if any: the SF or FF at once, CFs after a CTS spaced by
  // the FC's STmin (from the time poll() yielded the previous one), BS at a time.  Also
  // runs the N_Bs timeout.  The caller sends `out` right away.
  bool poll(double now_s, CanFrame& out);
  // Stops the message in progress (status Aborted); no effect when idle.
  void abort();
  // The frame poll() yielded last could not be sent: the message fails (Aborted), even
  // when that frame was its last one.
  void frame_not_sent();

  bool busy() const { return phase_ != Phase::Idle; }
  bool done() const { return status_ == IsoTpTxStatus::Done; }
  IsoTpTxStatus status() const { return status_; }
  // The earliest time poll() yields a frame; +inf while waiting for a flow control or idle.
  double next_due_s() const;
  double st_min_s() const { return st_min_s_; }  // from the last CTS
  const IsoTpTxCounters& counters() const { return counters_; }
  const IsoTpConfig& config() const { return cfg_; }

 private:
  enum class Phase : std::uint8_t { Idle, Single, First, WaitFc, Consecutive };
  void fail(IsoTpTxStatus s);
  void make_first(CanFrame& out);
  void make_consecutive(CanFrame& out, double now_s);

  IsoTpConfig cfg_;
  std::vector<std::uint8_t> buf_;  // max_message bytes, allocated once
  std::size_t len_ = 0;
  std::size_t offset_ = 0;         // bytes already sent
  Phase phase_ = Phase::Idle;
  IsoTpTxStatus status_ = IsoTpTxStatus::Idle;
  std::uint8_t sn_ = 0;
  std::uint8_t block_size_ = 0;    // from the last CTS
  unsigned cf_in_block_ = 0;
  unsigned waits_ = 0;
  double st_min_s_ = 0.0;
  double wait_since_s_ = 0.0;
  double next_due_s_ = 0.0;
  IsoTpTxCounters counters_;
};

// ---------------------------------------------------------------------------------------
// Why a frame was refused or a message broke; count() by reason.
enum class IsoTpRxError : std::uint8_t {
  None,
  WrongSequence,  // a CF with the wrong sequence number: a CF lost, reordered or repeated
  Timeout,        // no CF within n_cr_timeout_s (N_Cr)
  Unexpected,     // a CF while no message is in progress (and none just broke)
  TooLong,        // an FF longer than max_message (answered with OVFLW)
  BadPci,         // a reserved frame type, or a length field that breaks the rules
  BadLength,      // a CF shorter than the FF's frame length, or than the bytes left
  Interrupted,    // a new SF or FF arrived while a message was in progress
  QueueFull,      // a message arrived while every slot held a message not yet popped
};
inline constexpr std::size_t kIsoTpRxErrorCount = 9;
std::string_view to_string(IsoTpRxError e);

struct IsoTpRxCounters {
  std::uint64_t messages_received = 0;  // complete messages
  std::uint64_t frames_taken = 0;       // SF/FF/CF frames on rx_id
  std::uint64_t fc_sent = 0;            // flow controls queued for pop_tx()
  std::uint64_t cf_discarded = 0;       // CFs of a message that already broke (not errors)
  std::array<std::uint64_t, kIsoTpRxErrorCount> errors{};  // by IsoTpRxError
};

class IsoTpReceiver {
 public:
  // `queue_messages`: complete messages it holds until popped (each max_message bytes).
  explicit IsoTpReceiver(const IsoTpConfig& cfg, std::size_t queue_messages = 4);

  // Offers a received frame.  True when it is an SF, FF or CF on rx_id (taken, or
  // refused and counted); false for flow controls and other IDs, left to others.
  bool on_frame(const CanFrame& f, double now_s);
  // Runs the N_Cr timeout when no frame comes.
  void poll(double now_s);
  // The next flow control to send (on tx_id), if any.
  bool pop_tx(CanFrame& out);
  // The oldest complete message.  The vector form may allocate (not for the real-time
  // path); the span form copies into the caller's buffer and returns the length (0:
  // none waiting; a buffer too small takes the first out.size() bytes, and returns the
  // full length so the caller can tell).
  bool pop_message(std::vector<std::uint8_t>& out);
  std::size_t pop_message_into(std::span<std::uint8_t> out);

  bool receiving() const { return receiving_; }
  std::size_t messages_waiting() const { return queued_; }
  std::uint64_t count(IsoTpRxError e) const { return counters_.errors[static_cast<std::size_t>(e)]; }
  IsoTpRxError last_error() const { return last_error_; }
  const IsoTpRxCounters& counters() const { return counters_; }
  const IsoTpConfig& config() const { return cfg_; }

 private:
  void error(IsoTpRxError e);
  void abort_reception(IsoTpRxError e);
  void on_single(const CanFrame& f);
  void on_first(const CanFrame& f, double now_s);
  void on_consecutive(const CanFrame& f, double now_s);
  void queue_fc(std::uint8_t flow_status);
  std::vector<std::uint8_t>& write_slot() { return slots_[(head_ + queued_) % slots_.size()]; }
  void finish_message();

  IsoTpConfig cfg_;
  std::uint8_t st_min_code_;
  std::vector<std::vector<std::uint8_t>> slots_;  // ring of complete messages
  std::vector<std::size_t> slot_len_;
  std::size_t head_ = 0, queued_ = 0;
  std::array<CanFrame, 4> fc_{};                  // ring of flow controls to send
  std::size_t fc_head_ = 0, fc_queued_ = 0;
  bool receiving_ = false;
  bool discarding_ = false;        // a message broke: its remaining CFs are expected
  std::size_t len_ = 0, got_ = 0;  // message length, bytes received
  std::uint8_t rx_dl_ = 0;         // the FF's CAN_DL: every CF but the last has it
  std::uint8_t sn_ = 0;            // expected sequence number
  unsigned cf_in_block_ = 0;
  double last_frame_s_ = 0.0;
  IsoTpRxError last_error_ = IsoTpRxError::None;
  IsoTpRxCounters counters_;
};

}  // namespace gyro::bus
