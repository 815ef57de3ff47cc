#include "registration/curvature.hpp"

#include "numerics/fixed_math.hpp"

namespace fh {
namespace {

// value = m * 2^e with m in [2^31, 2^32), or m = 0.
struct Scaled {
  uint64_t m;
  int e;
};

// sqrt(x^2 + y^2 + z^2) for components below 2^62 in magnitude.
Scaled norm3(int64_t x, int64_t y, int64_t z) {
  int64_t big = abs64(x);
  if (abs64(y) > big) big = abs64(y);
  if (abs64(z) > big) big = abs64(z);
  if (big == 0) return {0, 0};
  // components >> k below 2^31: squares sum below 2^64
  const int bits = 64 - clz64(static_cast<uint64_t>(big));
  const int k = bits > 31 ? bits - 31 : 0;
  const uint64_t ux = static_cast<uint64_t>(abs64(x) >> k);
  const uint64_t uy = static_cast<uint64_t>(abs64(y) >> k);
  const uint64_t uz = static_cast<uint64_t>(abs64(z) >> k);
  uint64_t s = ux * ux + uy * uy + uz * uz;
  // s << 2j in [2^62, 2^64): the root has 32 bits (s > 0: big > 0)
  const int j = clz64(s) / 2;
  s <<= 2 * j;
  return {isqrt64(s), k - j};
}

uint64_t top32(uint64_t v, int* e) {  // v = result * 2^(*e), result < 2^32
  const int bits = 64 - clz64(v);
  const int shift = bits > 32 ? bits - 32 : 0;
  *e = shift;
  return v >> shift;
}

// u = b - a, v = c - b (raw), nu = |u|, nv = |v| (norm3): the shared tail.
int32_t curvature_of(const int64_t (&u)[3], const int64_t (&v)[3], const Scaled& nu,
                     const Scaled& nv, int frac_bits) {
  const int64_t w[3] = {u[0] + v[0], u[1] + v[1], u[2] + v[2]};
  const Scaled cross = norm3(u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                             u[0] * v[1] - u[1] * v[0]);
  const Scaled nw = norm3(w[0], w[1], w[2]);
  if (cross.m == 0 || nu.m == 0 || nv.m == 0 || nw.m == 0) return 0;
  // den = |u| |v| |w| as a 32-bit mantissa and an exponent.
  int e1 = 0;
  const uint64_t uv = top32(nu.m * nv.m, &e1);
  int e2 = 0;
  const uint64_t den = top32(uv * nw.m, &e2);
  const int den_e = nu.e + nv.e + e1 + nw.e + e2;
  // kappa_raw = 2 |c| / den * 2^(F + 30) (raw units: mm * 2^F; result LSB 2^-30 /mm).
  const uint64_t q = (cross.m << 31) / den;  // ratio * 2^31, q < 2^33
  int shift = cross.e - den_e + 1 + frac_bits + 30 - 31;  // kappa_raw = q * 2^shift
  if (shift >= 0) {
    if (shift >= 32) return INT32_MAX;
    const uint64_t r = q << shift;  // q < 2^33: no overflow below 2^64
    return r > static_cast<uint64_t>(INT32_MAX) ? INT32_MAX : static_cast<int32_t>(r);
  }
  shift = -shift;
  if (shift > 62) return 0;
  const uint64_t r = (q + (uint64_t{1} << (shift - 1))) >> shift;
  return r > static_cast<uint64_t>(INT32_MAX) ? INT32_MAX : static_cast<int32_t>(r);
}

void side(const Vec3P& from, const Vec3P& to, int64_t (&out)[3]) {
  out[0] = int64_t{to.x.raw} - from.x.raw;
  out[1] = int64_t{to.y.raw} - from.y.raw;
  out[2] = int64_t{to.z.raw} - from.z.raw;
}

bool side_too_long(const int64_t (&s)[3], int frac_bits) {
  const int64_t max_side = int64_t{1} << (frac_bits + kCurvatureMaxSideLog2Mm);
  return abs64(s[0]) > max_side || abs64(s[1]) > max_side || abs64(s[2]) > max_side;
}

}  // namespace

int32_t circumcircle_curvature(const Vec3P& a, const Vec3P& b, const Vec3P& c, int frac_bits) {
  if (frac_bits < 16 || frac_bits > 24) return -1;
  int64_t u[3], v[3];
  side(a, b, u);
  side(b, c, v);
  if (side_too_long(u, frac_bits) || side_too_long(v, frac_bits)) return -1;
  return curvature_of(u, v, norm3(u[0], u[1], u[2]), norm3(v[0], v[1], v[2]), frac_bits);
}

void discrete_curvature(const Vec3P* points, int n, int32_t* curvature, int frac_bits) {
  if (n < 3) return;
  // Each triplet's second side is the next one's first: its norm is reused.
  int64_t u[3], v[3];
  side(points[0], points[1], u);
  Scaled nu = norm3(u[0], u[1], u[2]);
  for (int i = 0; i < kMaxCurvaturePoints - 2; ++i) {
    if (i + 2 >= n) break;
    side(points[i + 1], points[i + 2], v);
    const Scaled nv = norm3(v[0], v[1], v[2]);
    const bool bad = frac_bits < 16 || frac_bits > 24 || side_too_long(u, frac_bits) ||
                     side_too_long(v, frac_bits);
    curvature[i] = bad ? -1 : curvature_of(u, v, nu, nv, frac_bits);
    for (int k = 0; k < 3; ++k) u[k] = v[k];
    nu = nv;
  }
}

}  // namespace fh
