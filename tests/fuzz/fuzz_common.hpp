// Shared helpers of the libFuzzer targets (tests/fuzz).  A target returns normally for
// every input whose reaction is the defined one (a status, a counted error, the one
// exception type its API documents); anything else (a crash, a sanitizer report, another
// exception type, a broken invariant) aborts, and libFuzzer saves the input.
#pragma once

#include <cstdio>
#include <cstdlib>

#define FUZZ_CHECK(cond)                                                                 \
  do {                                                                                   \
    if (!(cond)) {                                                                       \
      std::fprintf(stderr, "%s:%d: invariant failed: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                                      \
    }                                                                                    \
  } while (0)
