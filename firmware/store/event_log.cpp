#include "store/event_log.hpp"

#include "common/crc32.hpp"

namespace fh {
namespace {

// Record field offsets (event_log.hpp).
constexpr size_t kOffSequence = 0, kOffBoot = 4, kOffUptime = 8, kOffKind = 16, kOffCode = 17,
                 kOffReason = 18, kOffStatus = 19, kOffA = 20, kOffB = 24, kOffDigest = 28,
                 kOffCrc = 44;
static_assert(kOffDigest + kLogDigestBytes == kOffCrc && kOffCrc + 4 == kLogRecordBytes,
              "record layout");

uint32_t get32(const uint8_t* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) |
         (static_cast<uint32_t>(p[2]) << 16) | (static_cast<uint32_t>(p[3]) << 24);
}
void put32(uint8_t* p, uint32_t v) {
  for (int b = 0; b < 4; ++b) p[b] = static_cast<uint8_t>(v >> (8 * b));
}

void encode(const LogRecord& r, uint8_t (&out)[kLogRecordBytes]) {
  put32(out + kOffSequence, r.sequence);
  put32(out + kOffBoot, r.boot);
  put32(out + kOffUptime, static_cast<uint32_t>(r.uptime_ms));
  put32(out + kOffUptime + 4, static_cast<uint32_t>(r.uptime_ms >> 32));
  out[kOffKind] = r.kind;
  out[kOffCode] = r.code;
  out[kOffReason] = r.reason;
  out[kOffStatus] = r.status;
  put32(out + kOffA, r.a);
  put32(out + kOffB, r.b);
  for (size_t i = 0; i < kLogDigestBytes; ++i) out[kOffDigest + i] = r.digest[i];
  put32(out + kOffCrc, crc32(out, kOffCrc));
}

void decode(const uint8_t (&in)[kLogRecordBytes], LogRecord* r) {
  r->sequence = get32(in + kOffSequence);
  r->boot = get32(in + kOffBoot);
  r->uptime_ms = static_cast<uint64_t>(get32(in + kOffUptime)) |
                 (static_cast<uint64_t>(get32(in + kOffUptime + 4)) << 32);
  r->kind = in[kOffKind];
  r->code = in[kOffCode];
  r->reason = in[kOffReason];
  r->status = in[kOffStatus];
  r->a = get32(in + kOffA);
  r->b = get32(in + kOffB);
  for (size_t i = 0; i < kLogDigestBytes; ++i) r->digest[i] = in[kOffDigest + i];
}

}  // namespace

EventLog::EventLog(Flash* flash, size_t base, size_t bytes) : flash_(flash), base_(base) {
  const size_t sector = flash->sector_size();
  if (sector < kLogRecordBytes || base % sector != 0 || base > flash->size() ||
      bytes > flash->size() - base) {
    return;  // no log: available() is false
  }
  per_sector_ = sector / kLogRecordBytes;
  sectors_ = bytes / sector;
  if (sectors_ * per_sector_ > kLogMaxSlots) sectors_ = kLogMaxSlots / per_sector_;
  slots_ = sectors_ * per_sector_;
}

size_t EventLog::slot_address(size_t slot) const {
  return base_ + (slot / per_sector_) * flash_->sector_size() + (slot % per_sector_) * kLogRecordBytes;
}

bool EventLog::load(size_t slot, LogRecord* r, bool* erased) const {
  uint8_t raw[kLogRecordBytes];
  *erased = false;
  if (!flash_->read(slot_address(slot), raw, sizeof raw)) return false;
  bool all_ff = true;
  for (uint8_t b : raw) all_ff = all_ff && b == 0xFF;
  *erased = all_ff;
  if (all_ff || crc32(raw, kOffCrc) != get32(raw + kOffCrc)) return false;
  decode(raw, r);
  return r->sequence != 0;  // never written: sequences start at 1
}

void EventLog::mount() {
  have_head_ = false;
  next_sequence_ = 1;
  boot_ = 1;
  next_slot_ = 0;
  if (!available()) {
    boot_ = 0;
    return;
  }
  LogRecord r;
  uint32_t boot = 0;
  for (size_t slot = 0; slot < kLogMaxSlots; ++slot) {
    if (slot >= slots_) break;
    bool erased = false;
    if (!load(slot, &r, &erased)) continue;
    if (!have_head_ || r.sequence > next_sequence_ - 1) {
      have_head_ = true;
      head_slot_ = slot;
      next_sequence_ = r.sequence + 1;
      boot = r.boot;
    }
  }
  if (have_head_) {
    boot_ = boot + 1;
    next_slot_ = (head_slot_ + 1) % slots_;
  }
}

LogStatus EventLog::append(LogRecord* r) {
  if (!available()) return LogStatus::kNoLog;
  r->sequence = next_sequence_;
  r->boot = boot_;
  uint8_t raw[kLogRecordBytes];
  encode(*r, raw);
  // Skips torn slots; every sector start is erased on entry, so an erased
  // slot turns up within one sector of slots.
  for (size_t tries = 0; tries < kLogMaxSlots; ++tries) {
    if (tries >= slots_) break;
    const size_t slot = next_slot_;
    next_slot_ = (slot + 1) % slots_;
    LogRecord seen;
    bool erased = false;
    if (slot % per_sector_ == 0) {
      if (!flash_->erase_sector(slot_address(slot))) {
        next_slot_ = slot;  // erase it again next time
        return LogStatus::kFlashError;
      }
    } else {
      (void)load(slot, &seen, &erased);
      // A torn record (or one that is not ours): left as it is, the next slot taken.
      if (!erased) continue;
    }
    if (!flash_->program(slot_address(slot), raw, sizeof raw)) return LogStatus::kFlashError;
    // Read back: a record that did not program is never counted as appended.
    if (!load(slot, &seen, &erased) || seen.sequence != r->sequence) return LogStatus::kFlashError;
    have_head_ = true;
    head_slot_ = slot;
    ++next_sequence_;
    return LogStatus::kOk;
  }
  return LogStatus::kFlashError;
}

size_t EventLog::read(uint32_t from, LogRecord* out, size_t max, uint32_t* oldest) const {
  if (oldest != nullptr) *oldest = next_sequence_;
  if (!available() || !have_head_) return 0;
  // Ring order: from the sector after the head's, where the oldest records are.
  const size_t start = ((head_slot_ / per_sector_ + 1) % sectors_) * per_sector_;
  size_t n = 0;
  uint32_t last = 0;
  LogRecord r;
  for (size_t k = 0; k < kLogMaxSlots; ++k) {
    if (k >= slots_) break;
    bool erased = false;
    if (!load((start + k) % slots_, &r, &erased)) continue;
    if (r.sequence <= last || r.sequence >= next_sequence_) continue;  // out of ring order
    if (last == 0 && oldest != nullptr) *oldest = r.sequence;
    last = r.sequence;
    if (r.sequence < from) continue;
    if (n == max) break;  // the oldest is known: it came first
    out[n++] = r;
  }
  return n;
}

}  // namespace fh
