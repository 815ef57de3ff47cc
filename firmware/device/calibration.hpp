// The calibration record (proto/fiberhand/v1/device.proto CalibrationRecord,
// the calibration store's payload) parsed in place: the five tunnel tables
// stay where they are in the record's bytes (no copy: about 18 KB), the hand
// and the hub placement become the IK's model. Every field is checked; a
// record that fails a check is refused with the reason and nothing of it is
// used.
#pragma once

#include <cstddef>
#include <cstdint>

#include "ik/ik.hpp"
#include "registration/tunnel_table.hpp"
#include "store/store.hpp"

namespace fh {

constexpr size_t kFactoryDigestBytes = 32;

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
};

// record: the bytes, which must outlive the result (its tables point into them).
// table_status: the failing table's status when kBadTable.
[[nodiscard]] CalibrationStatus parse_calibration(const uint8_t* record, size_t n,
                                                  const uint8_t (&glove_id)[kGloveIdBytes],
                                                  Calibration* out, TableStatus* table_status);

}  // namespace fh
