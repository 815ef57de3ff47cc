// CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320): the CRC zlib.crc32
// computes, used by the tunnel tables and the calibration store.
#pragma once

#include <cstddef>
#include <cstdint>

namespace fh {

// Largest buffer crc32 walks (every loop is bounded by a constant).
constexpr size_t kCrcMaxBytes = size_t{1} << 20;

// CRC of data[0, n); n above kCrcMaxBytes covers only the first kCrcMaxBytes.
uint32_t crc32(const uint8_t* data, size_t n);

// The CRC continued over more bytes, as zlib.crc32(data, crc): crc32 of a
// whole is crc32_update over its parts starting from 0.
uint32_t crc32_update(uint32_t crc, const uint8_t* data, size_t n);

}  // namespace fh
