#include "store/store.hpp"

#include "common/crc32.hpp"

namespace fh {
namespace {

constexpr size_t kChunk = 256;        // bytes per flash read or program
constexpr size_t kMaxSlotBytes = size_t{1} << 20;
constexpr size_t kMaxChunks = kMaxSlotBytes / kChunk;

uint32_t get32(const uint8_t* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) |
         (static_cast<uint32_t>(p[2]) << 16) | (static_cast<uint32_t>(p[3]) << 24);
}
uint16_t get16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }
void put32(uint8_t* p, uint32_t v) {
  for (int b = 0; b < 4; ++b) p[b] = static_cast<uint8_t>(v >> (8 * b));
}
void put16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v & 0xFFU);
  p[1] = static_cast<uint8_t>(v >> 8);
}

size_t padded(size_t n) { return (n + 3U) & ~size_t{3}; }

// Header field offsets.
constexpr size_t kOffSchema = 4, kOffFlags = 6, kOffGlove = 8, kOffSequence = 24,
                 kOffLength = 28, kOffPayloadCrc = 32, kOffHeaderCrc = 36;

}  // namespace

const char* to_string(StoreStatus s) {
  switch (s) {
    case StoreStatus::kOk: return "ok";
    case StoreStatus::kEmpty: return "no valid calibration record";
    case StoreStatus::kErased: return "slot erased";
    case StoreStatus::kBadMagic: return "not a calibration record";
    case StoreStatus::kBadHeaderCrc: return "record header corrupted";
    case StoreStatus::kNewerSchema: return "record written by a newer firmware";
    case StoreStatus::kForeignGlove: return "record belongs to another glove";
    case StoreStatus::kBadLength: return "record length out of range";
    case StoreStatus::kBadPayloadCrc: return "record payload corrupted";
    case StoreStatus::kNotCommitted: return "record write did not finish";
    case StoreStatus::kTooLarge: return "calibration does not fit a slot";
    case StoreStatus::kFlashError: return "flash operation failed";
    case StoreStatus::kVerifyFailed: return "read-back after writing did not match";
  }
  return "unknown";
}

CalibrationStore::CalibrationStore(Flash* flash, size_t slot_bytes,
                                   const uint8_t (&glove_id)[kGloveIdBytes])
    : flash_(flash), slot_bytes_(slot_bytes), glove_id_() {
  for (size_t i = 0; i < kGloveIdBytes; ++i) glove_id_[i] = glove_id[i];
}

StoreStatus CalibrationStore::check_slot(int slot, uint32_t* sequence, uint32_t* length) const {
  const size_t base = static_cast<size_t>(slot) * slot_bytes_;
  uint8_t h[kStoreHeaderBytes];
  if (!flash_->read(base, h, sizeof h)) return StoreStatus::kFlashError;
  bool erased = true;
  for (uint8_t b : h) erased = erased && b == 0xFF;
  if (erased) return StoreStatus::kErased;
  if (get32(h) != kStoreMagic) return StoreStatus::kBadMagic;
  if (crc32(h, kOffHeaderCrc) != get32(h + kOffHeaderCrc)) return StoreStatus::kBadHeaderCrc;
  if (get16(h + kOffSchema) > kStoreSchema) return StoreStatus::kNewerSchema;
  for (size_t i = 0; i < kGloveIdBytes; ++i) {
    if (h[kOffGlove + i] != glove_id_[i]) return StoreStatus::kForeignGlove;
  }
  const uint32_t n = get32(h + kOffLength);
  if (n > max_payload()) return StoreStatus::kBadLength;
  uint32_t crc = 0;
  uint8_t chunk[kChunk];
  for (size_t c = 0; c < kMaxChunks; ++c) {
    const size_t at = c * kChunk;
    if (at >= n) break;
    const size_t k = n - at < kChunk ? n - at : kChunk;
    if (!flash_->read(base + kStoreHeaderBytes + at, chunk, k)) return StoreStatus::kFlashError;
    crc = crc32_update(crc, chunk, k);
  }
  if (crc != get32(h + kOffPayloadCrc)) return StoreStatus::kBadPayloadCrc;
  uint8_t marker[4];
  if (!flash_->read(base + kStoreHeaderBytes + padded(n), marker, 4)) {
    return StoreStatus::kFlashError;
  }
  if (get32(marker) != kStoreCommit) return StoreStatus::kNotCommitted;
  *sequence = get32(h + kOffSequence);
  *length = n;
  return StoreStatus::kOk;
}

StoreStatus CalibrationStore::mount() {
  active_ = -1;
  uint32_t seq[2] = {0, 0}, len[2] = {0, 0};
  for (int s = 0; s < 2; ++s) slot_status_[s] = check_slot(s, &seq[s], &len[s]);
  const bool ok0 = slot_status_[0] == StoreStatus::kOk, ok1 = slot_status_[1] == StoreStatus::kOk;
  if (ok0 && ok1) {
    // Serial-number order: the newer is ahead by less than half the range.
    active_ = static_cast<uint32_t>(seq[1] - seq[0]) < 0x80000000U && seq[1] != seq[0] ? 1 : 0;
  } else if (ok0 || ok1) {
    active_ = ok0 ? 0 : 1;
  }
  if (active_ < 0) return StoreStatus::kEmpty;
  sequence_ = seq[active_];
  length_ = len[active_];
  return StoreStatus::kOk;
}

StoreStatus CalibrationStore::write(const uint8_t* payload, size_t length, uint16_t schema) {
  if (length > max_payload()) return StoreStatus::kTooLarge;
  if (schema > kStoreSchema) return StoreStatus::kNewerSchema;
  const int target = active_ == 0 ? 1 : 0;
  const size_t base = static_cast<size_t>(target) * slot_bytes_;
  const uint32_t seq = active_ >= 0 ? sequence_ + 1U : 1U;
  for (size_t s = 0; s < kMaxChunks; ++s) {  // erase the inactive slot
    const size_t at = s * flash_->sector_size();
    if (at >= slot_bytes_) break;
    if (!flash_->erase_sector(base + at)) return StoreStatus::kFlashError;
  }
  uint8_t h[kStoreHeaderBytes] = {};
  put32(h, kStoreMagic);
  put16(h + kOffSchema, schema);
  put16(h + kOffFlags, 0);
  for (size_t i = 0; i < kGloveIdBytes; ++i) h[kOffGlove + i] = glove_id_[i];
  put32(h + kOffSequence, seq);
  put32(h + kOffLength, static_cast<uint32_t>(length));
  put32(h + kOffPayloadCrc, crc32(payload, length));
  put32(h + kOffHeaderCrc, crc32(h, kOffHeaderCrc));
  if (!flash_->program(base, h, sizeof h)) return StoreStatus::kFlashError;
  for (size_t c = 0; c < kMaxChunks; ++c) {
    const size_t at = c * kChunk;
    if (at >= length) break;
    const size_t k = length - at < kChunk ? length - at : kChunk;
    if (!flash_->program(base + kStoreHeaderBytes + at, payload + at, k)) {
      return StoreStatus::kFlashError;
    }
  }
  const uint8_t zeros[4] = {0, 0, 0, 0};
  if (padded(length) != length &&
      !flash_->program(base + kStoreHeaderBytes + length, zeros, padded(length) - length)) {
    return StoreStatus::kFlashError;
  }
  // Read back before committing: a record that is not what was meant is never made active.
  uint32_t got_seq = 0, got_len = 0;
  const StoreStatus before = check_slot(target, &got_seq, &got_len);
  if (before != StoreStatus::kNotCommitted) {
    return before == StoreStatus::kFlashError ? before : StoreStatus::kVerifyFailed;
  }
  uint8_t marker[4];
  put32(marker, kStoreCommit);
  if (!flash_->program(base + kStoreHeaderBytes + padded(length), marker, 4)) {
    return StoreStatus::kFlashError;
  }
  const StoreStatus mounted = mount();
  if (mounted != StoreStatus::kOk || active_ != target) return StoreStatus::kVerifyFailed;
  return StoreStatus::kOk;
}

StoreStatus CalibrationStore::read(uint8_t* out, size_t cap, size_t* length) const {
  if (active_ < 0) return StoreStatus::kEmpty;
  if (length_ > cap) return StoreStatus::kTooLarge;
  const size_t base = static_cast<size_t>(active_) * slot_bytes_ + kStoreHeaderBytes;
  if (!flash_->read(base, out, length_)) return StoreStatus::kFlashError;
  *length = length_;
  return StoreStatus::kOk;
}

}  // namespace fh
