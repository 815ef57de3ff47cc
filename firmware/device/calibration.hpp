// The calibration record (proto/fiberhand/v1/device.proto CalibrationRecord,
// the calibration store's payload) parsed in place: the five tunnel tables
// stay where they are in the record's bytes (no copy: about 18 KB), the hand
// and the hub placement become the IK's model. Every field is checked; a
// record that fails a check is refused with the reason and nothing of it is
// used.
//
// Integrity: a record ends with its own digest (proto field 15,
// record_sha256): the 34 bytes 0x7A 0x20 and the SHA-256 (mbedtls) of every
// byte before them. A write must carry it (DigestRule::kRequired: a record
// without it, or with another digest, is refused before any other check); a
// record already in the store from before the digest still loads
// (kOptional, Calibration::integrity says kNoDigest).
#pragma once

#include <cstddef>
#include <cstdint>

#include "ik/ik.hpp"
#include "registration/tunnel_table.hpp"
#include "store/store.hpp"

namespace fh {

constexpr size_t kFactoryDigestBytes = 32;
// The record's digest field as it ends the record: tag 0x7A (field 15,
// length-delimited), length 0x20, the 32-byte SHA-256 of the bytes before.
constexpr size_t kRecordTrailerBytes = 34;
constexpr uint8_t kRecordTrailerTag = 0x7A;
constexpr uint8_t kRecordTrailerLength = 0x20;

// What a record's own digest says of its bytes (proto CalibrationIntegrity).
enum class RecordIntegrity : uint8_t {
  kVerified = 1,  // it ends with the digest of every byte before it
  kNoDigest = 2,  // it carries none (written before the digest existed)
  kMismatch = 3,  // it ends like a digest that does not match: corrupted
};
const char* to_string(RecordIntegrity s);

// Whether a record must carry its digest: writes require it, the store's
// record from before the digest is accepted at boot.
enum class DigestRule : uint8_t { kRequired, kOptional };

// The record's trailer alone (no decoding): kVerified, kMismatch when it
// ends with 0x7A 0x20 and other 32 bytes, kNoDigest when it does not end so.
// One SHA-256 over the record (about 18 KB); no allocation.
[[nodiscard]] RecordIntegrity record_trailer(const uint8_t* record, size_t n);

// What a writer appends to a record's other fields (the host's
// fiberhand.device.calibration.seal is the same in Python; tests seal with it).
void make_record_trailer(const uint8_t* body, size_t n, uint8_t (&out)[kRecordTrailerBytes]);

enum class CalibrationStatus : uint8_t {
  kOk,
  kMalformed,      // not a CalibrationRecord (protobuf decoding failed)
  kNewerSchema,
  kForeignGlove,
  kMissingTable,   // not exactly one table per digit
  kBadTable,       // a table failed its own checks (see table_status)
  kBadPlacement,   // not 12 values, or R not a rotation
  kBadShape,       // not 73 values, or a bone length not positive
  kTableTooLarge,  // a table the device cannot register (firmware/registration/register.hpp)
  kNoDigest,       // (kRequired) the record carries no digest of its own
  kDigestMismatch,  // its digest does not match its bytes
};

const char* to_string(CalibrationStatus s);

struct Calibration {
  TunnelTableView tables[kDigits];  // pointing into the record's bytes
  HandShapeQ shape;
  HubPlacementQ placement;
  int32_t hand_length_q16;
  int32_t hand_breadth_q16;
  bool left;
  // SHA-256 of the factory part (tables, handedness, alignment provenance):
  // equal digests mean a write changes only the user-level part.
  uint8_t factory_digest[kFactoryDigestBytes];
  RecordIntegrity integrity;  // kVerified, or kNoDigest under DigestRule::kOptional
};

// record: the bytes, which must outlive the result (its tables point into them).
// table_status: the failing table's status when kBadTable. The digest is
// checked first: under kRequired a record that is not kVerified is refused
// (kNoDigest, kDigestMismatch) before it is decoded; under kOptional a
// digest that is there must match (kDigestMismatch), one that is not is
// noted (out->integrity). Cost: one SHA-256 of the record for the digest,
// one for the factory part, one decode; no allocation.
[[nodiscard]] CalibrationStatus parse_calibration(const uint8_t* record, size_t n,
                                                  const uint8_t (&glove_id)[kGloveIdBytes],
                                                  Calibration* out, TableStatus* table_status,
                                                  DigestRule rule = DigestRule::kRequired);

}  // namespace fh
