// Q formats: rounding (nearest, ties away from zero) and saturation against exact
// arithmetic in long double / integers.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>

#include "numerics/fixed.hpp"

namespace {

long double exact_round(long double v) {  // nearest, ties away from zero
  return v >= 0 ? std::floor(v + 0.5L) : -std::floor(-v + 0.5L);
}

TEST(ShiftRound, MatchesExactRoundingIncludingTies) {
  std::mt19937_64 rng(1);
  for (int s = 0; s <= 40; ++s) {
    for (int i = 0; i < 2000; ++i) {
      const int64_t v = static_cast<int64_t>(rng() >> 2) * ((i & 1) ? -1 : 1);
      const long double want = exact_round(std::ldexp(static_cast<long double>(v), -s));
      EXPECT_EQ(static_cast<long double>(fh::shift_round(v, s)), want) << v << " >> " << s;
    }
  }
  EXPECT_EQ(fh::shift_round(3, 1), 2);    // 1.5 -> 2
  EXPECT_EQ(fh::shift_round(-3, 1), -2);  // -1.5 -> -2 (symmetric)
  EXPECT_EQ(fh::shift_round(-1, 1), -1);  // -0.5 -> -1
  EXPECT_EQ(fh::shift_round(std::numeric_limits<int64_t>::min() / 4, 3),
            std::numeric_limits<int64_t>::min() / 32);
}

TEST(ShiftRoundUp, MatchesExactRoundingWithTiesUp) {
  std::mt19937_64 rng(2);
  for (int s = 1; s <= 61; ++s) {
    for (int i = 0; i < 2000; ++i) {
      const int64_t v = static_cast<int64_t>(rng() >> 2) * ((i & 1) ? -1 : 1);  // |v| < 2^62
      const long double want = std::floor(std::ldexp(static_cast<long double>(v), -s) + 0.5L);
      EXPECT_EQ(static_cast<long double>(fh::shift_round_up(v, s)), want) << v << " >> " << s;
    }
  }
  EXPECT_EQ(fh::shift_round_up(3, 1), 2);    // 1.5 -> 2
  EXPECT_EQ(fh::shift_round_up(-3, 1), -1);  // -1.5 -> -1 (towards +infinity)
  EXPECT_EQ(fh::shift_round_up(-1, 1), 0);   // -0.5 -> 0
  EXPECT_EQ(fh::shift_round_up(-(int64_t{1} << 62) + 1, 61), -2);
}

TEST(Q, SaturatesInsteadOfWrapping) {
  using fh::Pos;
  EXPECT_EQ((Pos::max() + Pos::from_raw(1)).raw, Pos::max().raw);
  EXPECT_EQ((Pos::min() - Pos::from_raw(1)).raw, Pos::min().raw);
  EXPECT_EQ((-Pos::min()).raw, Pos::max().raw);
  EXPECT_EQ(Pos::from_int(40000).raw, Pos::max().raw);
  EXPECT_EQ(fh::Unit::from_int(1).raw, int32_t{1} << 30);
  EXPECT_EQ((fh::mul<16>(Pos::from_int(300), Pos::from_int(300))).raw, Pos::max().raw);
}

TEST(Q, ProductsAndConversionsRoundOnce) {
  std::mt19937 rng(2);
  std::uniform_int_distribution<int32_t> any(std::numeric_limits<int32_t>::min(),
                                             std::numeric_limits<int32_t>::max());
  for (int i = 0; i < 200000; ++i) {
    const fh::Pos a = fh::Pos::from_raw(any(rng) / 4);
    const fh::Unit u = fh::Unit::from_raw(any(rng));
    const fh::Pos p = fh::mul<16>(a, u);
    const long double want =
        exact_round(static_cast<long double>(a.raw) * u.raw / (1LL << 30));
    EXPECT_EQ(static_cast<long double>(p.raw), want);
    const fh::Q<20> c = a.as<20>();
    const long double cw = std::fmin(std::fmax(static_cast<long double>(a.raw) * 16.0L,
                                               -2147483648.0L), 2147483647.0L);
    EXPECT_EQ(static_cast<long double>(c.raw), cw);
    const fh::Q<8> d = a.as<8>();
    EXPECT_EQ(static_cast<long double>(d.raw), exact_round(a.raw / 256.0L));
  }
}

}  // namespace
