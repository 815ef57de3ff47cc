#include "registration/upsample.hpp"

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
  const uint64_t uc = static_cast<uint64_t>(c);
  const uint64_t r = (mag >> 30) * uc + (((mag & ((uint64_t{1} << 30) - 1)) * uc +
                                          (uint64_t{1} << 29)) >> 30);
  return static_cast<int64_t>((r ^ neg) - neg);
}
static_assert(mul_q30(-(int64_t{3} << 29), int64_t{1} << 29) == shift_round(-(int64_t{3} << 58), 30),
              "mul_q30 rounds as shift_round");

// Second derivatives M (scaled by 2^kExtra) of one coordinate; d_i = 6 (y_{i-1} - 2 y_i + y_{i+1}).
void second_derivatives(const Vec3P* p, int n, int axis, int64_t* mm) {
  int64_t d[kMaxSplineKnots];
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
    int64_t dp[kMaxSplineKnots];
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
  const int64_t den = 6 * m2 * m * (int64_t{1} << (kExtra - extra_bits));
  const int64_t knot_scale = int64_t{1} << extra_bits;
  for (int a = 0; a < 3; ++a) {
    int64_t mm[kMaxSplineKnots];
    second_derivatives(points, n, a, mm);
    for (int i = 0; i < kMaxSplineKnots - 1; ++i) {
      if (i >= n - 1) break;
      if (first >= 0 && ((i + 1) * m < first || i * m > last)) continue;  // outside the range
      const int64_t y0 = component(points[i], a);
      const int64_t y1 = component(points[i + 1], a);
      set_component(&out[i * m], a, saturate32(y0 * knot_scale));
      for (int k = 1; k < kMaxMultiplier; ++k) {
        if (k >= m) break;
        const int64_t r = m - k;  // S(i + k/m) * 6 m^3 = 6 m^2 ((m-k) y0 + k y1)
        const int64_t num = 6 * m2 * (r * y0 + k * y1) * (int64_t{1} << kExtra) +
                            (r * r * r - r * m2) * mm[i] + (int64_t{k} * k * k - k * m2) * mm[i + 1];
        set_component(&out[i * m + k], a, saturate32(div_round(num, den)));
      }
    }
    set_component(&out[(n - 1) * m], a, saturate32(int64_t{component(points[n - 1], a)} * knot_scale));
  }
  return UpsampleStatus::kOk;
}

}  // namespace fh
