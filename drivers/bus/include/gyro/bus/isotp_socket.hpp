// The kernel's ISO 15765-2: a CAN_ISOTP socket (socket(PF_CAN, SOCK_DGRAM, CAN_ISOTP),
// the can-isotp module) bound to (interface, tx_id, rx_id), as a MessageChannel.
//
// - Link layer (CAN_ISOTP_LL_OPTS): CAN FD frames (mtu CANFD_MTU), tx_dl = frame_len,
//   tx_flags CANFD_BRS; classic frames when cfg.fd is off.
// - CAN_ISOTP_OPTS: padding on transmit with cfg.padding; no extra frame gap beyond the
//   peer's STmin (frame_txtime = CAN_ISOTP_FRAME_TXTIME_ZERO).
// - Its flow control (CAN_ISOTP_RECV_FC): BS = cfg.block_size, STmin =
//   encode_st_min(cfg.st_min_s), no WAIT frames.
// - The kernel runs the protocol and its timers (N_Bs and N_Cr are the kernel's, 1 s);
//   cfg.n_bs_timeout_s and n_cr_timeout_s are not used here.
// - Non-blocking: send_message() hands the message to the kernel and returns (Busy while
//   the previous one is still going out); receive_message() waits up to its timeout.
// - The kernel reports a broken transfer as a socket error, on the next call or through
//   SO_ERROR (poll() reads it): EILSEQ a wrong sequence number, ETIMEDOUT no CF in time,
//   ECOMM no flow control in time, EMSGSIZE an OVFLW from the receiver, EBADMSG a
//   malformed frame.  They are counted in stats() by name and last_error() says which.
//
// open() never throws; it returns nullptr and a message naming the cause, e.g.
//   "isotp: this kernel has no CAN_ISOTP sockets: Protocol not supported (load the
//    can-isotp module: modprobe can-isotp)".
// No allocation after open() except receive_message()'s vector.  Not thread-safe.
#pragma once

#include <memory>
#include <string>

#include "gyro/bus/isotp.hpp"
#include "gyro/bus/message_channel.hpp"

namespace gyro::bus {

class KernelIsoTpChannel final : public MessageChannel {
 public:
  static std::unique_ptr<KernelIsoTpChannel> open(const std::string& interface,
                                                  const IsoTpConfig& cfg, std::string& error);
  ~KernelIsoTpChannel() override;

  // TooLong for more than cfg.max_message bytes or the kernel's limit (EMSGSIZE).
  MsgStatus send_message(std::span<const std::uint8_t> bytes) override;
  // TooLong when the message was longer than cfg.max_message (its first bytes are lost).
  MsgStatus receive_message(std::vector<std::uint8_t>& out, std::chrono::nanoseconds timeout) override;
  void poll(double now_s) override;
  // From poll(2): the kernel clears POLLOUT while a message is going out.
  bool sending() const override;
  MessageChannelStats stats() const override;
  std::string last_error() const override;
  std::string describe() const override;

  const std::string& interface() const;
  int native_handle() const;  // for an external poll/epoll loop

 private:
  struct Impl;
  explicit KernelIsoTpChannel(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace gyro::bus
