#include "shape/bishop.hpp"

#include "shape/bishop_kernel.hpp"

namespace fh {
namespace {

// round(a b / 2^32) (ties up) and acc + round(a b / 2^32): the Cortex-M4's
// SMMULR and SMMLAR, one instruction each, where a 64-bit product rounded to
// 32 bits costs five. Elsewhere the same integers in C (the board's and
// x86's outputs are compared bit for bit). Callers keep every result within
// int32 (the formats below).
int32_t mulhr(int32_t a, int32_t b) {
#if defined(__ARM_FEATURE_DSP)
  int32_t r;
  asm("smmulr %0, %1, %2" : "=r"(r) : "r"(a), "r"(b));
  return r;
#else
  const uint64_t v = static_cast<uint64_t>(int64_t{a} * b) + (uint64_t{1} << 31);
  return static_cast<int32_t>(static_cast<uint32_t>(v >> 32));
#endif
}

// x, hidden from the optimiser: a product with it stays one 32 x 32 -> 64
// multiply (SMLAL) instead of a 64-bit one GCC picks when it knows x's range.
// The empty asm emits no instruction.
int32_t opaque(int32_t x) {
  asm("" : "+r"(x));
  return x;
}

int32_t mlahr(int32_t acc, int32_t a, int32_t b) {
#if defined(__ARM_FEATURE_DSP)
  int32_t r;
  asm("smmlar %0, %1, %2, %3" : "=r"(r) : "r"(a), "r"(b), "r"(acc));
  return r;
#else
  return acc + mulhr(a, b);
#endif
}

// The firmware's policy for bishop_kernel.hpp. Each (sub)step's rotation
// vector c' has components below 2^-4 (FixedBishop::split), so every quantity
// has a format in which each product is one high-word multiply:
//   frame entries T, N1, N2 Q30; c' Q34; K = c' . N Q32;
//   a = sin t / t Q30, b = (1 - cos t) / t^2 Q28, b t^2 Q32, a c' Q32, b c' Q30;
//   T' = T + a K - b t^2 T and N' = N - a c T - b c K: products Q62 -> Q30;
//   chord a T + b K: Q60 -> Q28 mm; positions int64 at 2^-32 mm.
// Rounding steps are 2^-31 per frame product (as the int64 sums' were) and
// 2^-29 mm per chord, far below the Q8.23 points' 1.2e-7 mm.
struct FixedBishop {
  using Curv = int32_t;  // Q1.30 /mm
  using C = int32_t;     // Q0.31 /mm: k_i + k_{i+1}, the exact mean
  using R = int32_t;
  using P = int64_t;
  using Point = Vec3P;
  struct Split {
    int32_t c1, c2;  // Q34, the rotation vector of one substep
    int n;           // substeps, 1 .. 16
    int32_t h;       // the chord's weight in p: 2^4 / n (Q28 -> 2^-32 mm)
  };
  int frac_bits;
  R one() const { return int32_t{1} << 30; }
  C mean(Curv x, Curv y) const { return x + y; }  // |x|, |y| < 2^30
  // A step of curvature c over 1 mm is n steps of c over 1/n mm, exactly.
  // n = 2^j is the least with |c_i| / n < 2^-4 (1 unless a bend radius is
  // under 16 mm; |c| < 1 needs at most 16).
  Split split(C c1, C c2) const {
    const uint32_t m1 = c1 < 0 ? 0U - static_cast<uint32_t>(c1) : static_cast<uint32_t>(c1);
    const uint32_t m2 = c2 < 0 ? 0U - static_cast<uint32_t>(c2) : static_cast<uint32_t>(c2);
    const uint32_t mx = m1 > m2 ? m1 : m2;
    if (mx < (uint32_t{1} << 27)) return {c1 * 8, c2 * 8, 1, 16};
    int j = 1;
    while (j < 4 && mx >= (uint32_t{1} << (27 + j))) ++j;
    if (j == 4) {  // |c| >= 1/2 /mm: one bit of c' rounded
      return {static_cast<int32_t>(shift_round_up(c1, 1)),
              static_cast<int32_t>(shift_round_up(c2, 1)), 16, 1};
    }
    return {c1 * (8 >> j), c2 * (8 >> j), 1 << j, 16 >> j};
  }
  // a, b and b t^2 from t^2 = |c'|^2 < 2^-7 (Q36): three terms of each series.
  // The first one left out, t^6 / 7! < 2^-33, enters a step times |K| = t.
  void arc(R c1, R c2, R* a, R* b, R* bt2) const {
    const int32_t t2 = mlahr(mulhr(c1, c1), c2, c2);
    const int32_t v = mulhr(t2, 34953) - 11184811;  // 1/5! in Q22, 1/3! in Q26: Q26
    const int32_t w = mulhr(t2, 1456) - 699051;     // 1/6! in Q20, 1/4! in Q24: Q24
    *a = mulhr(t2, v) + (int32_t{1} << 30);
    *b = mulhr(t2, w) + (int32_t{1} << 27);
    *bt2 = mulhr(*b, t2);
  }
  R neg(R x) const { return -x; }
  R scale(R x, R c) const { return mulhr(x, c); }
  R dot2(R c1, R x1, R c2, R x2) const { return mlahr(mulhr(c1, x1), c2, x2); }
  R mac(R x, R a0, R b0, R a1, R b1) const { return mlahr(mlahr(x, a0, b0), a1, b1); }
  P step(int32_t h, R a0, R b0, R a1, R b1) const {
    return int64_t{mlahr(mulhr(a0, b0), a1, b1)} * opaque(h);
  }
  Vec3P point(const P (&p)[3]) const {
    const int s = 32 - frac_bits;
    return {Pos{saturate32(shift_round_up(p[0], s))}, Pos{saturate32(shift_round_up(p[1], s))},
            Pos{saturate32(shift_round_up(p[2], s))}};
  }
};

// The same for points of F fraction bits that the caller knows to fit: a
// point's rounding is then a fixed shift and no saturation (a third of the
// instructions). A step's chord is at most 1 mm (its arc's length; the frame
// stays within 1e-6 of unit length), so n samples stay within n - 1 + 1e-3 mm
// of the origin.
template <int F>
struct FixedBishopFits : FixedBishop {
  static int32_t coordinate(P p) { return static_cast<int32_t>(shift_round_up(p, 32 - F)); }
  Vec3P point(const P (&p)[3]) const {
    return {Pos{coordinate(p[0])}, Pos{coordinate(p[1])}, Pos{coordinate(p[2])}};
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
  integrate_bishop_bounded(k1, k2, n, points, frac_bits);
  return BishopStatus::kOk;
}

void integrate_bishop_bounded(const int32_t* k1, const int32_t* k2, int n, Vec3P* points,
                              int frac_bits) {
  if (frac_bits == 23 && n <= 256) {  // the pipeline's points: within +-256 mm
    integrate_bishop_t(FixedBishopFits<23>{{23}}, k1, k2, n, points);
  } else {
    integrate_bishop_t(FixedBishop{frac_bits}, k1, k2, n, points);
  }
}

}  // namespace fh
