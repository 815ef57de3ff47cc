#include "shape/bishop.hpp"

#include "shape/bishop_kernel.hpp"

namespace fh {
namespace {

constexpr int64_t kOne = int64_t{1} << 30;

int64_t mul30(int64_t a, int64_t b) { return shift_round(a * b, 30); }

// a = sin t / t and b = (1 - cos t) / t^2 from t2 = t^2 (Q1.30), Horner in t2.
void arc_coefficients(int64_t t2, int64_t* a, int64_t* b) {
  // 1/3!, 1/5!, 1/7!, 1/9! and 1/4!, 1/6!, 1/8!, 1/10! in Q1.30.
  constexpr int64_t ka[] = {kOne, -178956971, 8947849, -213044, 2959};
  constexpr int64_t kb[] = {536870912, -44739243, 1491308, -26631, 296};
  int64_t sa = ka[4];
  int64_t sb = kb[4];
  for (int i = 3; i >= 0; --i) {
    sa = mul30(sa, t2) + ka[i];
    sb = mul30(sb, t2) + kb[i];
  }
  *a = sa;
  *b = sb;
}

// The firmware's policy for bishop_kernel.hpp: frames Q1.30, positions
// accumulated in int64 at 2^-32 mm, points rounded to frac_bits.
struct FixedBishop {
  using Curv = int32_t;  // Q1.30 /mm
  using R = int64_t;
  using Point = Vec3P;
  int frac_bits;
  R one() const { return kOne; }
  R r(Curv k) const { return k; }
  R half_sum(R x, R y) const { return shift_round(x + y, 1); }
  R mul(R x, R y) const { return mul30(x, y); }
  void arc(R t2, R* a, R* b) const { arc_coefficients(t2, a, b); }
  R dot(R a0, R b0, R a1, R b1, R a2, R b2) const {
    return shift_round(a0 * b0 + a1 * b1 + a2 * b2, 30);
  }
  R step(R a0, R b0, R a1, R b1, R a2, R b2) const {  // Q60 -> 2^-32 mm
    return shift_round(a0 * b0 + a1 * b1 + a2 * b2, 28);
  }
  Vec3P point(const R (&p)[3]) const {
    const int s = 32 - frac_bits;
    return {Pos{saturate32(shift_round(p[0], s))}, Pos{saturate32(shift_round(p[1], s))},
            Pos{saturate32(shift_round(p[2], s))}};
  }
};

}  // namespace

BishopStatus integrate_bishop(const int32_t* k1, const int32_t* k2, int n, Vec3P* points,
                              int frac_bits) {
  if (frac_bits < 16 || frac_bits > 24) return BishopStatus::kBadFormat;
  if (n < 1) return BishopStatus::kTooFewSamples;
  if (n > kMaxShapeSamples) return BishopStatus::kTooManySamples;
  for (int i = 0; i < kMaxShapeSamples; ++i) {
    if (i >= n) break;
    if (k1[i] > kMaxBishopCurvatureQ30 || k1[i] < -kMaxBishopCurvatureQ30 ||
        k2[i] > kMaxBishopCurvatureQ30 || k2[i] < -kMaxBishopCurvatureQ30) {
      return BishopStatus::kCurvatureTooLarge;
    }
  }
  integrate_bishop_t(FixedBishop{frac_bits}, k1, k2, n, points);
  return BishopStatus::kOk;
}

}  // namespace fh
