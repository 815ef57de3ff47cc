// Per-grating curvature against the float reference on the same (rounded)
// wavelengths: golden vectors from tools/goldens/make_goldens.py.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <cstring>
#include <string>
#include <vector>

#include "shape/fill.hpp"
#include "shape/grating_curvature.hpp"
#include "tests/golden_io.hpp"
#include "tests/no_heap.hpp"

namespace {

using fh::test::get;
using fh::test::read_golden;

namespace gen = fh::gen;

TEST(ShapeGolden, GratingCurvatureAgreesWithTheFloatReference) {
  const std::vector<uint8_t> blob = read_golden("shape.bin");
  ASSERT_GE(blob.size(), 8U);
  ASSERT_EQ(std::memcmp(blob.data(), "FHGS", 4), 0);
  const uint8_t* p = blob.data() + 4;
  ASSERT_EQ(get<uint16_t>(p), 1);
  const int n = get<uint16_t>(p);
  double worst_k = 0.0, worst_common = 0.0;
  int missing_seen = 0;
  for (int r = 0; r < n; ++r) {
    (void)get<uint8_t>(p);  // digit
    int32_t wl[gen::kCores][gen::kGratings];
    bool valid[gen::kCores][gen::kGratings];
    for (auto& core : wl) {
      for (int32_t& v : core) v = get<int32_t>(p);
    }
    for (auto& core : valid) {
      for (bool& v : core) v = get<uint8_t>(p) != 0;
    }
    double want[3][gen::kGratings];
    for (auto& row : want) {
      for (double& v : row) v = get<double>(p);
    }
    bool want_missing[gen::kGratings];
    for (bool& v : want_missing) v = get<uint8_t>(p) != 0;
    fh::GratingCurvature got{};
    const unsigned long before = fh::test::g_allocations;
    fh::grating_curvature(wl, valid, &got);
    ASSERT_EQ(fh::test::g_allocations, before);
    for (int k = 0; k < gen::kGratings; ++k) {
      ASSERT_EQ(got.missing[k], want_missing[k]) << "record " << r << " grating " << k;
      if (got.missing[k]) {
        ++missing_seen;
        continue;
      }
      const double lsb = 1.0 / 1073741824.0;
      worst_common = std::fmax(worst_common, std::fabs(got.common[k] * lsb - want[0][k]));
      worst_k = std::fmax(worst_k, std::fabs(got.k1[k] * lsb - want[1][k]));
      worst_k = std::fmax(worst_k, std::fabs(got.k2[k] * lsb - want[2][k]));
    }
  }
  ASSERT_EQ(static_cast<size_t>(p - blob.data()), blob.size());
  RecordProperty("curvature_max_diff_per_mm", std::to_string(worst_k * 1e9) + "e-9");
  RecordProperty("common_max_diff", std::to_string(worst_common * 1e9) + "e-9");
  RecordProperty("missing_gratings", missing_seen);
  EXPECT_LE(worst_k, 2e-9);  // 2 LSB of Q1.30: table rounding + the final shift
  EXPECT_LE(worst_common, 2e-9);
}

TEST(Shape, OutOfRangeShiftsAreMissing) {
  int32_t wl[gen::kCores][gen::kGratings];
  bool valid[gen::kCores][gen::kGratings];
  for (int c = 0; c < gen::kCores; ++c) {
    for (int k = 0; k < gen::kGratings; ++k) {
      wl[c][k] = gen::kNominal[k];
      valid[c][k] = true;
    }
  }
  wl[1][4] = gen::kNominal[4] + (1 << 25);  // 131 nm away: another fiber's peak
  valid[2][9] = false;
  wl[0][0] = 0;  // an all-zero reading
  fh::GratingCurvature got{};
  fh::grating_curvature(wl, valid, &got);
  for (int k = 0; k < gen::kGratings; ++k) {
    EXPECT_EQ(got.missing[k], k == 4 || k == 9 || k == 0) << k;
    if (!got.missing[k]) {
      EXPECT_EQ(got.k1[k], 0);
    }
  }
}

TEST(Fill, ReproducesCubicsAndNeedsFourKnots) {
  // A not-a-knot spline through samples of a cubic is that cubic.
  auto cubic = [](double s) { return 2e6 + 3e4 * s - 250.0 * s * s + 0.8 * s * s * s; };
  bool missing[fh::gen::kGratings] = {};
  int32_t values[fh::gen::kGratings];
  for (int k = 0; k < fh::gen::kGratings; ++k) {
    values[k] = static_cast<int32_t>(std::lround(cubic(fh::gen::kGratingMm[k])));
  }
  for (int k : {0, 3, 4, 5, 11, 19, 25}) missing[k] = true;
  ASSERT_TRUE(fh::fill_missing(missing, values));
  for (int k : {0, 3, 4, 5, 11, 19, 25}) {
    EXPECT_NEAR(values[k], cubic(fh::gen::kGratingMm[k]), 2.0) << k;
  }
  bool most[fh::gen::kGratings];
  for (bool& m : most) m = true;
  most[0] = most[10] = most[20] = false;
  EXPECT_FALSE(fh::fill_missing(most, values));
}

}  // namespace
