// Bishop integration against the float reference on the same (rounded)
// curvature samples: golden vectors from tools/goldens/make_goldens.py.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "shape/bishop.hpp"
#include "shape/reconstruct.hpp"
#include "tests/float_policies.hpp"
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
  // The same integration source over floating-point policies (float_policies.hpp).
  double double_vs_reference = 0.0, fine_vs_double = 0.0, float_vs_reference = 0.0;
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
    std::vector<fh::Vec3P> fine(static_cast<size_t>(n));  // Q8.23, as the pipeline's
    ASSERT_EQ(fh::integrate_bishop(k1.data(), k2.data(), n, fine.data(), 23), fh::BishopStatus::kOk);
    std::vector<double> k1d(static_cast<size_t>(n)), k2d(static_cast<size_t>(n));
    std::vector<float> k1f(static_cast<size_t>(n)), k2f(static_cast<size_t>(n));
    for (size_t i = 0; i < k1.size(); ++i) {
      k1d[i] = std::ldexp(k1[i], -30);
      k2d[i] = std::ldexp(k2[i], -30);
      k1f[i] = static_cast<float>(k1d[i]);
      k2f[i] = static_cast<float>(k2d[i]);
    }
    static fh::test::FloatBishop<double>::Point pd[fh::kMaxShapeSamples];
    static fh::test::FloatBishop<float>::Point pf[fh::kMaxShapeSamples];
    ASSERT_LE(n, fh::kMaxShapeSamples);
    fh::integrate_bishop_t(fh::test::FloatBishop<double>{}, k1d.data(), k2d.data(), n, pd);
    fh::integrate_bishop_t(fh::test::FloatBishop<float>{}, k1f.data(), k2f.data(), n, pf);
    for (size_t i = 0; i < static_cast<size_t>(n); ++i) {
      const double* w = &want[3 * i];
      const double d[3] = {pd[i].x, pd[i].y, pd[i].z};
      const double f[3] = {static_cast<double>(pf[i].x), static_cast<double>(pf[i].y),
                           static_cast<double>(pf[i].z)};
      const double q[3] = {std::ldexp(fine[i].x.raw, -23), std::ldexp(fine[i].y.raw, -23),
                           std::ldexp(fine[i].z.raw, -23)};
      double_vs_reference = std::fmax(double_vs_reference,
                                      std::hypot(d[0] - w[0], d[1] - w[1], d[2] - w[2]));
      fine_vs_double = std::fmax(fine_vs_double, std::hypot(q[0] - d[0], q[1] - d[1], q[2] - d[2]));
      float_vs_reference = std::fmax(float_vs_reference,
                                     std::hypot(f[0] - w[0], f[1] - w[1], f[2] - w[2]));
    }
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
  RecordProperty("double_policy_vs_reference_mm", std::to_string(double_vs_reference));
  RecordProperty("fixed_q23_vs_double_policy_mm", std::to_string(fine_vs_double));
  RecordProperty("float_policy_vs_reference_mm", std::to_string(float_vs_reference));
  std::printf("Bishop policies over %d fibers: double vs reference %.1e mm, fixed (Q8.23) vs "
              "double %.1e mm, float vs reference %.1e mm\n",
              n_records, double_vs_reference, fine_vs_double, float_vs_reference);
  EXPECT_LE(double_vs_reference, 1e-9);  // the algorithm is the reference's
  EXPECT_LE(fine_vs_double, 1e-4);       // what fixed point costs
  EXPECT_LE(float_vs_reference, 1e-2);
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

// Bends tighter than 16 mm radius are integrated in 2..16 substeps per sample
// (every one with its own formats' bounds); each is still a circle, in any
// plane, against the analytic one (points Q8.23).
TEST(Bishop, TightCirclesAgreeWithTheAnalyticCircle) {
  constexpr int n = 251;
  std::vector<fh::Vec3P> out(n);
  std::vector<int32_t> ka(n), kb(n);
  for (double kappa : {0.05, 0.1, 0.2, 0.4, 0.9}) {
    for (double phi : {0.0, 0.7, 2.0}) {  // the bend's direction in the N1-N2 plane
      const int32_t k1 = static_cast<int32_t>(std::lround(std::ldexp(kappa * std::cos(phi), 30)));
      const int32_t k2 = static_cast<int32_t>(std::lround(std::ldexp(kappa * std::sin(phi), 30)));
      std::fill(ka.begin(), ka.end(), k1);
      std::fill(kb.begin(), kb.end(), k2);
      ASSERT_EQ(fh::integrate_bishop(ka.data(), kb.data(), n, out.data(), 23),
                fh::BishopStatus::kOk);
      const double k = std::hypot(std::ldexp(k1, -30), std::ldexp(k2, -30));
      const double c = std::ldexp(k1, -30) / k, sn = std::ldexp(k2, -30) / k;
      double worst = 0.0;
      for (int i = 0; i < n; ++i) {
        const double along = std::sin(k * i) / k, off = (1.0 - std::cos(k * i)) / k;
        const fh::Vec3P& q = out[static_cast<size_t>(i)];
        worst = std::fmax(worst, std::hypot(std::ldexp(q.x.raw, -23) - along,
                                            std::ldexp(q.y.raw, -23) - off * c,
                                            std::ldexp(q.z.raw, -23) - off * sn));
      }
      EXPECT_LE(worst, 2e-6) << "kappa " << kappa << " phi " << phi;
    }
  }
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
  int64_t worst_k_lsb[2] = {0, 0};  // all gratings read, some filled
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
    ASSERT_EQ(n, fh::gen::kShapePoints);
    std::vector<int32_t> want_k(static_cast<size_t>(2 * n));  // the reference's, rounded
    for (int32_t& v : want_k) v = get<int32_t>(pb);
    std::vector<double> want(static_cast<size_t>(3 * n));
    for (double& v : want) v = get<double>(pb);
    std::vector<fh::Vec3P> got(static_cast<size_t>(n));
    const fh::ShapeStatus st = fh::reconstruct_shape(wl, valid, got.data(), ws.get());
    ASSERT_EQ(st, fh::ShapeStatus::kOk) << fh::to_string(st);
    bool any_missing = false;
    for (int k = 0; k < fh::gen::kGratings; ++k) any_missing |= ws->gratings.missing[k];
    filled += any_missing ? 1 : 0;
    int64_t& worst_k = worst_k_lsb[any_missing ? 1 : 0];
    for (int i = 0; i < n; ++i) {  // the 1 mm spline (and the fill), in LSB of Q1.30
      worst_k = std::max(worst_k, std::abs(int64_t{ws->k1[i]} - want_k[static_cast<size_t>(i)]));
      worst_k = std::max(worst_k, std::abs(int64_t{ws->k2[i]} - want_k[static_cast<size_t>(n + i)]));
    }
    for (int i = 0; i < n; ++i) {
      const fh::Vec3P& q = got[static_cast<size_t>(i)];
      const double dx = q.x.raw / 65536.0 - want[static_cast<size_t>(3 * i)];
      const double dy = q.y.raw / 65536.0 - want[static_cast<size_t>(3 * i + 1)];
      const double dz = q.z.raw / 65536.0 - want[static_cast<size_t>(3 * i + 2)];
      worst = std::fmax(worst, std::sqrt(dx * dx + dy * dy + dz * dz));
    }
  }
  RecordProperty("point_max_diff_mm", std::to_string(worst * 1e6) + "e-6");
  RecordProperty("curvature_max_diff_lsb", std::to_string(worst_k_lsb[0]));
  RecordProperty("filled_curvature_max_diff_lsb", std::to_string(worst_k_lsb[1]));
  RecordProperty("records_with_filled_gratings", filled);
  EXPECT_LE(worst, 1e-3);
  EXPECT_LE(worst_k_lsb[0], 4);  // the rounded tables and sweep: a few 2^-30 /mm
  EXPECT_LE(worst_k_lsb[1], 64);  // and the fill's rounding, extrapolated
  EXPECT_GT(filled, 0);  // the goldens include frames with lost peaks
}

}  // namespace
