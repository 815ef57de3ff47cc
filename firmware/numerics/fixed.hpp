// Fixed-point scalars with an explicit Q format, defined rounding and saturation.
//
// Q<F> holds a value v as the int32 raw = round(v * 2^F). Conversions between
// formats and products round to nearest, ties away from zero; every result
// that would leave int32 saturates to INT32_MIN / INT32_MAX (no wrap, no UB:
// intermediates are int64, and right shifts of negative values are done on
// magnitudes). Quantities and their formats (DESIGN.md, firmware rules):
//   Pos  = Q<16>  positions in mm (Q15.16, +-32768 mm, 1.5e-5 mm)
//   Unit = Q<30>  unit-vector components, rotation entries, sin/cos (Q1.30)
//   Angle= Q<28>  angles in rad (Q3.28, +-8 rad)
#pragma once

#include <cstdint>
#include <limits>

namespace fh {

constexpr int32_t saturate32(int64_t v) {
  if (v > std::numeric_limits<int32_t>::max()) return std::numeric_limits<int32_t>::max();
  if (v < std::numeric_limits<int32_t>::min()) return std::numeric_limits<int32_t>::min();
  return static_cast<int32_t>(v);
}

// v / 2^s rounded to nearest, ties away from zero; s in [0, 62]. |v| must be
// below 2^63 - 2^61 (true for any product of two int32 values).
constexpr int64_t shift_round(int64_t v, int s) {
  if (s == 0) return v;
  // Branch free on the sign (it is unpredictable in the kernels): with m all
  // ones for v < 0, (x ^ m) - m negates in unsigned arithmetic, so |v| and the
  // signed result are exact for every v, INT64_MIN included.
  const uint64_t half = uint64_t{1} << (s - 1);
  const uint64_t m = v < 0 ? ~uint64_t{0} : 0;
  const uint64_t mag = (static_cast<uint64_t>(v) ^ m) - m;
  const uint64_t r = (mag + half) >> s;
  return static_cast<int64_t>((r ^ m) - m);
}

// v / 2^s rounded to nearest, ties towards +infinity (floor(v / 2^s + 1/2));
// s in [1, 61], |v| < 2^62. Where a tie's direction does not matter this is
// cheaper than shift_round: v + 2^62 is never negative, so on a 32-bit core it
// is a 64-bit add and shift without sign handling.
constexpr int64_t shift_round_up(int64_t v, int s) {
  const uint64_t biased =
      static_cast<uint64_t>(v) + (uint64_t{1} << 62) + (uint64_t{1} << (s - 1));
  return static_cast<int64_t>(biased >> s) - (int64_t{1} << (62 - s));
}

constexpr int64_t abs64(int64_t v) { return v < 0 ? -v : v; }

// num / den rounded to nearest, ties away from zero; den > 0.
constexpr int64_t div_round(int64_t num, int64_t den) {
  return num >= 0 ? (num + den / 2) / den : -((-num + den / 2) / den);
}

template <int F>
struct Q {
  static_assert(F >= 0 && F <= 31, "Q format needs 0..31 fraction bits");
  static constexpr int frac_bits = F;
  int32_t raw = 0;

  static constexpr Q from_raw(int32_t r) { return Q{r}; }
  static constexpr Q from_int(int32_t i) {
    return Q{saturate32(static_cast<int64_t>(i) * (int64_t{1} << F))};
  }
  static constexpr Q max() { return Q{std::numeric_limits<int32_t>::max()}; }
  static constexpr Q min() { return Q{std::numeric_limits<int32_t>::min()}; }

  // Convert to another format (rounded, saturated).
  template <int G>
  constexpr Q<G> as() const {
    if constexpr (G >= F) {
      return Q<G>{saturate32(static_cast<int64_t>(raw) * (int64_t{1} << (G - F)))};
    } else {
      return Q<G>{saturate32(shift_round(raw, F - G))};
    }
  }
};

template <int F>
constexpr Q<F> operator+(Q<F> a, Q<F> b) {
  return Q<F>{saturate32(int64_t{a.raw} + b.raw)};
}
template <int F>
constexpr Q<F> operator-(Q<F> a, Q<F> b) {
  return Q<F>{saturate32(int64_t{a.raw} - b.raw)};
}
template <int F>
constexpr Q<F> operator-(Q<F> a) {
  return Q<F>{saturate32(-int64_t{a.raw})};
}
template <int F>
constexpr bool operator==(Q<F> a, Q<F> b) { return a.raw == b.raw; }
template <int F>
constexpr bool operator<(Q<F> a, Q<F> b) { return a.raw < b.raw; }

// Product of Q<A> and Q<B> in the format Q<R> (one rounding).
template <int R, int A, int B>
constexpr Q<R> mul(Q<A> a, Q<B> b) {
  const int64_t p = int64_t{a.raw} * b.raw;  // exact: |p| < 2^62
  constexpr int shift = A + B - R;
  if constexpr (shift >= 0) {
    return Q<R>{saturate32(shift_round(p, shift))};
  } else {
    static_assert(A + B - R > -32, "result format too fine");
    const int64_t lim = std::numeric_limits<int64_t>::max() >> (-shift);
    if (p > lim) return Q<R>::max();
    if (p < -lim) return Q<R>::min();
    return Q<R>{saturate32(p * (int64_t{1} << (-shift)))};
  }
}

using Pos = Q<16>;
using Unit = Q<30>;
using Angle = Q<28>;

}  // namespace fh
