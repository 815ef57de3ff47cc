// The calibration store: two slots (A/B) in flash, each holding one record
//
//   header (40 bytes, little-endian): u32 magic "FHCS", u16 schema, u16 flags,
//     u8 glove_id[16], u32 sequence, u32 length, u32 payload_crc, u32 header_crc
//   payload[length], zero-padded to 4 bytes, then u32 commit marker
//
// A write goes to the inactive slot: erase, program header and payload, read
// them back and check both CRCs, and only then program the commit marker, so
// a power cut at any byte leaves the old record active or the new one, never
// neither. Mount picks the valid slot with the newest sequence (serial-number
// order, so the counter may wrap); a slot is valid when magic, header CRC,
// schema (not newer than this firmware's), glove id, length, payload CRC and
// the commit marker all hold, and each slot reports why it is not.
#pragma once

#include <cstddef>
#include <cstdint>

#include "store/flash.hpp"

namespace fh {

constexpr uint32_t kStoreMagic = 0x53434846;    // "FHCS"
constexpr uint32_t kStoreCommit = 0x544D4F43;   // "COMT": no 0xFF byte, so a torn write shows
constexpr size_t kStoreHeaderBytes = 40;
constexpr size_t kGloveIdBytes = 16;
constexpr uint16_t kStoreSchema = 1;            // the newest record layout this firmware reads

enum class StoreStatus : uint8_t {
  kOk,
  kEmpty,          // no slot holds a valid record
  kErased,         // (slot) nothing written
  kBadMagic,
  kBadHeaderCrc,
  kNewerSchema,    // written by a newer firmware
  kForeignGlove,   // another glove's calibration
  kBadLength,
  kBadPayloadCrc,
  kNotCommitted,   // the write did not finish
  kTooLarge,       // the payload does not fit a slot
  kFlashError,     // the flash refused an operation (power lost)
  kVerifyFailed,   // read-back after programming did not match
};

const char* to_string(StoreStatus s);

class CalibrationStore {
 public:
  // slot_bytes: a whole number of sectors; slots at 0 and slot_bytes.
  CalibrationStore(Flash* flash, size_t slot_bytes, const uint8_t (&glove_id)[kGloveIdBytes]);

  // Scan both slots (boot). kOk when one holds a valid record, else kEmpty.
  StoreStatus mount();
  // Write a new record into the inactive slot and make it active.
  StoreStatus write(const uint8_t* payload, size_t length, uint16_t schema = kStoreSchema);
  // The active record's payload into out (cap bytes).
  StoreStatus read(uint8_t* out, size_t cap, size_t* length) const;

  bool has_record() const { return active_ >= 0; }
  int active_slot() const { return active_; }
  uint32_t sequence() const { return sequence_; }
  size_t length() const { return length_; }
  StoreStatus slot_status(int slot) const { return slot_status_[slot]; }
  size_t max_payload() const { return slot_bytes_ - kStoreHeaderBytes - 8; }

 private:
  StoreStatus check_slot(int slot, uint32_t* sequence, uint32_t* length) const;

  Flash* flash_;
  size_t slot_bytes_;
  uint8_t glove_id_[kGloveIdBytes];
  int active_ = -1;
  uint32_t sequence_ = 0;
  size_t length_ = 0;
  StoreStatus slot_status_[2] = {StoreStatus::kErased, StoreStatus::kErased};
};

}  // namespace fh
