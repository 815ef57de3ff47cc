// The tracker narrows the search after good frames and resets exactly when the
// reference's FiberRegistrar does (gap > 0.5 s, time backwards, failure).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "registration/tracker.hpp"
#include "tests/golden_io.hpp"

namespace {

using fh::test::read_golden;

// A straight fiber with the middle tunnel's 1 mm points starting at j0.
std::vector<fh::Vec3P> fiber(const fh::TunnelTableView& t, int j0) {
  const int m = t.multiplier;
  const int nt = (t.n_points - 1) / m + 1;
  std::vector<fh::Vec3P> f(251);
  for (int i = 0; i < 251; ++i) {
    int k = i - j0;
    int32_t extra = 0;
    if (k < 0) {
      extra = k;
      k = 0;
    } else if (k >= nt) {
      extra = k - (nt - 1);
      k = nt - 1;
    }
    const int s = k == 0 ? 0 : (k == nt - 1 ? nt - 2 : k - 1);  // tangent from neighbours
    const int32_t dx = t.point((s + 1) * m, 0).raw - t.point(s * m, 0).raw;
    const int32_t dy = t.point((s + 1) * m, 1).raw - t.point(s * m, 1).raw;
    const int32_t dz = t.point((s + 1) * m, 2).raw - t.point(s * m, 2).raw;
    f[static_cast<size_t>(i)] = {fh::Pos{t.point(k * m, 0).raw + extra * dx},
                                 fh::Pos{t.point(k * m, 1).raw + extra * dy},
                                 fh::Pos{t.point(k * m, 2).raw + extra * dz}};
  }
  return f;
}

TEST(Tracker, WindowsAfterGoodFramesAndResetsLikeTheReference) {
  const std::vector<uint8_t> bytes = read_golden("tables/middle.fhtt");
  fh::TunnelTableView t;
  ASSERT_EQ(fh::parse_tunnel_table(bytes.data(), bytes.size(), &t), fh::TableStatus::kOk);
  auto ws = std::make_unique<fh::RegisterWorkspace>();
  fh::FiberTracker tracker(t);
  EXPECT_EQ(tracker.half_width(), 24);  // ceil(8 mm x 3), as the reference
  const int64_t frame = 16'666'667;
  int64_t now = 0;
  int previous = -1;
  // Slow slide: every frame windowed around the previous answer after the first.
  for (int k = 0; k < 20; ++k) {
    const int j0 = 30 + k;
    const std::vector<fh::Vec3P> f = fiber(t, j0);
    const fh::Registration r = tracker.update(f.data(), 251, now, ws.get());
    ASSERT_EQ(r.status, fh::RegisterStatus::kOk);
    EXPECT_LE(std::abs(r.start_index - 3 * j0), 1);
    if (k == 0) {
      EXPECT_EQ(r.lo, t.search_lo);
      EXPECT_EQ(r.hi, t.search_hi);
    } else {
      EXPECT_EQ(r.lo, std::max<int>(t.search_lo, previous - 24));
      EXPECT_EQ(r.hi, std::min<int>(t.search_hi, previous + 24));
    }
    previous = r.start_index;
    now += frame;
  }
  EXPECT_EQ(tracker.counters().full_searches, 1U);
  EXPECT_EQ(tracker.counters().windowed_searches, 19U);
  // A jump of 30 mm within 0.5 s is outside the window: the answer is wrong or
  // at the window's edge, never outside it.
  const std::vector<fh::Vec3P> far = fiber(t, 80);
  const fh::Registration in_window = tracker.update(far.data(), 251, now, ws.get());
  ASSERT_EQ(in_window.status, fh::RegisterStatus::kOk);
  EXPECT_GE(in_window.start_index, in_window.lo);
  EXPECT_LE(in_window.start_index, in_window.hi);
  // After a gap longer than 0.5 s the full range is searched and the jump is found.
  now += 500'000'001;
  const fh::Registration after_gap = tracker.update(far.data(), 251, now, ws.get());
  EXPECT_EQ(tracker.counters().resets_gap, 1U);
  EXPECT_LE(std::abs(after_gap.start_index - 240), 1);
  // Time going backwards resets too.
  const fh::Registration back = tracker.update(far.data(), 251, now - 1, ws.get());
  EXPECT_EQ(tracker.counters().resets_time_backwards, 1U);
  EXPECT_EQ(back.lo, t.search_lo);
  // A failed frame resets: the next one searches fully.
  std::vector<fh::Vec3P> spike = far;
  spike[120].z.raw += 1 << 24;
  EXPECT_NE(tracker.update(spike.data(), 251, now, ws.get()).status, fh::RegisterStatus::kOk);
  EXPECT_EQ(tracker.counters().failures, 1U);
  const fh::Registration again = tracker.update(far.data(), 251, now + frame, ws.get());
  EXPECT_EQ(again.lo, t.search_lo);
  EXPECT_EQ(again.hi, t.search_hi);
  // A gap of exactly 0.5 s keeps the window (the reference resets only above it).
  const fh::Registration exact = tracker.update(far.data(), 251, now + frame + 500'000'000,
                                                ws.get());
  EXPECT_LE(exact.hi - exact.lo, 48);
}

}  // namespace
