// The device's event log: a bounded ring of fixed-size records in flash
// sectors of its own (after the calibration store's slots), kept across
// power cuts, so a boot's or a write's history survives the supply dropping.
//
//   record (48 bytes, little-endian): u32 sequence, u32 boot, u64 uptime_ms,
//     u8 kind, u8 code, u8 reason, u8 status, u32 a, u32 b, u8 digest[16],
//     u32 crc (CRC-32 of the 44 bytes before it)
//
// What kind, code, reason, status, a, b and digest mean is the caller's
// (device/device.hpp's events); the log only keeps them.
//
// Power-loss safety, on NOR flash (store/flash.hpp: program only clears bits,
// erase is by sector):
//  - An append programs one erased slot. Cut part way, the slot holds the
//    bytes written so far and 0xFF after them: its CRC fails (or, when the
//    bytes still missing were 0xFF anyway, it is the whole record), so mount
//    skips it and the next append takes the slot after it. A record is never
//    half there.
//  - Entering a sector erases it first: the ring drops its oldest sector's
//    records at once, so it keeps at least (sectors - 1) x slots per sector
//    records. Cut part way through the erase, that sector still holds only
//    records older than every other one (or torn ones, which fail their CRC),
//    and no record was appended to it yet, so mount finds the newest record
//    before it and the next append erases it again.
//  - Mount takes the newest valid record (the highest sequence) as the head;
//    records are read in ring order from the sector after the head's, where
//    sequences rise, and a record out of that order is skipped.
// Sequence numbers are u32 and start at 1; they do not wrap in practice
// (4e9 events), so no serial-number arithmetic.
//
// Wear: one 48-byte program per event and one sector erase per sector of
// events (85 with 4 KiB sectors); with four sectors a NOR part rated for
// 10,000 erase cycles takes 3.4 million events.
//
// Cost: mount and read scan every slot once (read 48 bytes, CRC); append
// programs one slot, plus a sector erase when it enters a sector and a
// 48-byte read per torn slot it skips. No heap.
#pragma once

#include <cstddef>
#include <cstdint>

#include "store/flash.hpp"

namespace fh {

constexpr size_t kLogRecordBytes = 48;
constexpr size_t kLogDigestBytes = 16;
constexpr size_t kLogMinSectors = 2;  // one to fill while the oldest is kept
constexpr size_t kLogMaxSlots = 4096;  // bound on the slots scanned (192 KiB of log)

struct LogRecord {
  uint32_t sequence = 0;  // set by append
  uint32_t boot = 0;      // set by append: the boot number mount gave this run
  uint64_t uptime_ms = 0;
  uint8_t kind = 0;
  uint8_t code = 0;
  uint8_t reason = 0;
  uint8_t status = 0;
  uint32_t a = 0;
  uint32_t b = 0;
  uint8_t digest[kLogDigestBytes] = {};
};

enum class LogStatus : uint8_t {
  kOk,
  kNoLog,       // the region is smaller than kLogMinSectors sectors
  kFlashError,  // the flash refused an operation (power lost); nothing half-written counts
};

class EventLog {
 public:
  // The log in flash bytes [base, base + bytes), whole sectors (a partial
  // last sector is not used).
  EventLog(Flash* flash, size_t base, size_t bytes);

  // Scan the region: find the head, the next sequence, and this boot's number
  // (the newest record's boot + 1; 1 on an empty log). Call once at boot.
  void mount();
  // Append r (its sequence and boot are filled in). kFlashError leaves the
  // log as it was before (or with one torn slot, which never reads back).
  LogStatus append(LogRecord* r);
  // Up to max records with sequence >= from, oldest first; returns how many.
  // oldest (may be null): the oldest record's sequence (next_sequence() when empty).
  size_t read(uint32_t from, LogRecord* out, size_t max, uint32_t* oldest) const;

  bool available() const { return sectors_ >= kLogMinSectors; }
  uint32_t next_sequence() const { return next_sequence_; }
  uint32_t boot() const { return boot_; }
  // Records the ring keeps at least.
  size_t capacity() const { return available() ? (sectors_ - 1) * per_sector_ : 0; }

 private:
  size_t slot_address(size_t slot) const;
  // The slot's record if it holds a valid one; *erased when every byte is 0xFF.
  bool load(size_t slot, LogRecord* r, bool* erased) const;

  Flash* flash_;
  size_t base_;
  size_t sectors_ = 0;
  size_t per_sector_ = 0;
  size_t slots_ = 0;
  size_t next_slot_ = 0;  // where the next append starts looking
  bool have_head_ = false;
  size_t head_slot_ = 0;
  uint32_t next_sequence_ = 1;
  uint32_t boot_ = 0;
};

}  // namespace fh
