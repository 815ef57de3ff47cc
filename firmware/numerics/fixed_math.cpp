#include "numerics/fixed_math.hpp"

namespace fh {
namespace {

constexpr int kQ = 31;                  // internal format of the polynomials
constexpr int64_t kOne = int64_t{1} << kQ;
// pi/2 in Q3.60 and pi/4, pi/2, pi in Q1.31 (rounded).
constexpr int64_t kHalfPiQ60 = 1811004864519280711LL;
constexpr int64_t kQuarterPi = 1686629713LL;
constexpr int64_t kHalfPi = 3373259426LL;
constexpr int64_t kPi = 6746518852LL;
constexpr int64_t kTanPi8 = 889516852LL;  // tan(pi/8) = sqrt(2) - 1

constexpr int64_t mulq(int64_t a, int64_t b) {  // operands |.| <= 2^31 + 2^31
  return shift_round(a * b, kQ);
}

// sin(r)/r and cos(r) Taylor coefficients in Q1.31: (-1)^k / (2k+1)! and / (2k)!.
constexpr int64_t kSin[] = {2147483648LL, -357913941LL, 17895697LL, -426088LL, 5918LL, -54LL};
constexpr int64_t kCos[] = {2147483648LL, -1073741824LL, 89478485LL, -2982616LL, 53261LL,
                            -592LL, 4LL};
// atan(u) = u * sum_k (-1)^k u^2k / (2k+1), k = 0..10.
constexpr int64_t kAtan[] = {2147483648LL, -715827883LL, 429496730LL, -306783378LL,
                             238609294LL, -195225786LL, 165191050LL, -143165577LL,
                             126322568LL, -113025455LL, 102261126LL};

int64_t poly_even(const int64_t* c, int n, int64_t x2) {  // sum c_k x2^k, Horner
  int64_t acc = c[n - 1];
  for (int k = n - 2; k >= 0; --k) acc = mulq(acc, x2) + c[k];
  return acc;
}

}  // namespace

namespace {

// ceil(sqrt((t + 1) 2^56)) for the top byte t (64..255) of a value in
// [2^62, 2^64): an overestimate of the root good to 8 bits.
struct RootSeeds {
  uint32_t v[256];
};

constexpr RootSeeds make_root_seeds() {
  RootSeeds s{};
  for (int t = 64; t < 256; ++t) {
    const uint64_t top = static_cast<uint64_t>(t + 1) << 56;  // t = 255: 2^64, use 2^32
    const uint64_t f = floor_sqrt_constexpr(top);
    s.v[t] = t == 255 ? 0xFFFFFFFFU : static_cast<uint32_t>(f * f < top ? f + 1 : f);  // ceil
  }
  return s;
}

constexpr RootSeeds kRootSeeds = make_root_seeds();

}  // namespace

namespace {

// 1 / sqrt(x) in Q2.30 at the middle of each top-byte interval of x in [1/4, 1):
// x ~ (t + 1/2) / 256, so 2^30 / sqrt(x) = sqrt(2^69 / (2t + 1)).
struct RsqrtSeeds {
  uint32_t v[256];
};

constexpr RsqrtSeeds make_rsqrt_seeds() {
  RsqrtSeeds s{};
  for (int t = 64; t < 256; ++t) {
    s.v[t] = static_cast<uint32_t>(
        16 * floor_sqrt_constexpr((uint64_t{1} << 61) / static_cast<uint64_t>(2 * t + 1)));
  }
  return s;
}

constexpr RsqrtSeeds kRsqrtSeeds = make_rsqrt_seeds();

}  // namespace

Rsqrt rsqrt64(uint64_t n) {
  if (n == 0) return {0, 0};
  // nn = n 2^s in [2^62, 2^64) (s even), x = nn / 2^64 in [1/4, 1), m = top 32 bits.
  const int s = clz64(n) & ~1;
  const uint64_t nn = n << s;
  const uint64_t m = nn >> 32;
  int64_t y = kRsqrtSeeds.v[nn >> 56];  // Q2.30, in (2^30, 2^31]
  for (int i = 0; i < 3; ++i) {  // 8 -> 16 -> 29 -> 30 bits
    const uint64_t y2 = static_cast<uint64_t>(y * y) >> 30;    // y^2 < 2^62
    const int64_t xy2 = static_cast<int64_t>((m * y2) >> 32);  // m < 2^32, y2 <= 2^32
    y = (y * ((int64_t{3} << 30) - xy2)) >> 31;
  }
  // 1 / sqrt(n) = 2^(s/2) / sqrt(nn) = (y / 2^30) 2^(s/2 - 32).
  return {static_cast<uint32_t>(y), 62 - s / 2};
}

uint32_t isqrt64(uint64_t n) {
  if (n == 0) return 0;
  // Normalise by an even shift to [2^62, 2^64); the seed table's overestimate,
  // shifted back up to stay an overestimate, starts Newton from above, which
  // then decreases monotonically to the floor (8 -> 16 -> 32 bits: 2-3 steps).
  const int s = clz64(n) & ~1;
  const uint64_t top = (n << s) >> 56;
  uint64_t x = (uint64_t{kRootSeeds.v[top]} >> (s / 2)) + 1;
  for (int i = 0; i < 6; ++i) {
    const uint64_t y = (x + n / x) / 2;
    if (y >= x) break;
    x = y;
  }
  // One correction each way (the loop above ends within 1 of the floor).
  if (x > 0xFFFFFFFFULL) x = 0xFFFFFFFFULL;
  if (x * x > n) --x;
  if (x < 0xFFFFFFFFULL && (x + 1) * (x + 1) <= n) ++x;
  return static_cast<uint32_t>(x);
}

uint32_t div64_32(uint64_t n, uint32_t d) {
  // Normalise d to its top bit (the quotient is unchanged with n shifted alike).
  const int s = __builtin_clz(d);
  const uint32_t v = d << s;
  const uint64_t un = n << s;  // n < d 2^32, so n 2^s < 2^64
  const uint32_t un32 = static_cast<uint32_t>(un >> 32);  // < v
  const uint32_t un10 = static_cast<uint32_t>(un);
  const uint32_t vn1 = v >> 16;
  const uint32_t vn0 = v & 0xFFFFU;
  const uint32_t un1 = un10 >> 16;
  const uint32_t un0 = un10 & 0xFFFFU;
  // Each digit: estimate from the top divisor digit, at most two corrections.
  uint32_t q1 = un32 / vn1;
  uint32_t rhat = un32 - q1 * vn1;
  for (int k = 0; k < 2; ++k) {
    if (q1 < 0x10000U && q1 * vn0 <= ((rhat << 16) | un1)) break;
    --q1;
    rhat += vn1;
    if (rhat >= 0x10000U) break;
  }
  const uint32_t un21 = (un32 << 16) + un1 - q1 * v;  // mod 2^32: the true value is < v
  uint32_t q0 = un21 / vn1;
  rhat = un21 - q0 * vn1;
  for (int k = 0; k < 2; ++k) {
    if (q0 < 0x10000U && q0 * vn0 <= ((rhat << 16) | un0)) break;
    --q0;
    rhat += vn1;
    if (rhat >= 0x10000U) break;
  }
  return (q1 << 16) | q0;
}

uint32_t isqrt64_nodiv(uint64_t n) {
  if (n == 0) return 0;
  const int s = clz64(n) & ~1;
  const uint64_t nn = n << s;  // [2^62, 2^64): root in [2^31, 2^32)
  // sqrt(nn) = nn / sqrt(nn) = (nn 2^-32) y.m 2^-30 (y.e = 62 here), within 9.
  const Rsqrt y = rsqrt64(nn);
  uint64_t r = ((nn >> 32) * y.m) >> 30;
  if (r > 0xFFFFFFFFULL) r = 0xFFFFFFFFULL;
  for (int k = 0; k < 16 && r * r > nn; ++k) --r;  // r < 2^32: r^2 exact
  for (int k = 0; k < 16 && r < 0xFFFFFFFFULL && (r + 1) * (r + 1) <= nn; ++k) ++r;
  return static_cast<uint32_t>(r) >> (s / 2);
}

Pos sqrt(Pos x) {
  if (x.raw <= 0) return Pos{};
  const uint64_t n = static_cast<uint64_t>(x.raw) << 16;  // sqrt(raw * 2^16) is the Q16 root
  const uint64_t r = isqrt64(n);
  // Round to nearest: r + 1 when n - r^2 > r (i.e. n >= (r + 0.5)^2).
  const uint64_t rounded = (n - r * r > r) ? r + 1 : r;
  return Pos{static_cast<int32_t>(rounded)};
}

SinCos sincos(Angle a) {
  const int64_t theta = int64_t{a.raw} * (int64_t{1} << 32);  // Q3.60, exact
  // k = round(theta / (pi/2)); |k| <= 6.
  int64_t k = theta / kHalfPiQ60;
  int64_t rem = theta - k * kHalfPiQ60;
  if (rem > kHalfPiQ60 / 2) {
    ++k;
    rem -= kHalfPiQ60;
  } else if (rem < -kHalfPiQ60 / 2) {
    --k;
    rem += kHalfPiQ60;
  }
  const int64_t r = shift_round(rem, 60 - kQ);  // Q1.31, |r| <= pi/4
  const int64_t r2 = mulq(r, r);
  const int64_t s = mulq(r, poly_even(kSin, 6, r2));
  const int64_t c = poly_even(kCos, 7, r2);
  const int quadrant = static_cast<int>(((k % 4) + 4) % 4);
  int64_t sn = s;
  int64_t cs = c;
  if (quadrant == 1) {
    sn = c;
    cs = -s;
  } else if (quadrant == 2) {
    sn = -s;
    cs = -c;
  } else if (quadrant == 3) {
    sn = -c;
    cs = s;
  }
  return {Unit{saturate32(shift_round(sn, kQ - 30))}, Unit{saturate32(shift_round(cs, kQ - 30))}};
}

Angle atan2(int32_t y, int32_t x) {
  if (x == 0 && y == 0) return Angle{};
  int64_t ax = x < 0 ? -int64_t{x} : int64_t{x};
  int64_t ay = y < 0 ? -int64_t{y} : int64_t{y};
  const bool swapped = ay > ax;
  if (swapped) {
    const int64_t tmp = ax;
    ax = ay;
    ay = tmp;
  }
  // t = ay / ax in [0, 1], Q1.31, rounded.
  const int64_t t = (ay * kOne + ax / 2) / ax;
  int64_t angle = 0;
  if (t > kTanPi8) {
    const int64_t u = ((t - kOne) * kOne - (t + kOne) / 2) / (t + kOne);  // in (-0.42, 0]
    angle = kQuarterPi + mulq(u, poly_even(kAtan, 11, mulq(u, u)));
  } else {
    angle = mulq(t, poly_even(kAtan, 11, mulq(t, t)));
  }
  if (swapped) angle = kHalfPi - angle;
  if (x < 0) angle = kPi - angle;
  if (y < 0) angle = -angle;
  return Angle{saturate32(shift_round(angle, kQ - 28))};
}

}  // namespace fh
