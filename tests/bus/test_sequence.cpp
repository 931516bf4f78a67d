// Sequence tracking: wrap-around, loss, reorder, duplicates (drivers/bus/src/sequence.cpp).
#include <gtest/gtest.h>

#include <random>

#include "gyro/bus/sequence.hpp"

using namespace gyro::bus;

TEST(DriversSequence, InOrderAcrossWraparound) {
  SequenceTracker t(8);
  EXPECT_EQ(t.update(253), SeqEvent::First);
  for (std::uint32_t s : {254u, 255u, 0u, 1u, 2u}) EXPECT_EQ(t.update(s), SeqEvent::InOrder) << s;
  EXPECT_EQ(t.stats().lost, 0u);
  EXPECT_EQ(t.stats().in_order, 5u);
  EXPECT_EQ(t.expected(), 3u);

  SequenceTracker w(16);
  w.update(65535);
  EXPECT_EQ(w.update(0), SeqEvent::InOrder);
  EXPECT_EQ(w.update(65536 + 1), SeqEvent::InOrder);  // high bits ignored
}

TEST(DriversSequence, LostThenReorderedThenDuplicate) {
  SequenceTracker t(8);
  t.update(1);
  t.update(2);
  EXPECT_EQ(t.update(5), SeqEvent::Gap);
  EXPECT_EQ(t.last_gap(), 2u);
  EXPECT_EQ(t.stats().lost, 2u);
  EXPECT_EQ(t.update(3), SeqEvent::Reordered);  // late, fills a gap
  EXPECT_EQ(t.stats().lost, 1u);
  EXPECT_EQ(t.stats().reordered, 1u);
  EXPECT_EQ(t.update(3), SeqEvent::Duplicate);
  EXPECT_EQ(t.update(5), SeqEvent::Duplicate);
  EXPECT_EQ(t.update(2), SeqEvent::Duplicate);
  EXPECT_EQ(t.update(6), SeqEvent::InOrder);
  EXPECT_EQ(t.stats().duplicates, 3u);
  EXPECT_EQ(t.stats().lost, 1u);  // 4 never came
  EXPECT_EQ(t.stats().received, 8u);
}

TEST(DriversSequence, GapAcrossWraparoundAndTooOld) {
  SequenceTracker t(8);
  t.update(250);
  EXPECT_EQ(t.update(3), SeqEvent::Gap);  // 251..255, 0..2 missing
  EXPECT_EQ(t.stats().lost, 8u);
  EXPECT_EQ(t.update(255), SeqEvent::Reordered);
  EXPECT_EQ(t.stats().lost, 7u);
  // beyond the window: too old, loss stays counted
  SequenceTracker u(16);
  u.update(1000);
  EXPECT_EQ(u.update(1100), SeqEvent::Gap);
  EXPECT_EQ(u.stats().lost, 99u);
  EXPECT_EQ(u.update(1010), SeqEvent::TooOld);
  EXPECT_EQ(u.update(1090), SeqEvent::Reordered);
  EXPECT_EQ(u.stats().lost, 98u);
  // numbers from before the first one are not "reordered"
  SequenceTracker v(16);
  v.update(500);
  EXPECT_EQ(v.update(499), SeqEvent::TooOld);
  EXPECT_EQ(v.stats().lost, 0u);
  // half the range back on an 8-bit counter counts as behind, not a 128-frame gap
  SequenceTracker x(8);
  x.update(0);
  EXPECT_EQ(x.update(128), SeqEvent::TooOld);
  EXPECT_EQ(x.update(127), SeqEvent::Gap);
  EXPECT_EQ(x.stats().lost, 126u);
  x.reset();
  EXPECT_FALSE(x.started());
  EXPECT_EQ(x.stats().received, 0u);
}

TEST(DriversSequence, LongRandomisedRunAddsUp) {
  // a sender emitting 0..N-1 on a 16-bit counter through a channel that drops, duplicates
  // and swaps neighbours: every counter matches the channel's own bookkeeping.
  std::mt19937 rng(7);
  SequenceTracker t(16);
  std::uint64_t dropped = 0, duplicated = 0, swapped = 0, delivered = 0;
  std::vector<std::uint32_t> out;
  const std::uint32_t N = 200000;
  for (std::uint32_t s = 0; s < N; ++s) {
    const unsigned r = rng() % 1000;
    if (r < 5 && s > 0 && s + 1 < N) { ++dropped; continue; }
    out.push_back(s & 0xFFFF);
    if (r >= 5 && r < 8) { out.push_back(s & 0xFFFF); ++duplicated; }
  }
  for (std::size_t i = 1; i + 2 < out.size(); i += 2)
    if (rng() % 1000 < 4 && out[i] != out[i + 1] && out[i + 1] != out[i + 2] &&
        out[i - 1] != out[i]) {
      std::swap(out[i], out[i + 1]);
      ++swapped;
    }
  for (auto s : out) { t.update(s); ++delivered; }
  EXPECT_EQ(t.stats().received, delivered);
  EXPECT_EQ(t.stats().lost, dropped);
  EXPECT_EQ(t.stats().duplicates, duplicated);
  EXPECT_EQ(t.stats().reordered, swapped);
  EXPECT_EQ(t.stats().too_old, 0u);
}
