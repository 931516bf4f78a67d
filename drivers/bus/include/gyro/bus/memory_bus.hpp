// An in-process bus for deterministic tests: every node sees every other node's frames
// (as on CAN), in send order, with no clocks and no sockets.  Not a production transport;
// it lets a test step the runner's cycle() against an in-process device with a fake clock.
#pragma once

#include <algorithm>
#include <memory>
#include <vector>

#include <boost/circular_buffer.hpp>

#include "gyro/bus/transport.hpp"

namespace gyro::bus {

class MemoryBus {
 public:
  class Node final : public Transport {
   public:
    Node(MemoryBus& bus, std::size_t index) : bus_(bus), index_(index) {}
    TransportStats stats() const override { return stats_; }
    std::string describe() const override { return "memory node " + std::to_string(index_); }
    std::string last_error() const override { return {}; }
    std::size_t pending() const { return queue_.size(); }

   protected:
    IoStatus do_send(const CanFrame& f) override {
      if (!f.valid()) return IoStatus::InvalidFrame;
      ++stats_.frames_sent;
      for (auto& n : bus_.nodes_)
        if (n.get() != this) n->enqueue(f);
      return IoStatus::Ok;
    }
    IoStatus do_receive(CanFrame& out, std::chrono::nanoseconds, std::int64_t* rx_time_ns) override {
      if (queue_.empty()) return IoStatus::Timeout;  // nothing can arrive while we wait
      out = queue_.front();
      queue_.pop_front();
      ++stats_.frames_received;
      if (rx_time_ns) *rx_time_ns = 0;
      return IoStatus::Ok;
    }

   private:
    friend class MemoryBus;
    // A ring that doubles when full and never shrinks: a test loop in steady state does
    // not allocate (tests/test_rt_alloc.cpp counts the runner's allocations through it).
    void enqueue(const CanFrame& f) {
      if (queue_.full()) queue_.set_capacity(std::max<std::size_t>(16, 2 * queue_.capacity()));
      queue_.push_back(f);
    }
    MemoryBus& bus_;
    std::size_t index_;
    boost::circular_buffer<CanFrame> queue_{64};
    TransportStats stats_;
  };

  explicit MemoryBus(std::size_t n) {
    for (std::size_t i = 0; i < n; ++i) nodes_.push_back(std::make_unique<Node>(*this, i));
  }
  Node& node(std::size_t i) { return *nodes_.at(i); }

 private:
  std::vector<std::unique_ptr<Node>> nodes_;
};

}  // namespace gyro::bus
