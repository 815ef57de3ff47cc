#include "device/calibration.hpp"

#include <pb_decode.h>

#include <cstring>

#include "device/unlock.hpp"
#include "registration/register.hpp"
#include "fiberhand/v1/device.pb.h"

static_assert(fh::kFactoryDigestBytes == fh::kDigestBytes, "the factory digest is a SHA-256");

namespace fh {
namespace {

struct TableContext {
  const uint8_t* bytes = nullptr;
  size_t size = 0;
};

// A length-delimited field: note where its bytes are in the record and skip them.
bool on_bytes(pb_istream_t* stream, const pb_field_t* /*field*/, void** arg) {
  TableContext* t = static_cast<TableContext*>(*arg);
  t->bytes = static_cast<const uint8_t*>(stream->state);  // a buffer stream's read position
  t->size = stream->bytes_left;
  return pb_read(stream, nullptr, stream->bytes_left);
}

struct TablesContext {
  Calibration* out;
  TableContext bytes[kDigits];
  bool seen[kDigits];
  int count;
  bool bad;
  TableStatus status;
};

// One TunnelTable of the repeated field.
bool on_table(pb_istream_t* stream, const pb_field_t* /*field*/, void** arg) {
  TablesContext* ctx = static_cast<TablesContext*>(*arg);
  TableContext where;
  fiberhand_v1_TunnelTable msg = fiberhand_v1_TunnelTable_init_zero;
  msg.fhtt.funcs.decode = on_bytes;
  msg.fhtt.arg = &where;
  if (!pb_decode(stream, fiberhand_v1_TunnelTable_fields, &msg)) return false;
  ++ctx->count;
  if (msg.digit >= static_cast<uint32_t>(kDigits) || ctx->seen[msg.digit] || where.bytes == nullptr) {
    ctx->bad = true;  // reported as a missing or duplicated table
    return true;
  }
  TunnelTableView view;
  const TableStatus st = parse_tunnel_table(where.bytes, where.size, &view);
  if (st != TableStatus::kOk || view.digit != msg.digit) {
    ctx->status = st != TableStatus::kOk ? st : TableStatus::kBadDigit;
    ctx->bad = true;
    return true;
  }
  ctx->seen[msg.digit] = true;
  ctx->bytes[msg.digit] = where;
  ctx->out->tables[msg.digit] = view;
  return true;
}

bool rotation_ok(const Unit (&r)[3][3]) {
  // R R^T = I within 2^-16 (entries Q1.30).
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      int64_t s = 0;
      for (int k = 0; k < 3; ++k) s += int64_t{r[i][k].raw} * r[j][k].raw;
      const int64_t want = i == j ? int64_t{1} << 60 : 0;
      if (abs64(s - want) > (int64_t{1} << 44)) return false;
    }
  }
  return true;
}

}  // namespace

const char* to_string(RecordIntegrity s) {
  switch (s) {
    case RecordIntegrity::kVerified: return "digest verified";
    case RecordIntegrity::kNoDigest: return "calibration record has no digest";
    case RecordIntegrity::kMismatch: return "record digest does not match its bytes";
  }
  return "unknown";
}

RecordIntegrity record_trailer(const uint8_t* record, size_t n) {
  if (n < kRecordTrailerBytes || record[n - kRecordTrailerBytes] != kRecordTrailerTag ||
      record[n - kRecordTrailerBytes + 1] != kRecordTrailerLength) {
    return RecordIntegrity::kNoDigest;
  }
  uint8_t digest[kDigestBytes];
  Sha256 h;
  h.update(record, n - kRecordTrailerBytes);
  h.finish(digest);
  return equal_constant_time(digest, record + (n - kDigestBytes), kDigestBytes)
             ? RecordIntegrity::kVerified
             : RecordIntegrity::kMismatch;
}

void make_record_trailer(const uint8_t* body, size_t n, uint8_t (&out)[kRecordTrailerBytes]) {
  out[0] = kRecordTrailerTag;
  out[1] = kRecordTrailerLength;
  uint8_t digest[kDigestBytes];
  Sha256 h;
  h.update(body, n);
  h.finish(digest);
  for (size_t i = 0; i < kDigestBytes; ++i) out[2 + i] = digest[i];
}

const char* to_string(CalibrationStatus s) {
  switch (s) {
    case CalibrationStatus::kOk: return "ok";
    case CalibrationStatus::kMalformed: return "not a calibration record";
    case CalibrationStatus::kNewerSchema: return "calibration written for a newer firmware";
    case CalibrationStatus::kForeignGlove: return "calibration of another glove";
    case CalibrationStatus::kMissingTable: return "calibration lacks a digit's tunnel table";
    case CalibrationStatus::kBadTable: return "a tunnel table is invalid";
    case CalibrationStatus::kBadPlacement: return "hub placement is not a rigid transform";
    case CalibrationStatus::kBadShape: return "hand shape is invalid";
    case CalibrationStatus::kTableTooLarge:
      return "a tunnel table is beyond what the device registers (x4, 512 points)";
    case CalibrationStatus::kNoDigest: return to_string(RecordIntegrity::kNoDigest);
    case CalibrationStatus::kDigestMismatch: return to_string(RecordIntegrity::kMismatch);
  }
  return "unknown";
}

CalibrationStatus parse_calibration(const uint8_t* record, size_t n,
                                    const uint8_t (&glove_id)[kGloveIdBytes], Calibration* out,
                                    TableStatus* table_status, DigestRule rule) {
  // Integrity before anything else: a corrupted record says so, whatever else
  // its damage would trip.
  const RecordIntegrity trailer = record_trailer(record, n);
  if (rule == DigestRule::kRequired && trailer != RecordIntegrity::kVerified) {
    return trailer == RecordIntegrity::kMismatch ? CalibrationStatus::kDigestMismatch
                                                 : CalibrationStatus::kNoDigest;
  }
  TablesContext ctx{out, {}, {}, 0, false, TableStatus::kOk};
  TableContext alignment;
  fiberhand_v1_CalibrationRecord msg = fiberhand_v1_CalibrationRecord_init_zero;
  msg.tables.funcs.decode = on_table;
  msg.tables.arg = &ctx;
  msg.alignment.funcs.decode = on_bytes;
  msg.alignment.arg = &alignment;
  pb_istream_t in = pb_istream_from_buffer(record, n);
  if (!pb_decode(&in, fiberhand_v1_CalibrationRecord_fields, &msg)) {
    return trailer == RecordIntegrity::kMismatch ? CalibrationStatus::kDigestMismatch
                                                 : CalibrationStatus::kMalformed;
  }
  // The trailer is the record's digest only if the decoder took it as field 15
  // (its last occurrence wins, and the trailer is the last bytes); a record
  // whose field 15 is elsewhere, or whose last bytes only look like a trailer
  // inside another field, is one without its own digest.
  const bool sealed = trailer == RecordIntegrity::kVerified &&
                      msg.record_sha256.size == kDigestBytes &&
                      equal_constant_time(msg.record_sha256.bytes, record + (n - kDigestBytes),
                                          kDigestBytes);
  if (!sealed && msg.record_sha256.size != 0) return CalibrationStatus::kDigestMismatch;
  if (!sealed && rule == DigestRule::kRequired) return CalibrationStatus::kNoDigest;
  out->integrity = sealed ? RecordIntegrity::kVerified : RecordIntegrity::kNoDigest;
  if (msg.schema > kStoreSchema) return CalibrationStatus::kNewerSchema;
  // nanopb stores the wire's integer in the enum field as it is; read its
  // bytes, since loading an out-of-range enum is undefined behaviour.
  int32_t handedness = 0;
  static_assert(sizeof msg.handedness == sizeof handedness, "nanopb enums are int-sized");
  std::memcpy(&handedness, &msg.handedness, sizeof handedness);
  if (handedness < fiberhand_v1_Handedness_HANDEDNESS_UNSPECIFIED ||
      handedness > fiberhand_v1_Handedness_HANDEDNESS_LEFT) {
    return CalibrationStatus::kMalformed;
  }
  if (msg.glove_id.size != kGloveIdBytes) return CalibrationStatus::kForeignGlove;
  for (size_t i = 0; i < kGloveIdBytes; ++i) {
    if (msg.glove_id.bytes[i] != glove_id[i]) return CalibrationStatus::kForeignGlove;
  }
  if (ctx.status != TableStatus::kOk) {
    *table_status = ctx.status;
    return CalibrationStatus::kBadTable;
  }
  bool all = ctx.count == kDigits && !ctx.bad;
  for (bool s : ctx.seen) all = all && s;
  if (!all) return CalibrationStatus::kMissingTable;
  for (const TunnelTableView& t : out->tables) {
    if (!registrable(t)) {
      return CalibrationStatus::kTableTooLarge;
    }
  }
  if (msg.placement_count != 12) return CalibrationStatus::kBadPlacement;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out->placement.r[i][j] = Unit{msg.placement[3 * i + j]};
    out->placement.t[i] = Pos{msg.placement[9 + i]};
  }
  if (!rotation_ok(out->placement.r)) return CalibrationStatus::kBadPlacement;
  if (msg.hand_shape_count != 73) return CalibrationStatus::kBadShape;
  const int32_t* v = msg.hand_shape;
  const auto vec = [&v] {
    const Vec3P p{Pos{v[0]}, Pos{v[1]}, Pos{v[2]}};
    v += 3;
    return p;
  };
  HandShapeQ& s = out->shape;
  for (Vec3P& b : s.base) b = vec();
  for (auto& d : s.bone) {
    for (Pos& b : d) {
      b = Pos{*v++};
      if (b.raw <= 0) return CalibrationStatus::kBadShape;
    }
  }
  for (auto& row : s.thumb_rest) {
    for (Unit& e : row) e = Unit{*v++};
  }
  if (!rotation_ok(s.thumb_rest)) return CalibrationStatus::kBadShape;
  s.palm_centre = vec();
  s.dorsum = vec();
  for (Unit& e : s.locator_fraction) e = Unit{*v++};
  for (Pos& e : s.locator_height) e = Pos{*v++};
  out->hand_length_q16 = msg.hand_length_q16;
  out->hand_breadth_q16 = msg.hand_breadth_q16;
  out->left = handedness == fiberhand_v1_Handedness_HANDEDNESS_LEFT;
  // In a fixed order, whatever order the fields came in.
  Sha256 h;
  for (const TableContext& t : ctx.bytes) {
    h.update_u32(static_cast<uint32_t>(t.size));
    h.update(t.bytes, t.size);
  }
  h.update_u32(static_cast<uint32_t>(handedness));
  h.update_u32(static_cast<uint32_t>(alignment.size));
  if (alignment.bytes != nullptr) h.update(alignment.bytes, alignment.size);
  h.finish(out->factory_digest);
  return CalibrationStatus::kOk;
}

}  // namespace fh
