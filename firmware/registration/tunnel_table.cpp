#include "registration/tunnel_table.hpp"

#include "common/crc32.hpp"

namespace fh {
namespace {

uint16_t u16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }

uint32_t u32(const uint8_t* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) |
         (static_cast<uint32_t>(p[2]) << 16) | (static_cast<uint32_t>(p[3]) << 24);
}

// Two's-complement reinterpretation without implementation-defined casts.
int32_t i32(const uint8_t* p) {
  const uint32_t u = u32(p);
  return u <= 0x7FFFFFFFU ? static_cast<int32_t>(u)
                          : -static_cast<int32_t>(~u) - 1;
}

constexpr size_t table_bytes(size_t n) { return 92 + 16 * n; }

}  // namespace

const char* to_string(TableStatus s) {
  switch (s) {
    case TableStatus::kOk: return "ok";
    case TableStatus::kTruncated: return "tunnel table truncated";
    case TableStatus::kBadMagic: return "not a tunnel table (magic)";
    case TableStatus::kBadVersion: return "unsupported tunnel table layout version";
    case TableStatus::kTooFewPoints: return "tunnel table L below 3";
    case TableStatus::kTooManyPoints: return "tunnel table L above the firmware's bound";
    case TableStatus::kBadLength: return "tunnel table size does not match L";
    case TableStatus::kBadCrc: return "tunnel table CRC mismatch";
    case TableStatus::kBadDigit: return "tunnel table digit index out of range";
    case TableStatus::kBadFlags: return "tunnel table has unknown flags";
    case TableStatus::kBadRange: return "tunnel table search range is empty";
  }
  return "unknown";
}

Pos TunnelTableView::point(int i, int axis) const {
  return Pos{i32(data + kTableHeaderBytes + 12 * i + 4 * axis)};
}

int32_t TunnelTableView::curvature_raw(int i) const {
  return i32(data + kTableHeaderBytes + 12 * n_points + 4 * i);
}

TableStatus parse_tunnel_table(const uint8_t* b, size_t size, TunnelTableView* out) {
  // Checks in the host reader's order (tables.py from_bytes).
  if (size < kTableHeaderBytes + 4) return TableStatus::kTruncated;
  if (b[0] != 'F' || b[1] != 'H' || b[2] != 'T' || b[3] != 'T') return TableStatus::kBadMagic;
  if (u16(b + 4) != 1) return TableStatus::kBadVersion;
  const uint16_t n = u16(b + 8);
  if (n < 3) return TableStatus::kTooFewPoints;
  if (n > kMaxTemplatePoints) return TableStatus::kTooManyPoints;
  if (size != table_bytes(n)) return TableStatus::kBadLength;
  if (crc32(b, size - 4) != u32(b + size - 4)) return TableStatus::kBadCrc;
  if (b[6] >= kDigits) return TableStatus::kBadDigit;
  const uint16_t flags = u16(b + 14);
  if ((flags & ~0x3U) != 0) return TableStatus::kBadFlags;
  if (u16(b + 10) > u16(b + 12)) return TableStatus::kBadRange;
  TunnelTableView v;
  v.digit = b[6];
  v.multiplier = b[7];
  v.n_points = n;
  v.search_lo = u16(b + 10);
  v.search_hi = u16(b + 12);
  v.flags = flags;
  v.glove_sha256 = b + 16;
  for (int k = 0; k < 9; ++k) v.alignment_r[k] = Unit{i32(b + 48 + 4 * k)};
  for (int k = 0; k < 3; ++k) v.alignment_t[k] = Pos{i32(b + 84 + 4 * k)};
  v.data = b;
  *out = v;
  return TableStatus::kOk;
}

}  // namespace fh
