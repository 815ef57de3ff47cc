// Bishop integration against the float reference on the same (rounded)
// curvature samples: golden vectors from tools/goldens/make_goldens.py.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "shape/bishop.hpp"
#include "shape/reconstruct.hpp"
#include "tests/golden_io.hpp"
#include "tests/no_heap.hpp"

namespace {

using fh::test::get;
using fh::test::read_golden;

TEST(BishopGolden, PointsAgreeWithTheFloatReference) {
  const std::vector<uint8_t> blob = read_golden("bishop.bin");
  ASSERT_GE(blob.size(), 8U);
  ASSERT_EQ(std::memcmp(blob.data(), "FHGB", 4), 0);
  const uint8_t* p = blob.data() + 4;
  ASSERT_EQ(get<uint16_t>(p), 1);
  const int n_records = get<uint16_t>(p);
  double worst = 0.0, worst_tip = 0.0;
  for (int r = 0; r < n_records; ++r) {
    (void)get<uint8_t>(p);
    const int n = get<uint16_t>(p);
    std::vector<int32_t> k1(static_cast<size_t>(n)), k2(static_cast<size_t>(n));
    for (int32_t& v : k1) v = get<int32_t>(p);
    for (int32_t& v : k2) v = get<int32_t>(p);
    std::vector<double> want(static_cast<size_t>(3 * n));
    for (double& v : want) v = get<double>(p);
    std::vector<fh::Vec3P> got(static_cast<size_t>(n));
    const unsigned long before = fh::test::g_allocations;
    ASSERT_EQ(fh::integrate_bishop(k1.data(), k2.data(), n, got.data()), fh::BishopStatus::kOk);
    ASSERT_EQ(fh::test::g_allocations, before);
    for (int i = 0; i < n; ++i) {
      const fh::Vec3P& q = got[static_cast<size_t>(i)];
      const double mine[3] = {q.x.raw / 65536.0, q.y.raw / 65536.0, q.z.raw / 65536.0};
      double d2 = 0.0;
      for (int a = 0; a < 3; ++a) {
        const double e = mine[a] - want[static_cast<size_t>(3 * i + a)];
        d2 += e * e;
      }
      worst = std::fmax(worst, std::sqrt(d2));
      if (i == n - 1) worst_tip = std::fmax(worst_tip, std::sqrt(d2));
    }
  }
  ASSERT_EQ(static_cast<size_t>(p - blob.data()), blob.size());
  RecordProperty("records", n_records);
  RecordProperty("point_max_diff_mm", std::to_string(worst * 1e6) + "e-6");
  RecordProperty("tip_max_diff_mm", std::to_string(worst_tip * 1e6) + "e-6");
  EXPECT_LE(worst, 1e-3);
}

TEST(Bishop, StraightAndCircleAndBadInput) {
  std::vector<int32_t> zero(251, 0), k(251, 1 << 25);  // kappa = 1/32 /mm
  std::vector<fh::Vec3P> out(251);
  ASSERT_EQ(fh::integrate_bishop(zero.data(), zero.data(), 251, out.data()), fh::BishopStatus::kOk);
  EXPECT_EQ(out[250].x.raw, 250 * 65536);
  EXPECT_EQ(out[250].y.raw, 0);
  // A circle of radius 32 mm in the x-y plane: (R sin(s/R), R (1 - cos(s/R))).
  ASSERT_EQ(fh::integrate_bishop(k.data(), zero.data(), 251, out.data()), fh::BishopStatus::kOk);
  for (int i = 0; i < 251; i += 25) {
    const fh::Vec3P& q = out[static_cast<size_t>(i)];
    EXPECT_NEAR(q.x.raw / 65536.0, 32.0 * std::sin(i / 32.0), 2e-4) << i;
    EXPECT_NEAR(q.y.raw / 65536.0, 32.0 * (1.0 - std::cos(i / 32.0)), 2e-4) << i;
    EXPECT_EQ(q.z.raw, 0);
  }
  k[7] = (1 << 30) + 1;
  EXPECT_EQ(fh::integrate_bishop(k.data(), zero.data(), 251, out.data()),
            fh::BishopStatus::kCurvatureTooLarge);
  EXPECT_EQ(fh::integrate_bishop(k.data(), zero.data(), 0, out.data()),
            fh::BishopStatus::kTooFewSamples);
}

// Wavelengths (shape.bin) through the whole firmware shape stage, against the
// reference's points for the same records (bishop.bin, same order).
TEST(ShapeGolden, WavelengthsToPointsAgreeWithTheFloatReference) {
  const std::vector<uint8_t> shape = read_golden("shape.bin");
  const std::vector<uint8_t> bishop = read_golden("bishop.bin");
  const uint8_t* ps = shape.data() + 6;
  const uint8_t* pb = bishop.data() + 6;
  const int n_shape = get<uint16_t>(ps);
  const int n_bishop = get<uint16_t>(pb);
  ASSERT_EQ(n_shape, n_bishop);  // no reconstruction failed in the golden session
  auto ws = std::make_unique<fh::ShapeWorkspace>();
  double worst = 0.0;
  int filled = 0;
  for (int r = 0; r < n_shape; ++r) {
    (void)get<uint8_t>(ps);
    int32_t wl[fh::gen::kCores][fh::gen::kGratings];
    bool valid[fh::gen::kCores][fh::gen::kGratings];
    for (auto& core : wl) {
      for (int32_t& v : core) v = get<int32_t>(ps);
    }
    for (auto& core : valid) {
      for (bool& v : core) v = get<uint8_t>(ps) != 0;
    }
    ps += 3 * fh::gen::kGratings * 8 + fh::gen::kGratings;  // the per-grating answers
    (void)get<uint8_t>(pb);
    const int n = get<uint16_t>(pb);
    pb += 8 * n;  // the rounded curvature
    std::vector<double> want(static_cast<size_t>(3 * n));
    for (double& v : want) v = get<double>(pb);
    std::vector<fh::Vec3P> got(static_cast<size_t>(n));
    const fh::ShapeStatus st = fh::reconstruct_shape(wl, valid, got.data(), ws.get());
    ASSERT_EQ(st, fh::ShapeStatus::kOk) << fh::to_string(st);
    bool any_missing = false;
    for (int k = 0; k < fh::gen::kGratings; ++k) any_missing |= ws->gratings.missing[k];
    filled += any_missing ? 1 : 0;
    for (int i = 0; i < n; ++i) {
      const fh::Vec3P& q = got[static_cast<size_t>(i)];
      const double dx = q.x.raw / 65536.0 - want[static_cast<size_t>(3 * i)];
      const double dy = q.y.raw / 65536.0 - want[static_cast<size_t>(3 * i + 1)];
      const double dz = q.z.raw / 65536.0 - want[static_cast<size_t>(3 * i + 2)];
      worst = std::fmax(worst, std::sqrt(dx * dx + dy * dy + dz * dz));
    }
  }
  RecordProperty("point_max_diff_mm", std::to_string(worst * 1e6) + "e-6");
  RecordProperty("records_with_filled_gratings", filled);
  EXPECT_LE(worst, 1e-3);
  EXPECT_GT(filled, 0);  // the goldens include frames with lost peaks
}

}  // namespace
