// sqrt, sincos and atan2 against double over their whole input ranges; no allocation.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <cstdint>
#include <limits>
#include <random>

#include "numerics/fixed_math.hpp"
#include "tests/no_heap.hpp"

namespace {

std::string sci(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3e", v);
  return buf;
}

constexpr double kUnitLsb = 1.0 / (1 << 30);
constexpr double kAngleLsb = 1.0 / (1 << 28);

bool is_floor_sqrt(uint64_t n, uint64_t r) {
  if (r > 0xFFFFFFFFULL || r * r > n) return false;
  return r == 0xFFFFFFFFULL || (r + 1) * (r + 1) > n;
}

TEST(Rsqrt64, RelativeErrorBelowTwoToTheMinus29) {
  double worst = 0.0;
  const auto check = [&worst](uint64_t n) {
    const fh::Rsqrt r = fh::rsqrt64(n);
    ASSERT_GE(r.m, 1U << 30);
    ASSERT_LE(r.m, 1U << 31);
    const double got = std::ldexp(static_cast<double>(r.m), -r.e);
    const double want = static_cast<double>(1.0L / std::sqrt(static_cast<long double>(n)));
    worst = std::fmax(worst, std::fabs(got - want) / want);
  };
  for (uint64_t n = 1; n < (1U << 16); ++n) check(n);
  std::mt19937_64 rng(5);
  for (int i = 0; i < 200000; ++i) check((rng() >> (rng() % 64)) | 1U);
  for (int k = 0; k < 64; ++k) {
    const uint64_t p = uint64_t{1} << k;
    check(p);
    check(p + (p - 1));  // just below the next power of two
  }
  check(~uint64_t{0});
  RecordProperty("relative_error_max", sci(worst));
  EXPECT_LT(worst, std::ldexp(1.0, -29));
  EXPECT_EQ(fh::rsqrt64(0).m, 0U);
}

TEST(Isqrt64, ExactEverywhere) {
  for (uint64_t n = 0; n < (1U << 20); ++n) ASSERT_TRUE(is_floor_sqrt(n, fh::isqrt64(n))) << n;
  std::mt19937_64 rng(3);
  for (int i = 0; i < 200000; ++i) {
    const uint64_t n = rng() >> (rng() % 64);
    ASSERT_TRUE(is_floor_sqrt(n, fh::isqrt64(n))) << n;
  }
  for (uint64_t r : {1ULL, 2ULL, 65535ULL, 65536ULL, 0xFFFFFFFFULL, 3037000499ULL}) {
    for (uint64_t n : {r * r - 1, r * r, r * r + 1}) {
      ASSERT_TRUE(is_floor_sqrt(n, fh::isqrt64(n))) << n;
    }
  }
  ASSERT_EQ(fh::isqrt64(std::numeric_limits<uint64_t>::max()), 0xFFFFFFFFU);
}

TEST(SqrtPos, WithinHalfAnLsb) {
  std::mt19937 rng(4);
  std::uniform_int_distribution<int32_t> pos(0, std::numeric_limits<int32_t>::max());
  for (int i = 0; i < 500000; ++i) {
    const int32_t raw = i < 1000 ? i : pos(rng);
    const double want = std::sqrt(raw / 65536.0) * 65536.0;
    const fh::Pos got = fh::sqrt(fh::Pos::from_raw(raw));
    ASSERT_LE(std::fabs(got.raw - want), 0.5 + 1e-9) << raw;
  }
  EXPECT_EQ(fh::sqrt(fh::Pos::from_raw(-5)).raw, 0);
}

TEST(SinCos, TwoLsbOverTheWholeAngleRange) {
  double worst_s = 0.0, worst_c = 0.0;
  // Every 64th raw value of Q3.28 (2^26 angles over [-8, 8) rad).
  for (int64_t raw = std::numeric_limits<int32_t>::min(); raw <= std::numeric_limits<int32_t>::max();
       raw += 64) {
    const double a = static_cast<double>(raw) * kAngleLsb;
    const fh::SinCos sc = fh::sincos(fh::Angle::from_raw(static_cast<int32_t>(raw)));
    worst_s = std::fmax(worst_s, std::fabs(sc.sin.raw * kUnitLsb - std::sin(a)));
    worst_c = std::fmax(worst_c, std::fabs(sc.cos.raw * kUnitLsb - std::cos(a)));
  }
  RecordProperty("sin_max_error", sci(worst_s));
  RecordProperty("cos_max_error", sci(worst_c));
  EXPECT_LE(worst_s, 2.0 * kUnitLsb) << worst_s;
  EXPECT_LE(worst_c, 2.0 * kUnitLsb) << worst_c;
}

TEST(Atan2, TwoLsbForAllScalesAndOctants) {
  double worst = 0.0;
  std::mt19937 rng(5);
  std::uniform_int_distribution<int32_t> any(std::numeric_limits<int32_t>::min(),
                                             std::numeric_limits<int32_t>::max());
  auto check = [&](int32_t y, int32_t x) {
    const double got = fh::atan2(y, x).raw * kAngleLsb;
    const double err = std::fabs(got - std::atan2(static_cast<double>(y), static_cast<double>(x)));
    worst = std::fmax(worst, err);
  };
  for (int i = 0; i < 1000000; ++i) check(any(rng), any(rng));
  for (int k = 0; k < 100000; ++k) {  // circles of every scale: all angles densely
    const double a = -M_PI + 2.0 * M_PI * k / 100000.0;
    for (double radius : {3.0, 1000.0, 1.0e6, 2.0e9}) {
      check(static_cast<int32_t>(std::lround(radius * std::sin(a))),
            static_cast<int32_t>(std::lround(radius * std::cos(a))));
    }
  }
  const int32_t lo = std::numeric_limits<int32_t>::min();
  const int32_t hi = std::numeric_limits<int32_t>::max();
  for (int32_t y : {lo, -1, 0, 1, hi}) {
    for (int32_t x : {lo, -1, 0, 1, hi}) {
      if (x != 0 || y != 0) check(y, x);
    }
  }
  RecordProperty("atan2_max_error", sci(worst));
  EXPECT_LE(worst, 2.0 * kAngleLsb) << worst;
  EXPECT_EQ(fh::atan2(0, 0).raw, 0);
}

TEST(NoHeap, KernelsDoNotAllocate) {
  const unsigned long before = fh::test::g_allocations;
  int64_t sink = 0;
  for (int32_t i = 1; i < 1000; ++i) {
    sink += fh::isqrt64(static_cast<uint64_t>(i) * 977U);
    sink += fh::sqrt(fh::Pos::from_raw(i * 4099)).raw;
    sink += fh::sincos(fh::Angle::from_raw(i * 1234567)).cos.raw;
    sink += fh::atan2(i, 1000 - i).raw;
  }
  EXPECT_EQ(fh::test::g_allocations, before);
  EXPECT_NE(sink, 0);
}

}  // namespace
