// A tunnel table as the host writes it (host/fiberhand/registration/README.md,
// "Table layout", version 1): parsed in place, no copies, every field checked.
#pragma once

#include <cstddef>
#include <cstdint>

#include "numerics/fixed.hpp"

namespace fh {

constexpr int kTableHeaderBytes = 96;
constexpr int kMaxTemplatePoints = 2048;  // L bound: 92 + 16 L bytes <= 32 KiB
constexpr int kDigits = 5;

enum class TableStatus : uint8_t {
  kOk,
  kTruncated,    // shorter than header + CRC
  kBadMagic,     // not "FHTT"
  kBadVersion,   // layout version other than 1
  kTooFewPoints, // L < 3
  kTooManyPoints,  // L > kMaxTemplatePoints
  kBadLength,    // size != 92 + 16 L
  kBadCrc,
  kBadDigit,     // digit index > 4
  kBadFlags,     // unknown flag bits
  kBadRange,     // search lo > hi
};

const char* to_string(TableStatus s);

struct TunnelTableView {
  uint8_t digit = 0;
  uint8_t multiplier = 0;
  uint16_t n_points = 0;  // L
  uint16_t search_lo = 0;
  uint16_t search_hi = 0;
  uint16_t flags = 0;  // bit 0: alignment applied, bit 1: left glove
  const uint8_t* glove_sha256 = nullptr;  // 32 bytes
  Unit alignment_r[9] = {};
  Pos alignment_t[3] = {};
  const uint8_t* data = nullptr;

  Pos point(int i, int axis) const;       // template point i (0..L-1), axis 0..2
  int32_t curvature_raw(int i) const;     // entry i (point i+1), LSB 2^-30 /mm
};

[[nodiscard]] TableStatus parse_tunnel_table(const uint8_t* bytes, size_t size,
                                             TunnelTableView* out);

}  // namespace fh
