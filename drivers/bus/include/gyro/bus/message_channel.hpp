// Whole messages over CAN (ISO 15765-2), whatever carries the frames: one interface,
// MessageChannel, and two implementations:
//   - FrameIsoTpChannel: the user-space IsoTpSender + IsoTpReceiver over a Transport
//     (the UDP bus, the memory bus; also SocketCAN's CAN_RAW, though there the kernel's
//     own ISO-TP is the one to use);
//   - KernelIsoTpChannel (gyro/bus/isotp_socket.hpp): the kernel's CAN_ISOTP socket.
// Calls never throw (constructors and open() aside); errors come back as a status, are
// counted in stats() and described by last_error().
#pragma once

#include <chrono>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "gyro/bus/isotp.hpp"
#include "gyro/bus/transport.hpp"

namespace gyro::bus {

enum class MsgStatus : std::uint8_t {
  Ok,
  Timeout,  // receive: no complete message (in time)
  Busy,     // send: the previous message is still going out
  TooLong,  // send: longer than max_message (or the kernel's limit); receive: truncated
  Error,    // see last_error()
};
std::string_view to_string(MsgStatus s);

struct MessageChannelStats {
  std::uint64_t messages_sent = 0;      // fully sent (user space) / handed to the kernel
  std::uint64_t messages_received = 0;
  std::uint64_t frames_sent = 0;        // user space only: CAN frames handed to the transport
  std::uint64_t frames_received = 0;    // user space only: ISO-TP frames taken
  std::uint64_t frames_ignored = 0;     // user space only: other frames read and dropped
  std::uint64_t send_errors = 0;        // every failed message or transport send
  std::uint64_t tx_fc_timeouts = 0;     //   no flow control in time (N_Bs)
  std::uint64_t tx_overflows = 0;       //   the receiver answered OVFLW
  std::uint64_t receive_errors = 0;     // every broken incoming message or socket error
  std::uint64_t rx_wrong_sequence = 0;  //   a CF lost, reordered or repeated
  std::uint64_t rx_timeouts = 0;        //   no CF in time (N_Cr)
  std::uint64_t rx_unexpected = 0;      //   a CF with no message in progress
  std::uint64_t rx_too_long = 0;        //   longer than max_message
  std::uint64_t rx_bad_pci = 0;         //   a malformed frame
};

class MessageChannel {
 public:
  virtual ~MessageChannel() = default;
  // Queues one message.  Busy while the previous one is still going out.
  virtual MsgStatus send_message(std::span<const std::uint8_t> bytes) = 0;
  // One complete message into `out`.  The kernel channel waits up to `timeout`; the
  // user-space one owns no clock and never waits (its poll() completes messages).
  virtual MsgStatus receive_message(std::vector<std::uint8_t>& out,
                                    std::chrono::nanoseconds timeout) = 0;
  // The time-driven work at now_s (monotonic seconds): user space reads frames, answers
  // with flow control, paces frames and runs the timeouts; the kernel channel collects
  // pending socket errors.
  virtual void poll(double now_s) = 0;
  // A message is still going out.
  virtual bool sending() const = 0;
  virtual MessageChannelStats stats() const = 0;
  virtual std::string last_error() const = 0;  // empty when none
  virtual std::string describe() const = 0;
};

// The user-space channel.  With read_transport (the default) poll() reads every frame
// waiting on the transport and drops those that are not ISO-TP frames on rx_id; a caller
// that shares the transport with other frames passes false and hands the ISO-TP frames
// in with on_frame().  Real-time safe after construction except receive_message(), whose
// vector may grow (use receive_message_into() on the real-time path).
class FrameIsoTpChannel final : public MessageChannel {
 public:
  // Throws std::invalid_argument on a bad config (validate(IsoTpConfig)).
  FrameIsoTpChannel(Transport& transport, const IsoTpConfig& cfg, bool read_transport = true,
                    std::size_t queue_messages = 4);

  MsgStatus send_message(std::span<const std::uint8_t> bytes) override;
  MsgStatus receive_message(std::vector<std::uint8_t>& out, std::chrono::nanoseconds timeout) override;
  // The span form: the length (0: none waiting); see IsoTpReceiver::pop_message_into().
  std::size_t receive_message_into(std::span<std::uint8_t> out);
  void poll(double now_s) override;
  // One received frame; true when it was an ISO-TP frame on rx_id.
  bool on_frame(const CanFrame& f, double now_s);
  bool sending() const override { return sender_.busy(); }
  MessageChannelStats stats() const override;
  std::string last_error() const override;
  std::string describe() const override;

  const IsoTpSender& sender() const { return sender_; }
  const IsoTpReceiver& receiver() const { return receiver_; }

 private:
  enum class ErrorSource : std::uint8_t { None, Sender, Receiver, Transport };
  void send_frame(const CanFrame& f, bool from_sender);
  void note_errors();
  std::uint64_t receiver_errors() const;

  Transport& transport_;
  IsoTpSender sender_;
  IsoTpReceiver receiver_;
  bool read_transport_;
  MessageChannelStats st_;           // the transport's part; the rest comes from the ISO-TP counters
  std::uint64_t tx_failed_seen_ = 0;  // sender failures already noted
  std::uint64_t rx_errors_seen_ = 0;  // receiver errors already noted
  ErrorSource last_source_ = ErrorSource::None;
  IsoTpTxStatus last_tx_failure_ = IsoTpTxStatus::Idle;
};

}  // namespace gyro::bus
