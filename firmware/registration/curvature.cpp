#include "registration/curvature.hpp"

#include "numerics/fixed_math.hpp"

namespace fh {
namespace {

// value = m * 2^e (m = 0 for zero).
struct Scaled {
  uint64_t m;
  int e;
};

uint64_t top32(uint64_t v, int* e) {  // v = result * 2^(*e), result < 2^32
  const int bits = 64 - clz64(v);
  const int shift = bits > 32 ? bits - 32 : 0;
  *e = shift;
  return v >> shift;
}

// 32-bit mantissas multiply as 32 x 32 -> 64 (one UMULL on Cortex-M4).
uint64_t mul32(uint64_t a, uint64_t b) {
  return uint64_t{static_cast<uint32_t>(a)} * static_cast<uint32_t>(b);
}

// x^2 + y^2 + z^2 = m 2^e (components below 2^62; exact below 2^31).
Scaled squared_norm(int64_t x, int64_t y, int64_t z) {
  int64_t big = abs64(x);
  if (abs64(y) > big) big = abs64(y);
  if (abs64(z) > big) big = abs64(z);
  const int bits = 64 - clz64(static_cast<uint64_t>(big));
  const int k = bits > 31 ? bits - 31 : 0;
  const uint64_t ux = static_cast<uint64_t>(abs64(x) >> k);
  const uint64_t uy = static_cast<uint64_t>(abs64(y) >> k);
  const uint64_t uz = static_cast<uint64_t>(abs64(z) >> k);
  return {mul32(ux, ux) + mul32(uy, uy) + mul32(uz, uz), 2 * k};
}

// Exact squared norm of a side (|components| <= 2^28: below 2^58, no shift).
uint64_t side_norm(const int32_t (&s)[3]) {
  return static_cast<uint64_t>(int64_t{s[0]} * s[0]) + static_cast<uint64_t>(int64_t{s[1]} * s[1]) +
         static_cast<uint64_t>(int64_t{s[2]} * s[2]);
}

// u = b - a, v = c - b (raw, |components| <= 2^28, so the cross product is
// exact in int64 and the side norms need no shift), su = |u|^2, sv = |v|^2:
// kappa^2 = 4 |u x v|^2 / (|u|^2 |v|^2 |w|^2) with 32-bit mantissas, then one
// square root. The quotient and root are exact floors (no 64-bit division).
int32_t curvature_of(const int32_t (&u)[3], const int32_t (&v)[3], uint64_t su, uint64_t sv,
                     int frac_bits) {
  const int32_t w[3] = {u[0] + v[0], u[1] + v[1], u[2] + v[2]};
  const Scaled cross = squared_norm(int64_t{u[1]} * v[2] - int64_t{u[2]} * v[1],
                                    int64_t{u[2]} * v[0] - int64_t{u[0]} * v[2],
                                    int64_t{u[0]} * v[1] - int64_t{u[1]} * v[0]);
  const uint64_t sw = side_norm(w);
  if (cross.m == 0 || su == 0 || sv == 0 || sw == 0) return 0;
  int e_u = 0, e_v = 0, e_w = 0, e_uv = 0, e_d = 0, e_c = 0;
  const uint64_t mu = top32(su, &e_u);
  const uint64_t mv = top32(sv, &e_v);
  const uint64_t mw = top32(sw, &e_w);
  const uint64_t uv = top32(mul32(mu, mv), &e_uv);
  const uint64_t den = top32(mul32(uv, mw), &e_d);
  const uint64_t num = top32(cross.m, &e_c);
  const int den_e = e_u + e_v + e_w + e_uv + e_d;
  // Normalise both to 32 significant bits so the quotient keeps 31-33.
  const int nshift = clz64(num) - 32;
  const int dshift = clz64(den) - 32;
  // num 2^nshift in [2^31, 2^32), so the dividend is below den 2^(dshift + 32).
  const uint64_t q = div64_32((num << nshift) << 31, static_cast<uint32_t>(den << dshift));
  // kappa_raw = 2 sqrt(q 2^E) 2^(F + 30) = sqrt(q 2^T) (raw: mm 2^F; LSB 2^-30 /mm).
  const int t = (cross.e + e_c - nshift) - (den_e - dshift) - 31 + 2 * frac_bits + 62;
  int up = clz64(q) & ~1;  // q << up in [2^62, 2^64), even
  if (((t - up) & 1) != 0) up -= 1;  // keep the exponent even
  const uint64_t root = isqrt64_nodiv(q << up);
  const int half = (t - up) / 2;  // kappa_raw = root 2^half
  if (half >= 0) {
    if (half >= 32 || root > (static_cast<uint64_t>(INT32_MAX) >> half)) return INT32_MAX;
    return static_cast<int32_t>(root << half);
  }
  if (-half > 62) return 0;
  const uint64_t r = (root + (uint64_t{1} << (-half - 1))) >> (-half);
  return r > static_cast<uint64_t>(INT32_MAX) ? INT32_MAX : static_cast<int32_t>(r);
}

// The side from -> to; false when a component exceeds 2^(frac_bits + 4) (16 mm),
// which also keeps it in int32.
bool side(const Vec3P& from, const Vec3P& to, int frac_bits, int32_t (&out)[3]) {
  const int64_t max_side = int64_t{1} << (frac_bits + kCurvatureMaxSideLog2Mm);
  const int64_t d[3] = {int64_t{to.x.raw} - from.x.raw, int64_t{to.y.raw} - from.y.raw,
                        int64_t{to.z.raw} - from.z.raw};
  bool ok = true;
  for (int k = 0; k < 3; ++k) {
    ok = ok && abs64(d[k]) <= max_side;
    out[k] = ok ? static_cast<int32_t>(d[k]) : 0;
  }
  return ok;
}

}  // namespace

int32_t circumcircle_curvature(const Vec3P& a, const Vec3P& b, const Vec3P& c, int frac_bits) {
  if (frac_bits < 16 || frac_bits > 24) return -1;
  int32_t u[3], v[3];
  const bool ok_u = side(a, b, frac_bits, u);
  const bool ok_v = side(b, c, frac_bits, v);
  if (!ok_u || !ok_v) return -1;
  return curvature_of(u, v, side_norm(u), side_norm(v), frac_bits);
}

void discrete_curvature(const Vec3P* points, int n, int32_t* curvature, int frac_bits) {
  if (n < 3) return;
  const bool bad_format = frac_bits < 16 || frac_bits > 24;
  // Each triplet's second side is the next one's first: its norm is reused.
  int32_t u[3], v[3];
  bool ok_u = side(points[0], points[1], frac_bits, u);
  uint64_t nu = side_norm(u);
  for (int i = 0; i < kMaxCurvaturePoints - 2; ++i) {
    if (i + 2 >= n) break;
    const bool ok_v = side(points[i + 1], points[i + 2], frac_bits, v);
    const uint64_t nv = side_norm(v);
    curvature[i] = bad_format || !ok_u || !ok_v ? -1 : curvature_of(u, v, nu, nv, frac_bits);
    for (int k = 0; k < 3; ++k) u[k] = v[k];
    nu = nv;
    ok_u = ok_v;
  }
}

}  // namespace fh
