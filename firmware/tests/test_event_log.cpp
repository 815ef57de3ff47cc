// The event log (store/event_log.hpp) on RamFlash: records and their fields
// back as written, sequences and boots across remounts, the ring wrapping
// over its sectors, paging, a power cut at every byte operation of an append
// (in a sector and entering one), bit flips and junk.
#include <gtest/gtest.h>

#include <cstdint>
#include <memory>
#include <vector>

#include "store/event_log.hpp"

namespace {

// Small sectors so the ring wraps quickly: 512 / 48 = 10 records a sector.
constexpr size_t kSector = 512;
constexpr size_t kSectors = 4;
constexpr size_t kBase = 2 * kSector;  // the log after two other sectors, as on the device
using LogFlash = fh::RamFlash<kBase + kSectors * kSector, kSector>;
constexpr size_t kPerSector = kSector / fh::kLogRecordBytes;

fh::LogRecord record(uint32_t n) {
  fh::LogRecord r;
  r.uptime_ms = (uint64_t{n} << 33) + n;  // the high word matters
  r.kind = static_cast<uint8_t>(1 + n % 6);
  r.code = static_cast<uint8_t>(n * 3);
  r.reason = static_cast<uint8_t>(n % 11);
  r.status = static_cast<uint8_t>(n * 7);
  r.a = n * 1000003U;
  r.b = ~n;
  for (size_t i = 0; i < fh::kLogDigestBytes; ++i) r.digest[i] = static_cast<uint8_t>(n + i * 17);
  return r;
}

// The record `n` was made from equals what came back (sequence and boot aside).
void expect_same(const fh::LogRecord& got, const fh::LogRecord& want) {
  EXPECT_EQ(got.uptime_ms, want.uptime_ms);
  EXPECT_EQ(got.kind, want.kind);
  EXPECT_EQ(got.code, want.code);
  EXPECT_EQ(got.reason, want.reason);
  EXPECT_EQ(got.status, want.status);
  EXPECT_EQ(got.a, want.a);
  EXPECT_EQ(got.b, want.b);
  for (size_t i = 0; i < fh::kLogDigestBytes; ++i) EXPECT_EQ(got.digest[i], want.digest[i]);
}

std::vector<fh::LogRecord> read_all(const fh::EventLog& log, uint32_t* oldest = nullptr) {
  std::vector<fh::LogRecord> out(kSectors * kPerSector + 1);
  out.resize(log.read(0, out.data(), out.size(), oldest));
  return out;
}

// Appends records whose payload is made from their expected sequence number.
void append_n(fh::EventLog* log, uint32_t n) {
  for (uint32_t i = 0; i < n; ++i) {
    fh::LogRecord r = record(log->next_sequence());
    ASSERT_EQ(log->append(&r), fh::LogStatus::kOk);
  }
}

TEST(EventLog, RecordsComeBackWithSequencesAndBootsAcrossRemounts) {
  auto flash = std::make_unique<LogFlash>();
  fh::EventLog log(flash.get(), kBase, kSectors * kSector);
  log.mount();
  ASSERT_TRUE(log.available());
  EXPECT_EQ(log.capacity(), (kSectors - 1) * kPerSector);
  EXPECT_EQ(log.boot(), 1U);
  EXPECT_EQ(log.next_sequence(), 1U);
  uint32_t oldest = 0;
  EXPECT_TRUE(read_all(log, &oldest).empty());
  EXPECT_EQ(oldest, 1U);
  append_n(&log, 5);
  // The region before the log is never touched.
  uint8_t before[kBase];
  ASSERT_TRUE(flash->read(0, before, sizeof before));
  for (uint8_t b : before) ASSERT_EQ(b, 0xFF);

  fh::EventLog again(flash.get(), kBase, kSectors * kSector);
  again.mount();
  EXPECT_EQ(again.boot(), 2U);
  EXPECT_EQ(again.next_sequence(), 6U);
  append_n(&again, 2);
  const std::vector<fh::LogRecord> got = read_all(again, &oldest);
  ASSERT_EQ(got.size(), 7U);
  EXPECT_EQ(oldest, 1U);
  for (uint32_t i = 0; i < 7; ++i) {
    EXPECT_EQ(got[i].sequence, i + 1);
    EXPECT_EQ(got[i].boot, i < 5 ? 1U : 2U);
    expect_same(got[i], record(i + 1));
  }
}

TEST(EventLog, TheRingWrapsKeepingTheNewestInOrderAndPagesThroughThem) {
  auto flash = std::make_unique<LogFlash>();
  fh::EventLog log(flash.get(), kBase, kSectors * kSector);
  log.mount();
  constexpr uint32_t kTotal = 10 * kSectors * kPerSector + 3;  // around the ring ten times
  for (uint32_t i = 0; i < kTotal; ++i) {
    fh::LogRecord r = record(i + 1);
    ASSERT_EQ(log.append(&r), fh::LogStatus::kOk);
    ASSERT_EQ(r.sequence, i + 1);
    // At every step the ring holds a contiguous run ending with the newest,
    // at least its capacity long (or everything so far).
    if (i % 7 == 0 || i + 1 == kTotal) {
      uint32_t oldest = 0;
      const std::vector<fh::LogRecord> got = read_all(log, &oldest);
      ASSERT_FALSE(got.empty());
      EXPECT_EQ(got.back().sequence, i + 1);
      EXPECT_EQ(got.front().sequence, oldest);
      EXPECT_GE(got.size(), std::min<size_t>(i + 1, log.capacity()));
      EXPECT_LE(got.size(), kSectors * kPerSector);
      for (size_t k = 1; k < got.size(); ++k) ASSERT_EQ(got[k].sequence, got[k - 1].sequence + 1);
    }
  }
  // A remount finds the same head.
  fh::EventLog again(flash.get(), kBase, kSectors * kSector);
  again.mount();
  EXPECT_EQ(again.next_sequence(), kTotal + 1);
  const std::vector<fh::LogRecord> all = read_all(again);
  for (const fh::LogRecord& r : all) expect_same(r, record(r.sequence));
  // Paging: 8 at a time from each page's last + 1 gives the same records.
  std::vector<fh::LogRecord> paged;
  uint32_t from = 0;
  for (int page = 0; page < 100; ++page) {
    fh::LogRecord buf[8];
    const size_t n = again.read(from, buf, 8, nullptr);
    if (n == 0) break;
    EXPECT_GE(buf[0].sequence, from);
    paged.insert(paged.end(), buf, buf + n);
    from = buf[n - 1].sequence + 1;
  }
  ASSERT_EQ(paged.size(), all.size());
  for (size_t k = 0; k < all.size(); ++k) EXPECT_EQ(paged[k].sequence, all[k].sequence);
  // From a sequence in the middle; from past the newest: nothing.
  fh::LogRecord buf[3];
  ASSERT_EQ(again.read(kTotal - 1, buf, 3, nullptr), 2U);
  EXPECT_EQ(buf[0].sequence, kTotal - 1);
  EXPECT_EQ(again.read(kTotal + 1, buf, 3, nullptr), 0U);
}

// Cut the power at every byte operation of one append, for an append inside
// a sector and for one entering a sector (which erases the oldest first).
// After each: every record read is one that was written, whole, in sequence
// order; the newest is the last before the append or the appended one; and
// the log takes further appends that read back.
void power_cut_at_every_byte(uint32_t records_before) {
  auto image = std::make_unique<LogFlash>();
  {
    fh::EventLog log(image.get(), kBase, kSectors * kSector);
    log.mount();
    append_n(&log, records_before);
  }
  // The byte operations of the append, uncut.
  auto flash = std::make_unique<LogFlash>(*image);
  size_t total = 0;
  {
    fh::EventLog log(flash.get(), kBase, kSectors * kSector);
    log.mount();
    const size_t ops = flash->operations();
    fh::LogRecord r = record(records_before + 1);
    ASSERT_EQ(log.append(&r), fh::LogStatus::kOk);
    total = flash->operations() - ops;
  }
  const bool enters_sector = records_before % kPerSector == 0;
  EXPECT_EQ(total, fh::kLogRecordBytes + (enters_sector ? kSector : 0));
  int with_new = 0;
  for (size_t cut = 0; cut <= total; ++cut) {
    *flash = *image;
    {
      fh::EventLog log(flash.get(), kBase, kSectors * kSector);
      log.mount();
      flash->cut_power_after(cut);
      fh::LogRecord r = record(records_before + 1);
      const fh::LogStatus st = log.append(&r);
      EXPECT_EQ(st == fh::LogStatus::kOk, cut == total) << "cut after " << cut;
    }
    flash->restore_power();
    fh::EventLog after(flash.get(), kBase, kSectors * kSector);
    after.mount();
    const std::vector<fh::LogRecord> got = read_all(after);
    ASSERT_FALSE(got.empty()) << "cut after " << cut;
    const uint32_t newest = got.back().sequence;
    EXPECT_TRUE(newest == records_before || newest == records_before + 1) << "cut after " << cut;
    // A record is there whole only when its last byte that differs from
    // erased flash was programmed: the cut before the end may still have it.
    if (newest == records_before + 1) ++with_new;
    EXPECT_TRUE(newest == records_before || cut + 4 >= total) << "cut after " << cut;
    for (size_t k = 0; k < got.size(); ++k) {
      expect_same(got[k], record(got[k].sequence));
      if (k > 0) {
        EXPECT_EQ(got[k].sequence, got[k - 1].sequence + 1);
      }
    }
    EXPECT_GE(got.size(), std::min<size_t>(records_before, after.capacity()));
    // The log goes on: two more appends, read back after the newest.
    append_n(&after, 2);
    const std::vector<fh::LogRecord> more = read_all(after);
    ASSERT_GE(more.size(), 2U);
    EXPECT_EQ(more.back().sequence, newest + 2);
    EXPECT_EQ(more[more.size() - 2].sequence, newest + 1);
  }
  EXPECT_GE(with_new, 1);
}

TEST(EventLog, APowerCutInsideASectorLeavesTheOldRecordsOrTheNewOne) {
  power_cut_at_every_byte(kPerSector + 3);
}

TEST(EventLog, APowerCutEnteringASectorLeavesTheOldRecordsOrTheNewOne) {
  power_cut_at_every_byte(kSectors * kPerSector);  // the ring is full: the oldest sector goes
}

TEST(EventLog, ACorruptedRecordIsSkippedAndJunkIsNotALog) {
  auto flash = std::make_unique<LogFlash>();
  {
    fh::EventLog log(flash.get(), kBase, kSectors * kSector);
    log.mount();
    append_n(&log, 6);
  }
  flash->flip_bit(kBase + 2 * fh::kLogRecordBytes + 20, 3);  // record 3's field a
  fh::EventLog log(flash.get(), kBase, kSectors * kSector);
  log.mount();
  std::vector<fh::LogRecord> got = read_all(log);
  ASSERT_EQ(got.size(), 5U);
  EXPECT_EQ(got[1].sequence, 2U);
  EXPECT_EQ(got[2].sequence, 4U);
  EXPECT_EQ(log.next_sequence(), 7U);
  append_n(&log, 1);
  EXPECT_EQ(read_all(log).back().sequence, 7U);

  // A region of junk (never erased): no records; the first append erases its sector.
  auto junk = std::make_unique<LogFlash>();
  for (size_t at = kBase; at < junk->size(); ++at) {
    for (int bit = 0; bit < 8; ++bit) {
      if (((at * 2654435761U) >> bit) & 1U) junk->flip_bit(at, bit);
    }
  }
  fh::EventLog fresh(junk.get(), kBase, kSectors * kSector);
  fresh.mount();
  EXPECT_EQ(fresh.next_sequence(), 1U);
  EXPECT_EQ(fresh.boot(), 1U);
  EXPECT_TRUE(read_all(fresh).empty());
  append_n(&fresh, 3);
  got = read_all(fresh);
  ASSERT_EQ(got.size(), 3U);
  EXPECT_EQ(got[2].sequence, 3U);
}

TEST(EventLog, ARegionUnderTwoSectorsKeepsNoLog) {
  auto flash = std::make_unique<LogFlash>();
  fh::EventLog log(flash.get(), kBase, kSector + kSector / 2);
  log.mount();
  EXPECT_FALSE(log.available());
  EXPECT_EQ(log.capacity(), 0U);
  EXPECT_EQ(log.boot(), 0U);
  fh::LogRecord r = record(1);
  EXPECT_EQ(log.append(&r), fh::LogStatus::kNoLog);
  EXPECT_TRUE(read_all(log).empty());
  // Past the flash's end: no log either.
  fh::EventLog outside(flash.get(), kBase + kSectors * kSector, 2 * kSector);
  EXPECT_FALSE(outside.available());
}

}  // namespace
