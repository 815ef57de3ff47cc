// Reading the golden files (tools/goldens/make_goldens.py, fiberhand tables):
// whole files as bytes, and little-endian fields in order.
#pragma once

#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

namespace fh::test {

inline std::vector<uint8_t> read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

#ifdef FH_GOLDEN_DIR
// A file under firmware/tests/golden, e.g. "shape.bin" or "tables/ring.fhtt".
inline std::vector<uint8_t> read_golden(const std::string& name) {
  return read_file(std::string(FH_GOLDEN_DIR) + "/" + name);
}
#endif

// The next field at p (the goldens are little-endian, as x86 and Cortex-M).
template <typename T>
T get(const uint8_t*& p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  p += sizeof v;
  return v;
}

}  // namespace fh::test
