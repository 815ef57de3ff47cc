// The calibration record as the host builds it (golden/calibration.bin from
// fiberhand.device.calibration) parsed in place by the firmware, and every
// kind of bad record refused with its reason.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "device/calibration.hpp"
#include "tests/golden_io.hpp"
#include "tests/no_heap.hpp"
#include "tests/sealed_record.hpp"

namespace {

using fh::CalibrationStatus;
using fh::test::get;
using fh::test::read_golden;

constexpr uint8_t kGlove[fh::kGloveIdBytes] = {'F', 'H', '-', 'L', '1', '-', '0', '0', '4', '2'};
constexpr const char* kTableFiles[fh::kDigits] = {"thumb", "index", "middle", "ring", "pinky"};

std::vector<uint8_t> record_bytes() {
  const std::vector<uint8_t> blob = read_golden("calibration.bin");
  const uint8_t* p = blob.data() + 4;
  EXPECT_EQ(get<uint16_t>(p), 1);
  EXPECT_EQ(get<uint16_t>(p), 1);
  const uint32_t n = get<uint32_t>(p);
  return std::vector<uint8_t>(p, p + n);
}

TEST(Calibration, TheHostsRecordParsesInPlace) {
  const std::vector<uint8_t> rec = fh::test::sealed(record_bytes());
  static fh::Calibration cal;
  fh::TableStatus ts = fh::TableStatus::kOk;
  const unsigned long before = fh::test::g_allocations;
  ASSERT_EQ(fh::parse_calibration(rec.data(), rec.size(), kGlove, &cal, &ts), CalibrationStatus::kOk);
  EXPECT_EQ(fh::test::g_allocations, before);
  EXPECT_EQ(cal.integrity, fh::RecordIntegrity::kVerified);
  EXPECT_EQ(fh::record_trailer(rec.data(), rec.size()), fh::RecordIntegrity::kVerified);
  // The tables are the built-in glove's, byte for byte, pointing into the record.
  for (int d = 0; d < fh::kDigits; ++d) {
    const std::vector<uint8_t> want = read_golden(std::string("tables/") + kTableFiles[d] + ".fhtt");
    fh::TunnelTableView w;
    ASSERT_EQ(fh::parse_tunnel_table(want.data(), want.size(), &w), fh::TableStatus::kOk);
    EXPECT_EQ(cal.tables[d].digit, d);
    EXPECT_EQ(cal.tables[d].n_points, w.n_points);
    EXPECT_GE(cal.tables[d].data, rec.data());
    EXPECT_LT(cal.tables[d].data, rec.data() + rec.size());
    EXPECT_EQ(cal.tables[d].curvature_raw(10), w.curvature_raw(10));
  }
  // The hand and the placement are ik.bin's (the same session, the same rounding).
  const std::vector<uint8_t> ik = read_golden("ik.bin");
  const fh::test::IkGoldenFile file = fh::test::parse_ik_golden(ik);
  ASSERT_GT(file.records, 0);
  const fh::test::IkHeader& h = file.header;
  EXPECT_EQ(std::memcmp(&cal.shape, &h.shape, sizeof cal.shape), 0);
  EXPECT_EQ(std::memcmp(&cal.placement, &h.placement, sizeof cal.placement), 0);
  EXPECT_FALSE(cal.left);
  EXPECT_GT(cal.hand_length_q16, 150 * 65536);
  // The golden record predates the digest: a write refuses it, the store's
  // copy of it loads (kOptional), flagged.
  const std::vector<uint8_t> old = record_bytes();
  EXPECT_EQ(fh::parse_calibration(old.data(), old.size(), kGlove, &cal, &ts),
            CalibrationStatus::kNoDigest);
  ASSERT_EQ(fh::parse_calibration(old.data(), old.size(), kGlove, &cal, &ts,
                                  fh::DigestRule::kOptional),
            CalibrationStatus::kOk);
  EXPECT_EQ(cal.integrity, fh::RecordIntegrity::kNoDigest);
}

// How the digest's presence is decided: by the decoder, not by the last bytes alone.
TEST(Calibration, TheDigestIsTheRecordsLastFieldAsTheDecoderSeesIt) {
  const std::vector<uint8_t> body = record_bytes();
  static fh::Calibration cal;
  fh::TableStatus ts = fh::TableStatus::kOk;
  // Field 15 somewhere else than at the end: refused under either rule.
  std::vector<uint8_t> early = fh::test::sealed(body);
  early.push_back(0x38);  // hand length after the digest
  early.push_back(0x02);
  EXPECT_EQ(fh::parse_calibration(early.data(), early.size(), kGlove, &cal, &ts,
                                  fh::DigestRule::kOptional),
            CalibrationStatus::kDigestMismatch);
  // Bytes that end like a trailer inside another field (an old record whose
  // provenance string ends so): no digest, not a mismatch.
  std::vector<uint8_t> lookalike = body;
  const uint8_t head[] = {0x4A, 0x24, 0x2A, 0x22};  // alignment { station_id: 34 bytes }
  lookalike.insert(lookalike.end(), head, head + sizeof head);
  lookalike.push_back(fh::kRecordTrailerTag);
  lookalike.push_back(fh::kRecordTrailerLength);
  lookalike.insert(lookalike.end(), 32, 'x');
  EXPECT_EQ(fh::record_trailer(lookalike.data(), lookalike.size()), fh::RecordIntegrity::kMismatch);
  ASSERT_EQ(fh::parse_calibration(lookalike.data(), lookalike.size(), kGlove, &cal, &ts,
                                  fh::DigestRule::kOptional),
            CalibrationStatus::kOk);
  EXPECT_EQ(cal.integrity, fh::RecordIntegrity::kNoDigest);
  EXPECT_EQ(fh::parse_calibration(lookalike.data(), lookalike.size(), kGlove, &cal, &ts),
            CalibrationStatus::kDigestMismatch);
}

TEST(Calibration, BadRecordsAreRefusedWithTheirReason) {
  // The checks behind the digest, on the golden record (no digest, kOptional).
  constexpr fh::DigestRule kOld = fh::DigestRule::kOptional;
  const std::vector<uint8_t> rec = record_bytes();
  static fh::Calibration cal;
  fh::TableStatus ts = fh::TableStatus::kOk;
  const uint8_t other[fh::kGloveIdBytes] = {'F', 'H', '-', 'L', '1', '-', '0', '0', '0', '7'};
  EXPECT_EQ(fh::parse_calibration(rec.data(), rec.size(), other, &cal, &ts, kOld),
            CalibrationStatus::kForeignGlove);
  // A handedness no enum value names (39): refused, never loaded as the enum
  // (found by fuzz_calibration under UBSan).
  std::vector<uint8_t> odd = rec;
  odd.push_back(0x18);  // field 3, varint
  odd.push_back(39);
  EXPECT_EQ(fh::parse_calibration(odd.data(), odd.size(), kGlove, &cal, &ts, kOld),
            CalibrationStatus::kMalformed);
  // Truncated: the protobuf stream ends inside a field.
  EXPECT_EQ(fh::parse_calibration(rec.data(), rec.size() / 2, kGlove, &cal, &ts, kOld),
            CalibrationStatus::kMalformed);
  // A flipped byte inside the first table's points: its own CRC catches it.
  std::vector<uint8_t> flipped = rec;
  const uint8_t magic[4] = {'F', 'H', 'T', 'T'};
  size_t at = 0;
  for (size_t i = 0; i + 4 < flipped.size(); ++i) {
    if (std::memcmp(&flipped[i], magic, 4) == 0) {
      at = i;
      break;
    }
  }
  ASSERT_GT(at, 0U);
  flipped[at + 200] ^= 0x10;
  EXPECT_EQ(fh::parse_calibration(flipped.data(), flipped.size(), kGlove, &cal, &ts, kOld),
            CalibrationStatus::kBadTable);
  EXPECT_EQ(ts, fh::TableStatus::kBadCrc);
  // Random bytes are not a record.
  std::vector<uint8_t> noise(rec.size());
  uint32_t x = 12345;
  for (uint8_t& b : noise) {
    x = x * 1103515245U + 12345U;
    b = static_cast<uint8_t>(x >> 24);
  }
  EXPECT_NE(fh::parse_calibration(noise.data(), noise.size(), kGlove, &cal, &ts, kOld),
            CalibrationStatus::kOk);
  // An empty record has no tables.
  EXPECT_NE(fh::parse_calibration(rec.data(), 0, kGlove, &cal, &ts), CalibrationStatus::kOk);
}

}  // namespace
