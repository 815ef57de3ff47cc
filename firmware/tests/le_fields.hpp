// Little-endian fields in order, with no heap and no files, so the x86 tests,
// the fuzzers and the board's on-target runner (platform/mps2/test_main.cpp)
// read the goldens the same way.
#pragma once

#include <cstdint>
#include <cstring>

namespace fh::test {

// The next field at p (the goldens are little-endian, as x86 and Cortex-M).
template <typename T>
T get(const uint8_t*& p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  p += sizeof v;
  return v;
}

}  // namespace fh::test
