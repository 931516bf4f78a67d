// The sanitized build (tests/sanitize, -DGYRO_SANITIZE=ON) must actually catch what it is
// there for: a heap overflow, a use after free and a signed overflow each end the process
// with the sanitizer's report (halt_on_error / -fno-sanitize-recover).  Without this, a
// build that silently lost its -fsanitize flags would pass every other test.  In the
// normal build these tests are skipped.
#include <gtest/gtest.h>

#include <climits>
#include <cstdlib>
#include <vector>

namespace {
volatile int g_sink;  // keeps the optimiser from deleting the bad accesses

[[maybe_unused]] void heap_overflow() {
  std::vector<int> v(8);
  int* p = v.data();
  volatile int i = 8;
  g_sink = p[i];
}
[[maybe_unused]] void use_after_free() {
  int* p = new int[4];
  delete[] p;
  volatile int i = 1;
  g_sink = p[i];
}
[[maybe_unused]] void signed_overflow() {
  volatile int a = INT_MAX;
  g_sink = a + 1;
}
}  // namespace

#if defined(GYRO_SANITIZE)
TEST(SanitizerCanary, HeapOverflowIsReported) { EXPECT_DEATH(heap_overflow(), "heap-buffer-overflow"); }
TEST(SanitizerCanary, UseAfterFreeIsReported) { EXPECT_DEATH(use_after_free(), "heap-use-after-free"); }
TEST(SanitizerCanary, SignedOverflowIsReported) { EXPECT_DEATH(signed_overflow(), "signed integer overflow"); }
#else
TEST(SanitizerCanary, OnlyInTheSanitizedBuild) { GTEST_SKIP() << "normal build: see tests/sanitize"; }
#endif
