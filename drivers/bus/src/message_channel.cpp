#include "gyro/bus/message_channel.hpp"

#include <cstdio>

namespace gyro::bus {

namespace {

// Bounds on one poll(): a transport that never runs dry cannot hold the caller.
constexpr int kMaxReadsPerPoll = 256;
constexpr int kMaxSendsPerPoll = 64;

std::string hex_id(std::uint32_t id) {
  char b[16];
  std::snprintf(b, sizeof b, "0x%03X", id);
  return b;
}

}  // namespace

std::string_view to_string(MsgStatus s) {
  switch (s) {
    case MsgStatus::Ok: return "ok";
    case MsgStatus::Timeout: return "timeout";
    case MsgStatus::Busy: return "busy";
    case MsgStatus::TooLong: return "too long";
    case MsgStatus::Error: return "error";
  }
  return "unknown";
}

FrameIsoTpChannel::FrameIsoTpChannel(Transport& transport, const IsoTpConfig& cfg,
                                     bool read_transport, std::size_t queue_messages)
    : transport_(transport),
      sender_(cfg),
      receiver_(cfg, queue_messages),
      read_transport_(read_transport) {}

MsgStatus FrameIsoTpChannel::send_message(std::span<const std::uint8_t> bytes) {
  const IsoTpTxStatus s = sender_.start(bytes);
  switch (s) {
    case IsoTpTxStatus::InProgress: return MsgStatus::Ok;
    case IsoTpTxStatus::Busy: return MsgStatus::Busy;
    case IsoTpTxStatus::TooLong: return MsgStatus::TooLong;
    default:
      last_source_ = ErrorSource::Sender;
      last_tx_failure_ = s;
      return MsgStatus::Error;
  }
}

MsgStatus FrameIsoTpChannel::receive_message(std::vector<std::uint8_t>& out,
                                             std::chrono::nanoseconds) {
  return receiver_.pop_message(out) ? MsgStatus::Ok : MsgStatus::Timeout;
}

std::size_t FrameIsoTpChannel::receive_message_into(std::span<std::uint8_t> out) {
  return receiver_.pop_message_into(out);
}

bool FrameIsoTpChannel::on_frame(const CanFrame& f, double now_s) {
  return sender_.on_frame(f, now_s) || receiver_.on_frame(f, now_s);
}

void FrameIsoTpChannel::send_frame(const CanFrame& f, bool from_sender) {
  const IoStatus s = transport_.send(f);
  if (s == IoStatus::Ok) {
    ++st_.frames_sent;
    return;
  }
  ++st_.send_errors;
  last_source_ = ErrorSource::Transport;
  // A data frame that did not go out breaks the message: stop it rather than send a
  // gap the receiver would only see as a wrong sequence number.
  // The transport's error is the one to report, so the abort is not counted again.
  if (from_sender) {
    sender_.frame_not_sent();
    tx_failed_seen_ = sender_.counters().messages_failed;
  }
}

void FrameIsoTpChannel::poll(double now_s) {
  if (read_transport_) {
    CanFrame f;
    for (int i = 0; i < kMaxReadsPerPoll; ++i) {
      const IoStatus s = transport_.receive(f, std::chrono::nanoseconds{0});
      if (s == IoStatus::Timeout) break;
      if (s != IoStatus::Ok) {
        ++st_.receive_errors;
        last_source_ = ErrorSource::Transport;
        break;
      }
      if (!on_frame(f, now_s)) ++st_.frames_ignored;
    }
  }
  receiver_.poll(now_s);
  CanFrame out;
  while (receiver_.pop_tx(out)) send_frame(out, false);
  for (int i = 0; i < kMaxSendsPerPoll && sender_.poll(now_s, out); ++i) send_frame(out, true);
  note_errors();
}

std::uint64_t FrameIsoTpChannel::receiver_errors() const {
  std::uint64_t n = 0;
  for (std::uint64_t e : receiver_.counters().errors) n += e;
  return n;
}

void FrameIsoTpChannel::note_errors() {
  const IsoTpTxCounters& tc = sender_.counters();
  if (tc.messages_failed != tx_failed_seen_) {
    tx_failed_seen_ = tc.messages_failed;
    last_source_ = ErrorSource::Sender;
    last_tx_failure_ = sender_.status();
    ++st_.send_errors;
    if (last_tx_failure_ == IsoTpTxStatus::FcTimeout) ++st_.tx_fc_timeouts;
    if (last_tx_failure_ == IsoTpTxStatus::Overflow) ++st_.tx_overflows;
  }
  const std::uint64_t rx = receiver_errors();
  if (rx != rx_errors_seen_) {
    rx_errors_seen_ = rx;
    last_source_ = ErrorSource::Receiver;
  }
}

MessageChannelStats FrameIsoTpChannel::stats() const {
  MessageChannelStats s = st_;
  const IsoTpRxCounters& rc = receiver_.counters();
  const IsoTpTxCounters& tc = sender_.counters();
  s.messages_sent = tc.messages_sent;
  s.messages_received = rc.messages_received;
  s.frames_received = rc.frames_taken + tc.fc_received + tc.fc_unexpected;
  s.receive_errors += receiver_errors();
  s.rx_wrong_sequence = receiver_.count(IsoTpRxError::WrongSequence);
  s.rx_timeouts = receiver_.count(IsoTpRxError::Timeout);
  s.rx_unexpected = receiver_.count(IsoTpRxError::Unexpected);
  s.rx_too_long = receiver_.count(IsoTpRxError::TooLong);
  s.rx_bad_pci = receiver_.count(IsoTpRxError::BadPci) + receiver_.count(IsoTpRxError::BadLength);
  return s;
}

std::string FrameIsoTpChannel::last_error() const {
  switch (last_source_) {
    case ErrorSource::None: return {};
    case ErrorSource::Sender: return "isotp send: " + std::string(to_string(last_tx_failure_));
    case ErrorSource::Receiver:
      return "isotp receive: " + std::string(to_string(receiver_.last_error()));
    case ErrorSource::Transport: return "transport: " + transport_.last_error();
  }
  return {};
}

std::string FrameIsoTpChannel::describe() const {
  const IsoTpConfig& c = sender_.config();
  return "isotp (user space) tx " + hex_id(c.tx_id) + " rx " + hex_id(c.rx_id) + " " +
         (c.fd ? "CAN FD" : "classic") + " frames of " + std::to_string(c.frame_len) +
         " bytes over " + transport_.describe();
}

}  // namespace gyro::bus
