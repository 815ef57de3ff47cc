// A provisioned device identity for tests, with no heap and no files, so the
// x86 tests, the fuzzers and the board's on-target runner
// (platform/mps2/test_main.cpp) build their devices the same way.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>

#include "device/device.hpp"

namespace fh::test {

// Deterministic "entropy": a linear congruential counter, one byte per step.
inline void counter_random(uint8_t* out, size_t n) {
  static uint32_t state = 0x9E3779B9U;
  for (size_t i = 0; i < n; ++i) {
    state = state * 1664525U + 1013904223U;
    out[i] = static_cast<uint8_t>(state >> 24);
  }
}

// A clock the tests move by hand: milliseconds since "boot".
inline uint64_t& test_uptime() {
  static uint64_t ms = 0;
  return ms;
}
inline uint64_t test_uptime_ms() { return test_uptime(); }

// The glove of the checked-in goldens (FH-L1-0042, right hand), firmware "test".
inline DeviceIdentity golden_glove_identity(const char* hardware, const char* build,
                                            const uint8_t* secret, RandomFn random) {
  DeviceIdentity id{hardware, "test", build, {}, false, secret, random, test_uptime_ms};
  const char glove[] = "FH-L1-0042";
  std::memcpy(id.glove_id, glove, sizeof glove - 1);
  return id;
}

}  // namespace fh::test
