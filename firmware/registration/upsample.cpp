#include "registration/upsample.hpp"

#include "numerics/fixed_math.hpp"

namespace fh {
namespace {

constexpr int kExtra = 10;  // fraction bits of the second derivatives beyond the points'
constexpr int64_t kOneQ30 = int64_t{1} << 30;

// The Thomas sweep's Q1.30 multipliers 1 / (4 - c[i-1]), c[1] = 0: the same
// for every coordinate and every fiber, so computed once, at compile time.
struct SweepMultipliers {
  int64_t c[kMaxSplineKnots];
};

constexpr SweepMultipliers make_sweep_multipliers() {
  SweepMultipliers m{};
  int64_t prev = 0;
  for (int i = 2; i < kMaxSplineKnots - 2; ++i) {
    m.c[i] = (kOneQ30 * kOneQ30) / (4 * kOneQ30 - prev);
    prev = m.c[i];
  }
  return m;
}

constexpr SweepMultipliers kSweep = make_sweep_multipliers();

// shift_round(v c, 30) for a Q1.30 multiplier 0 <= c < 2^30 without the
// product: |v| reaches 2^39 at Q8.23 inputs (a 4 mm second difference x 6 x
// 2^kExtra), so v c would overflow int64. |v| = hi 2^30 + lo, and hi c 2^30
// is a whole multiple of 2^30, so the rounding (half away from zero, on the
// magnitude) is exactly shift_round's.
constexpr int64_t mul_q30(int64_t v, int64_t c) {
  const uint64_t neg = v < 0 ? ~uint64_t{0} : 0;
  const uint64_t mag = (static_cast<uint64_t>(v) ^ neg) - neg;
  // Both factors of each product below 2^32 (|v| < 2^62): 32 x 32 -> 64 multiplies.
  const uint32_t uc = static_cast<uint32_t>(c);
  const uint64_t r = uint64_t{static_cast<uint32_t>(mag >> 30)} * uc +
                     ((uint64_t{static_cast<uint32_t>(mag & ((uint64_t{1} << 30) - 1))} * uc +
                       (uint64_t{1} << 29)) >> 30);
  return static_cast<int64_t>((r ^ neg) - neg);
}
static_assert(mul_q30(-(int64_t{3} << 29), int64_t{1} << 29) == shift_round(-(int64_t{3} << 58), 30),
              "mul_q30 rounds as shift_round");

// num / (d6 2^shift) rounded to nearest, ties away from zero (div_round's
// result): floor divisions nest, so the power of two goes first as a shift and
// the rest is one 64 / 32 division when the quotient fits 32 bits.
int64_t div_round_scaled(int64_t num, uint32_t d6, int shift) {
  const uint64_t neg = num < 0 ? ~uint64_t{0} : 0;
  const uint64_t mag = (static_cast<uint64_t>(num) ^ neg) - neg;
  const uint64_t t = (mag + ((uint64_t{d6} << shift) >> 1)) >> shift;
  const uint64_t q = (t >> 32) < d6 ? div64_32(t, d6) : t / d6;
  return static_cast<int64_t>((q ^ neg) - neg);
}

// Second derivatives M (scaled by 2^kExtra) of one coordinate; d_i = 6 (y_{i-1} - 2 y_i + y_{i+1}).
void second_derivatives(const Vec3P* p, int n, int axis, int64_t* mm, int64_t* d, int64_t* dp) {
  for (int i = 1; i < kMaxSplineKnots - 1; ++i) {
    if (i >= n - 1) break;
    d[i] = 6 * (int64_t{component(p[i - 1], axis)} - 2 * int64_t{component(p[i], axis)} +
                component(p[i + 1], axis)) * (int64_t{1} << kExtra);
  }
  mm[1] = div_round(d[1], 6);
  mm[n - 2] = div_round(d[n - 2], 6);
  if (n > 4) {
    // Interior rows i = 2 .. n-3: M_{i-1} + 4 M_i + M_{i+1} = d_i.
    const int64_t* cp = kSweep.c;
    int64_t prev_d = mm[1];
    for (int i = 2; i < kMaxSplineKnots - 2; ++i) {
      if (i > n - 3) break;
      int64_t rhs = d[i] - prev_d;
      if (i == n - 3) rhs -= mm[n - 2];
      dp[i] = mul_q30(rhs, cp[i]);
      prev_d = dp[i];
    }
    mm[n - 3] = dp[n - 3];
    for (int i = kMaxSplineKnots - 4; i >= 2; --i) {
      if (i > n - 4) continue;
      mm[i] = dp[i] - mul_q30(mm[i + 1], cp[i]);
    }
  }
  mm[0] = 2 * mm[1] - mm[2];
  mm[n - 1] = 2 * mm[n - 2] - mm[n - 3];
}

}  // namespace

UpsampleStatus upsample(const Vec3P* points, int n, int m, Vec3P* out, int extra_bits,
                        int first, int last, int in_frac_bits) {
  UpsampleScratch scratch;
  return upsample(points, n, m, out, &scratch, extra_bits, first, last, in_frac_bits);
}

UpsampleStatus upsample(const Vec3P* points, int n, int m, Vec3P* out, UpsampleScratch* scratch,
                        int extra_bits, int first, int last, int in_frac_bits) {
  if (m < 1 || m > kMaxMultiplier || extra_bits < 0 || extra_bits > 8) {
    return UpsampleStatus::kBadMultiplier;
  }
  if (in_frac_bits < 16 || in_frac_bits > 24) return UpsampleStatus::kBadMultiplier;
  const int64_t max_sd = kMaxSecondDifferenceRaw * (int64_t{1} << (in_frac_bits - 16));
  if (n < 4) return UpsampleStatus::kTooFewPoints;
  if (n > kMaxSplineKnots) return UpsampleStatus::kTooManyPoints;
  for (int i = 1; i < kMaxSplineKnots - 1; ++i) {
    if (i >= n - 1) break;
    for (int a = 0; a < 3; ++a) {
      const int64_t sd = int64_t{component(points[i - 1], a)} - 2 * int64_t{component(points[i], a)} +
                         component(points[i + 1], a);
      if (sd > max_sd || sd < -max_sd) {
        return UpsampleStatus::kOutOfRange;
      }
    }
  }
  const int64_t m2 = int64_t{m} * m;
  // S(i + k/m) 6 m^3 2^kExtra = 6 m^2 ((m-k) y0 + k y1) 2^kExtra + ((m-k)^3 - (m-k) m^2) M_i
  // + (k^3 - k m^2) M_{i+1}, over the denominator 6 m^3 2^(kExtra - extra_bits).
  const uint32_t d6 = static_cast<uint32_t>(6 * m2 * m);
  const int den_shift = kExtra - extra_bits;
  int32_t cy0[kMaxMultiplier], cy1[kMaxMultiplier];  // 6 m^2 k 2^kExtra < 2^22
  int32_t cm0[kMaxMultiplier], cm1[kMaxMultiplier];
  for (int k = 1; k < kMaxMultiplier; ++k) {
    if (k >= m) break;
    const int64_t r = m - k;
    cy0[k] = static_cast<int32_t>(6 * m2 * r * (int64_t{1} << kExtra));
    cy1[k] = static_cast<int32_t>(6 * m2 * k * (int64_t{1} << kExtra));
    cm0[k] = static_cast<int32_t>(r * r * r - r * m2);
    cm1[k] = static_cast<int32_t>(int64_t{k} * k * k - k * m2);
  }
  const int64_t knot_scale = int64_t{1} << extra_bits;
  for (int a = 0; a < 3; ++a) {
    second_derivatives(points, n, a, scratch->mm, scratch->d, scratch->dp);
    const int64_t* mm = scratch->mm;
    for (int i = 0; i < kMaxSplineKnots - 1; ++i) {
      if (i >= n - 1) break;
      if (first >= 0 && ((i + 1) * m < first || i * m > last)) continue;  // outside the range
      const int32_t y0 = component(points[i], a);
      const int32_t y1 = component(points[i + 1], a);
      set_component(&out[i * m], a, saturate32(y0 * knot_scale));
      for (int k = 1; k < kMaxMultiplier; ++k) {
        if (k >= m) break;
        const int64_t num = int64_t{cy0[k]} * y0 + int64_t{cy1[k]} * y1 + cm0[k] * mm[i] +
                            cm1[k] * mm[i + 1];
        set_component(&out[i * m + k], a, saturate32(div_round_scaled(num, d6, den_shift)));
      }
    }
    set_component(&out[(n - 1) * m], a, saturate32(int64_t{component(points[n - 1], a)} * knot_scale));
  }
  return UpsampleStatus::kOk;
}

}  // namespace fh
