// Interpolating cubic spline through points parametrised by index (not-a-knot
// ends, the reference's registration.kernels.upsample), sampled at u = i / m.
//
// Uniform knots make the not-a-knot rows solvable in closed form (6 M_1 = d_1,
// 6 M_{n-2} = d_{n-2}); the interior second derivatives come from a Thomas
// sweep with Q1.30 multipliers. Second derivatives carry 10 extra fraction
// bits; each sample is one exact int64 combination of two knots and two
// second derivatives, rounded once. Every m-th output is the input point.
#pragma once

#include <cstdint>

#include "numerics/kabsch.hpp"

namespace fh {

constexpr int kMaxSplineKnots = 256;  // a fiber: 251 samples 1 mm apart (kMaxFiberPoints)
constexpr int kMaxMultiplier = 8;
constexpr int kMaxUpsampled = (kMaxSplineKnots - 1) * kMaxMultiplier + 1;
// Largest second difference |p[i-1] - 2 p[i] + p[i+1]| accepted (raw): 4 mm,
// a bend of radius 0.25 mm at 1 mm spacing; beyond it the input is not a fiber.
constexpr int64_t kMaxSecondDifferenceRaw = int64_t{1} << 18;

enum class UpsampleStatus : uint8_t { kOk, kTooFewPoints, kTooManyPoints, kBadMultiplier,
                                      kOutOfRange };

// out must hold (n - 1) * m + 1 points. extra_bits (0..8): the output carries that many
// more fraction bits than the input (Q15.16 -> Q(15-e).(16+e)); the knots are exact.
// first/last (inclusive, upsampled indices): evaluate only the samples of the
// knot intervals that touch that range (-1/-1: all); others are left as they are.
// in_frac_bits (16..24): the input's fraction bits (scales the second-difference bound).
// Cost: one tridiagonal sweep per coordinate over all n knots, then per
// evaluated sample one int64 combination and one 64 / 32 division. This form
// keeps its 12 KB of scratch on the stack; the next takes it from the caller.
[[nodiscard]] UpsampleStatus upsample(const Vec3P* points, int n, int m, Vec3P* out,
                                      int extra_bits = 0, int first = -1, int last = -1,
                                      int in_frac_bits = 16);

struct UpsampleScratch {  // the sweep's right-hand sides and second derivatives
  int64_t d[kMaxSplineKnots];
  int64_t dp[kMaxSplineKnots];
  int64_t mm[kMaxSplineKnots];
};
[[nodiscard]] UpsampleStatus upsample(const Vec3P* points, int n, int m, Vec3P* out,
                                      UpsampleScratch* scratch, int extra_bits = 0,
                                      int first = -1, int last = -1, int in_frac_bits = 16);

}  // namespace fh
