// What the fuzz targets share: an invariant check that libFuzzer reports as a
// crash (it prints the condition and aborts, and libFuzzer keeps the input),
// and little-endian reads for the oracles.
#pragma once

#include <cstdint>
#include <cstdio>
#include <cstdlib>

#define FH_FUZZ_CHECK(cond)                                                          \
  do {                                                                               \
    if (!(cond)) {                                                                   \
      std::fprintf(stderr, "%s:%d: invariant failed: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                                  \
    }                                                                                \
  } while (0)

namespace fh::fuzz {

inline uint16_t le16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }

inline uint32_t le32(const uint8_t* p) {
  return static_cast<uint32_t>(le16(p)) | (static_cast<uint32_t>(le16(p + 2)) << 16);
}

}  // namespace fh::fuzz
