// Square root, sine/cosine and atan2 in integer arithmetic only (no FPU, no tables
// beyond a few constants, every loop bounded). Error bounds, measured against
// double over the whole input range by tests/test_fixed_math.cpp:
//   isqrt64      exact floor(sqrt(n)) for every uint64
//   sqrt(Pos)    within 0.5 LSB of the exact root (rounded to nearest)
//   rsqrt64      relative error below 2^-29 (1.9e-9; 1.0e-9 measured) for every nonzero uint64
//   sincos       |error| <= 2 LSB of Q1.30 (1.9e-9) for every Q3.28 angle
//   atan2        |error| <= 2 LSB of Q3.28 (7.5e-9 rad) for every int32 pair but (0, 0)
#pragma once

#include <cstdint>

#include "numerics/fixed.hpp"

namespace fh {

// Leading zero bits of a nonzero 64-bit value (63 for 1); 64 for 0.
inline int clz64(uint64_t v) { return v == 0 ? 64 : __builtin_clzll(v); }

// floor(sqrt(v)) by bisection, for tables built at compile time (slow, exact).
constexpr uint64_t floor_sqrt_constexpr(uint64_t v) {
  uint64_t lo = 0, hi = (uint64_t{1} << 32) - 1;
  for (int k = 0; k < 34; ++k) {
    const uint64_t mid = lo + (hi - lo + 1) / 2;
    if (mid * mid <= v) {
      lo = mid;
    } else {
      hi = mid - 1;
    }
    if (lo == hi) break;
  }
  return lo;
}

// floor(sqrt(n)), exact. Newton from a power-of-two overestimate: at most
// 6 iterations plus one correction.
uint32_t isqrt64(uint64_t n);

// floor(n / d) for d > 0 and n < d 2^32 (the quotient fits 32 bits), exact:
// two 32-bit hardware divisions (Knuth D, 16-bit digits) instead of a
// 64-bit division (a library call of ~100 instructions on Cortex-M4).
uint32_t div64_32(uint64_t n, uint32_t d);

// floor(sqrt(n)), exactly isqrt64's results without a division: rsqrt64's
// estimate of the root (within 9), then exact steps on r^2 <= n < (r + 1)^2.
uint32_t isqrt64_nodiv(uint64_t n);

// 1 / sqrt(n) for n > 0 as m 2^-e (m in [2^30, 2^31]): a top-byte seed and
// three multiply-only Newton steps y <- y (3 - x y^2) / 2, no division.
// n = 0 gives {0, 0}.
struct Rsqrt {
  uint32_t m;
  int e;
};
Rsqrt rsqrt64(uint64_t n);

// sqrt of a non-negative Q15.16 value, rounded to nearest; negative input
// gives 0 (callers pass squared norms, which cannot be negative).
Pos sqrt(Pos x);

struct SinCos {
  Unit sin;
  Unit cos;
};

// sin and cos of an angle in rad (Q3.28): exact reduction by pi/2 in Q3.60,
// then degree-11/12 polynomials on [-pi/4, pi/4] in Q1.31.
SinCos sincos(Angle a);

// atan2(y, x) in rad (Q3.28, in [-pi, pi]) for any common scale of x and y;
// (0, 0) gives 0. Octant reduction, atan(t) = pi/4 + atan((t-1)/(t+1)) above
// tan(pi/8), degree-21 odd polynomial in Q1.31.
Angle atan2(int32_t y, int32_t x);

}  // namespace fh
