// The calibration store: round trips, A/B alternation, a power cut at every
// byte of a write, bit flips, foreign and newer records.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <memory>
#include <random>
#include <vector>

#include "common/crc32.hpp"
#include "store/store.hpp"
#include "tests/no_heap.hpp"

namespace {

constexpr size_t kSector = 1024;
constexpr size_t kSlot = 2 * kSector;
using TestFlash = fh::RamFlash<2 * kSlot, kSector>;
constexpr uint8_t kGlove[fh::kGloveIdBytes] = {'F', 'H', '-', 'L', '1', '-', '0', '0',
                                               '4', '2', 0, 0, 0, 0, 0, 0};

std::vector<uint8_t> record(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::vector<uint8_t> v(n);
  for (uint8_t& b : v) b = static_cast<uint8_t>(rng());
  return v;
}

std::vector<uint8_t> active(const fh::CalibrationStore& s) {
  std::vector<uint8_t> out(4 * kSlot);
  size_t n = 0;
  if (s.read(out.data(), out.size(), &n) != fh::StoreStatus::kOk) return {};
  out.resize(n);
  return out;
}

TEST(CalibrationStore, RoundTripsAndAlternatesSlots) {
  auto flash = std::make_unique<TestFlash>();
  fh::CalibrationStore store(flash.get(), kSlot, kGlove);
  EXPECT_EQ(store.mount(), fh::StoreStatus::kEmpty);
  EXPECT_EQ(store.slot_status(0), fh::StoreStatus::kErased);
  for (uint32_t k = 1; k <= 5; ++k) {
    const std::vector<uint8_t> r = record(100 * k + 3, k);
    const unsigned long before = fh::test::g_allocations;
    ASSERT_EQ(store.write(r.data(), r.size()), fh::StoreStatus::kOk);
    EXPECT_EQ(fh::test::g_allocations, before);
    EXPECT_EQ(store.sequence(), k);
    EXPECT_EQ(store.active_slot(), static_cast<int>((k - 1) % 2));
    fh::CalibrationStore rebooted(flash.get(), kSlot, kGlove);
    ASSERT_EQ(rebooted.mount(), fh::StoreStatus::kOk);
    EXPECT_EQ(active(rebooted), r);
    EXPECT_EQ(rebooted.sequence(), k);
  }
  const std::vector<uint8_t> big(store.max_payload() + 1, 7);
  EXPECT_EQ(store.write(big.data(), big.size()), fh::StoreStatus::kTooLarge);
  EXPECT_EQ(store.write(big.data(), 10, fh::kStoreSchema + 1), fh::StoreStatus::kNewerSchema);
}

// Power fails after each possible number of byte operations of a write;
// after the restart the old record or the new one is active, never neither.
void power_cut_everywhere(int writes_before, int* offsets_tried) {
  auto base = std::make_unique<TestFlash>();
  fh::CalibrationStore setup(base.get(), kSlot, kGlove);
  std::vector<uint8_t> old;
  for (int k = 0; k < writes_before; ++k) {
    old = record(700 + 50 * static_cast<size_t>(k), static_cast<uint32_t>(k + 1));
    ASSERT_EQ(setup.write(old.data(), old.size()), fh::StoreStatus::kOk);
  }
  const std::vector<uint8_t> next = record(1501, 99);
  // How many byte operations a whole write takes.
  auto probe = std::make_unique<TestFlash>(*base);
  fh::CalibrationStore p(probe.get(), kSlot, kGlove);
  ASSERT_EQ(p.mount(), writes_before ? fh::StoreStatus::kOk : fh::StoreStatus::kEmpty);
  const size_t start = probe->operations();
  ASSERT_EQ(p.write(next.data(), next.size()), fh::StoreStatus::kOk);
  const size_t total = probe->operations() - start;
  ASSERT_GT(total, 2 * kSector);  // the erase and the record
  int old_active = 0, new_active = 0;
  for (size_t cut = 0; cut <= total; ++cut) {
    auto flash = std::make_unique<TestFlash>(*base);
    fh::CalibrationStore store(flash.get(), kSlot, kGlove);
    store.mount();
    flash->cut_power_after(cut);
    const fh::StoreStatus wrote = store.write(next.data(), next.size());
    flash->restore_power();
    fh::CalibrationStore rebooted(flash.get(), kSlot, kGlove);
    const fh::StoreStatus mounted = rebooted.mount();
    const std::vector<uint8_t> now = active(rebooted);
    if (wrote == fh::StoreStatus::kOk) {
      ASSERT_EQ(now, next) << "cut after " << cut;
    }
    if (writes_before == 0) {
      ASSERT_TRUE(now == next || mounted == fh::StoreStatus::kEmpty) << "cut after " << cut;
    } else {
      ASSERT_EQ(mounted, fh::StoreStatus::kOk) << "cut after " << cut;
      ASSERT_TRUE(now == old || now == next) << "cut after " << cut;
    }
    old_active += now == old ? 1 : 0;
    new_active += now == next ? 1 : 0;
    ++*offsets_tried;
  }
  // Only the write that keeps power to its last byte (the commit marker's) commits.
  EXPECT_EQ(new_active, 1);
  if (writes_before > 0) {
    EXPECT_EQ(old_active, static_cast<int>(total));
  }
}

TEST(CalibrationStore, PowerCutAtEveryByteLeavesTheOldOrTheNewRecord) {
  int tried = 0;
  power_cut_everywhere(0, &tried);  // first write on an empty store
  power_cut_everywhere(1, &tried);  // slot B over an erased one
  power_cut_everywhere(2, &tried);  // slot A over an older record
  RecordProperty("power_cut_offsets_tried", tried);
  std::printf("calibration store: power cut at %d byte offsets, old or new record every time\n",
              tried);
  EXPECT_GT(tried, 3 * 2 * static_cast<int>(kSector));
}

TEST(CalibrationStore, FlippedBitsFallBackToTheOtherSlot) {
  auto flash = std::make_unique<TestFlash>();
  fh::CalibrationStore store(flash.get(), kSlot, kGlove);
  const std::vector<uint8_t> a = record(600, 1), b = record(900, 2);
  ASSERT_EQ(store.write(a.data(), a.size()), fh::StoreStatus::kOk);  // slot 0
  ASSERT_EQ(store.write(b.data(), b.size()), fh::StoreStatus::kOk);  // slot 1, active
  flash->flip_bit(kSlot + fh::kStoreHeaderBytes + 300, 3);           // b's payload
  fh::CalibrationStore s1(flash.get(), kSlot, kGlove);
  ASSERT_EQ(s1.mount(), fh::StoreStatus::kOk);
  EXPECT_EQ(s1.active_slot(), 0);
  EXPECT_EQ(active(s1), a);
  EXPECT_EQ(s1.slot_status(1), fh::StoreStatus::kBadPayloadCrc);
  flash->flip_bit(30, 0);  // a's header (the length field)
  fh::CalibrationStore s2(flash.get(), kSlot, kGlove);
  EXPECT_EQ(s2.mount(), fh::StoreStatus::kEmpty);
  EXPECT_EQ(s2.slot_status(0), fh::StoreStatus::kBadHeaderCrc);
  // The next write goes to slot 0 and recovers.
  ASSERT_EQ(s2.write(b.data(), b.size()), fh::StoreStatus::kOk);
  EXPECT_EQ(active(s2), b);
}

TEST(CalibrationStore, ForeignAndNewerRecordsAreRefusedWithTheirReason) {
  auto flash = std::make_unique<TestFlash>();
  const uint8_t other[fh::kGloveIdBytes] = {'F', 'H', '-', 'L', '1', '-', '0', '0', '0', '7'};
  fh::CalibrationStore theirs(flash.get(), kSlot, other);
  const std::vector<uint8_t> r = record(400, 5);
  ASSERT_EQ(theirs.write(r.data(), r.size()), fh::StoreStatus::kOk);
  fh::CalibrationStore mine(flash.get(), kSlot, kGlove);
  EXPECT_EQ(mine.mount(), fh::StoreStatus::kEmpty);
  EXPECT_EQ(mine.slot_status(0), fh::StoreStatus::kForeignGlove);
  // A record from a newer firmware: schema 2, header CRC recomputed.
  auto newer = std::make_unique<TestFlash>();
  fh::CalibrationStore s(newer.get(), kSlot, kGlove);
  ASSERT_EQ(s.write(r.data(), r.size()), fh::StoreStatus::kOk);
  uint8_t h[fh::kStoreHeaderBytes];
  ASSERT_TRUE(newer->read(0, h, sizeof h));
  h[4] = 2;
  const uint32_t crc = fh::crc32(h, 36);
  for (int k = 0; k < 4; ++k) h[36 + k] = static_cast<uint8_t>(crc >> (8 * k));
  auto rewritten = std::make_unique<TestFlash>();
  fh::CalibrationStore blank(rewritten.get(), kSlot, kGlove);
  std::vector<uint8_t> image(kSlot);
  ASSERT_TRUE(newer->read(0, image.data(), kSlot));
  std::memcpy(image.data(), h, sizeof h);
  ASSERT_TRUE(rewritten->program(0, image.data(), kSlot));
  fh::CalibrationStore reader(rewritten.get(), kSlot, kGlove);
  EXPECT_EQ(reader.mount(), fh::StoreStatus::kEmpty);
  EXPECT_EQ(reader.slot_status(0), fh::StoreStatus::kNewerSchema);
  EXPECT_STREQ(fh::to_string(fh::StoreStatus::kNewerSchema), "record written by a newer firmware");
}

}  // namespace

#include <unistd.h>

#include <string>

#include "platform/x86/file_flash.hpp"

namespace {

TEST(FileFlash, RecordsSurviveAReopenAndForeignImagesAreRefused) {
  // A fresh name in gtest's temporary directory; the flash creates its own erased image.
  const std::string name = testing::TempDir() + "fh_file_flash_" + std::to_string(getpid()) + ".bin";
  const char* path = name.c_str();
  std::remove(path);
  const std::vector<uint8_t> r = record(4000, 3);
  {
    fh::FileFlash flash(path, 4 * kSlot, kSector);
    ASSERT_TRUE(flash.ok());
    fh::CalibrationStore store(&flash, 2 * kSlot, kGlove);
    EXPECT_EQ(store.mount(), fh::StoreStatus::kEmpty);
    ASSERT_EQ(store.write(r.data(), r.size()), fh::StoreStatus::kOk);
    // NOR semantics: programming cannot set bits back.
    const uint8_t ones[1] = {0xFF};
    ASSERT_TRUE(flash.program(0, ones, 1));
    uint8_t first = 0;
    ASSERT_TRUE(flash.read(0, &first, 1));
    EXPECT_EQ(first, 0x46);  // "F" of the magic, unchanged
  }
  {
    fh::FileFlash flash(path, 4 * kSlot, kSector);  // a restarted device
    ASSERT_TRUE(flash.ok());
    fh::CalibrationStore store(&flash, 2 * kSlot, kGlove);
    ASSERT_EQ(store.mount(), fh::StoreStatus::kOk);
    EXPECT_EQ(active(store), r);
  }
  fh::FileFlash wrong(path, 2 * kSlot, kSector);  // an image of another size
  EXPECT_FALSE(wrong.ok());
  EXPECT_FALSE(fh::FileFlash("/nonexistent-dir/flash.bin", kSlot, kSector).ok());
  std::remove(path);
}

}  // namespace
