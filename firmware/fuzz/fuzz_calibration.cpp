// libFuzzer target: the calibration record parser (device/calibration.hpp).
// On any bytes it returns a status without reading outside them (the input is
// an exactly sized heap copy, so ASan sees one byte too far); when it says kOk
// the result is checked against an oracle that does not use it: nanopb's
// plain decode of the same record (tables skipped) for schema, glove id,
// placement, hand and handedness, and for each of the five tables its own
// bytes (magic, zlib's crc32 over the layout's size, digit, flags, search
// range), inside the record and apart from each other; every point and
// curvature entry is read once, and another glove's id is refused.
//
// The first input byte picks the mode: bit 0, every "FHTT" table in the rest
// first gets its CRC recomputed (zlib), so mutations inside a table reach the
// checks behind its CRC; bit 1, a record that ends like one with its digest
// (0x7A 0x20 and 32 bytes) gets that digest recomputed (mbedtls, after the
// CRCs), so mutations reach the decoder behind the digest; bit 2, the parse
// is DigestRule::kOptional (the store's record at boot) instead of a write's
// kRequired. On kOk the integrity is checked too: kVerified only when the
// record ends with the SHA-256 of the bytes before its last 34 and the
// decoder's field 15 holds it; kOptional's kNoDigest only without field 15.
#include <zlib.h>

#include <mbedtls/sha256.h>
#include <pb_decode.h>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <vector>

#include "device/calibration.hpp"
#include "fiberhand/v1/device.pb.h"
#include "fuzz/check.hpp"

namespace {

using fh::fuzz::le16;
using fh::fuzz::le32;

// The glove of the checked-in goldens (tests/golden/calibration.bin).
constexpr uint8_t kGlove[fh::kGloveIdBytes] = {'F', 'H', '-', 'L', '1', '-', '0', '0', '4', '2'};

// Tunnel table layout v1 (host/fiberhand/registration/README.md): 96-byte
// header, 12 bytes per point, 4 per curvature entry (points 1..L-2), CRC.
size_t table_size(size_t points) { return 92 + 16 * points; }

void fix_table_crcs(std::vector<uint8_t>* rec) {
  std::vector<uint8_t>& r = *rec;
  for (size_t at = 0; at + 10 <= r.size(); ++at) {
    if (std::memcmp(&r[at], "FHTT", 4) != 0) continue;
    const size_t size = table_size(le16(&r[at + 8]));
    if (size > r.size() - at) continue;
    const uint32_t crc = static_cast<uint32_t>(::crc32(0L, &r[at], static_cast<uInt>(size - 4)));
    for (size_t b = 0; b < 4; ++b) r[at + size - 4 + b] = static_cast<uint8_t>(crc >> (8 * b));
  }
}

void reseal(std::vector<uint8_t>* rec) {
  std::vector<uint8_t>& r = *rec;
  const size_t n = r.size();
  if (n < fh::kRecordTrailerBytes || r[n - 34] != 0x7A || r[n - 33] != 0x20) return;
  unsigned char digest[32];
  mbedtls_sha256_context ctx;
  mbedtls_sha256_init(&ctx);
  mbedtls_sha256_starts_ret(&ctx, 0);
  mbedtls_sha256_update_ret(&ctx, r.data(), n - 34);
  mbedtls_sha256_finish_ret(&ctx, digest);
  mbedtls_sha256_free(&ctx);
  std::memcpy(&r[n - 32], digest, sizeof digest);
}

void check_integrity(const fh::Calibration& c, const fiberhand_v1_CalibrationRecord& msg,
                     const uint8_t* rec, size_t n, fh::DigestRule rule) {
  if (c.integrity == fh::RecordIntegrity::kVerified) {
    FH_FUZZ_CHECK(n >= 34 && rec[n - 34] == 0x7A && rec[n - 33] == 0x20);
    unsigned char digest[32];
    mbedtls_sha256_context ctx;
    mbedtls_sha256_init(&ctx);
    mbedtls_sha256_starts_ret(&ctx, 0);
    mbedtls_sha256_update_ret(&ctx, rec, n - 34);
    mbedtls_sha256_finish_ret(&ctx, digest);
    mbedtls_sha256_free(&ctx);
    FH_FUZZ_CHECK(std::memcmp(digest, rec + n - 32, 32) == 0);
    FH_FUZZ_CHECK(msg.record_sha256.size == 32 && std::memcmp(msg.record_sha256.bytes, digest, 32) == 0);
  } else {
    FH_FUZZ_CHECK(c.integrity == fh::RecordIntegrity::kNoDigest);
    FH_FUZZ_CHECK(rule == fh::DigestRule::kOptional && msg.record_sha256.size == 0);
  }
}

void check_table(const fh::TunnelTableView& t, int digit, const uint8_t* rec, size_t n) {
  FH_FUZZ_CHECK(t.digit == digit);
  FH_FUZZ_CHECK(t.n_points >= 3 && t.n_points <= fh::kMaxTemplatePoints);
  const size_t size = table_size(t.n_points);
  FH_FUZZ_CHECK(t.data >= rec && size <= n && t.data <= rec + (n - size));
  FH_FUZZ_CHECK(std::memcmp(t.data, "FHTT", 4) == 0 && le16(t.data + 4) == 1);
  FH_FUZZ_CHECK(le16(t.data + 8) == t.n_points && t.data[6] == digit);
  FH_FUZZ_CHECK(::crc32(0L, t.data, static_cast<uInt>(size - 4)) == le32(t.data + size - 4));
  FH_FUZZ_CHECK((t.flags & ~0x3U) == 0 && t.search_lo <= t.search_hi);
  FH_FUZZ_CHECK(t.glove_sha256 == t.data + 16);
  // What registration reads: every point and curvature entry.
  int64_t sum = 0;
  for (int i = 0; i < t.n_points; ++i) {
    for (int axis = 0; axis < 3; ++axis) sum += t.point(i, axis).raw;
  }
  for (int i = 0; i + 2 < t.n_points; ++i) sum += t.curvature_raw(i);
  volatile int64_t sink = sum;
  (void)sink;
}

void check_ok(const fh::Calibration& c, const uint8_t* rec, size_t n, fh::DigestRule rule) {
  static fiberhand_v1_CalibrationRecord msg;
  msg = fiberhand_v1_CalibrationRecord{};  // callbacks unset: nanopb skips those fields
  pb_istream_t in = pb_istream_from_buffer(rec, n);
  FH_FUZZ_CHECK(pb_decode(&in, fiberhand_v1_CalibrationRecord_fields, &msg));
  FH_FUZZ_CHECK(msg.schema <= fh::kStoreSchema);
  FH_FUZZ_CHECK(msg.glove_id.size == fh::kGloveIdBytes);
  FH_FUZZ_CHECK(std::memcmp(msg.glove_id.bytes, kGlove, fh::kGloveIdBytes) == 0);
  // Placement (R row-major, then t) and hand shape, value for value in field order.
  static_assert(sizeof(fh::HubPlacementQ) == 12 * sizeof(int32_t), "12 values");
  static_assert(sizeof(fh::HandShapeQ) == 73 * sizeof(int32_t), "73 values");
  FH_FUZZ_CHECK(msg.placement_count == 12 && msg.hand_shape_count == 73);
  FH_FUZZ_CHECK(std::memcmp(&c.placement, msg.placement, sizeof c.placement) == 0);
  FH_FUZZ_CHECK(std::memcmp(&c.shape, msg.hand_shape, sizeof c.shape) == 0);
  for (const auto& digit : c.shape.bone) {
    for (const fh::Pos& b : digit) FH_FUZZ_CHECK(b.raw > 0);
  }
  FH_FUZZ_CHECK(c.hand_length_q16 == msg.hand_length_q16);
  FH_FUZZ_CHECK(c.hand_breadth_q16 == msg.hand_breadth_q16);
  FH_FUZZ_CHECK(c.left == (msg.handedness == fiberhand_v1_Handedness_HANDEDNESS_LEFT));
  check_integrity(c, msg, rec, n, rule);
  for (int d = 0; d < fh::kDigits; ++d) check_table(c.tables[d], d, rec, n);
  for (int a = 0; a < fh::kDigits; ++a) {
    for (int b = a + 1; b < fh::kDigits; ++b) {
      const fh::TunnelTableView& x = c.tables[a];
      const fh::TunnelTableView& y = c.tables[b];
      FH_FUZZ_CHECK(x.data + table_size(x.n_points) <= y.data ||
                    y.data + table_size(y.n_points) <= x.data);
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t n) {
  if (n == 0) return 0;
  std::vector<uint8_t> rec(data + 1, data + n);
  if ((data[0] & 1U) != 0) fix_table_crcs(&rec);
  if ((data[0] & 2U) != 0) reseal(&rec);
  const fh::DigestRule rule =
      (data[0] & 4U) != 0 ? fh::DigestRule::kOptional : fh::DigestRule::kRequired;
  static fh::Calibration cal;
  cal = fh::Calibration{};
  fh::TableStatus ts = fh::TableStatus::kOk;
  const fh::CalibrationStatus s =
      fh::parse_calibration(rec.data(), rec.size(), kGlove, &cal, &ts, rule);
  FH_FUZZ_CHECK((s == fh::CalibrationStatus::kBadTable) == (ts != fh::TableStatus::kOk));
  if (s != fh::CalibrationStatus::kOk) return 0;
  check_ok(cal, rec.data(), rec.size(), rule);
  uint8_t other[fh::kGloveIdBytes];
  std::memcpy(other, kGlove, sizeof other);
  other[fh::kGloveIdBytes - 1] ^= 0x01;
  static fh::Calibration again;
  FH_FUZZ_CHECK(fh::parse_calibration(rec.data(), rec.size(), other, &again, &ts, rule) ==
                fh::CalibrationStatus::kForeignGlove);
  return 0;
}
