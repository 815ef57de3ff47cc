#include "shape/fill.hpp"

#include "numerics/fixed.hpp"

namespace fh {
namespace {

// Second derivatives carry 8 extra fraction bits; the back substitution uses
// the multipliers at 20 bits, so with curvature values below 1 /mm every
// product stays below 2^60.
constexpr int kExtra = 8;
constexpr int kCpBits = 20;

// num * 2^16 / den rounded, for den > 0 with 16 fraction bits (no 2^16 overflow of num).
int64_t muldiv16(int64_t num, int64_t den) {
  const int64_t q = num / den;
  const int64_t rem = num - q * den;
  return q * (int64_t{1} << 16) + div_round(rem * (int64_t{1} << 16), den);
}

}  // namespace

bool fill_missing(const bool (&missing)[gen::kGratings], int32_t (&values)[gen::kGratings]) {
  constexpr int G = gen::kGratings;
  // Valid knots in ascending position (the gratings run distal = far end first).
  int64_t x[G];
  int64_t y[G];
  int n = 0;
  for (int k = G - 1; k >= 0; --k) {
    if (missing[k]) continue;
    x[n] = gen::kGratingMm[k];
    y[n] = values[k];
    ++n;
  }
  if (n < 4) return false;
  int64_t h[G];
  for (int i = 0; i + 1 < n; ++i) h[i] = x[i + 1] - x[i];
  // d_i = 6 ((y_{i+1} - y_i) / h_i - (y_i - y_{i-1}) / h_{i-1}), scaled by 2^kExtra.
  int64_t d[G];
  for (int i = 1; i + 1 < n; ++i) {
    const int64_t num = 6 * ((y[i + 1] - y[i]) * h[i - 1] - (y[i] - y[i - 1]) * h[i]);
    d[i] = div_round(num * (int64_t{1} << kExtra), h[i - 1] * h[i]);
  }
  // Tridiagonal rows i = 1 .. n-2 in M_1 .. M_{n-2}: a M_{i-1} + b M_i + c M_{i+1} = r.
  int64_t a[G], b[G], c[G], r[G];
  for (int i = 1; i + 1 < n; ++i) {
    a[i] = h[i - 1];
    b[i] = 2 * (h[i - 1] + h[i]);
    c[i] = h[i];
    r[i] = d[i];
  }
  // Not-a-knot: M_0 = ((h0 + h1) M_1 - h0 M_2) / h1, folded into row 1 (times h1).
  b[1] = h[0] * (h[0] + h[1]) + 2 * h[1] * (h[0] + h[1]);
  c[1] = h[1] * h[1] - h[0] * h[0];
  r[1] = d[1] * h[1];
  a[1] = 0;
  // And M_{n-1} = ((hl + hm) M_{n-2} - hl M_{n-3}) / hm with hm = h[n-3], hl = h[n-2].
  const int64_t hm = h[n - 3];
  const int64_t hl = h[n - 2];
  a[n - 2] = hm * hm - hl * hl;  // n >= 4: rows 1 and n-2 are distinct
  b[n - 2] = hl * (hl + hm) + 2 * hm * (hm + hl);
  r[n - 2] = d[n - 2] * hm;
  c[n - 2] = 0;
  // Thomas sweep. Denominators carry 16 fraction bits (b - a c' is not an
  // integer); multipliers c' are Q1.30; rp = (r - a rp') / denom like r / b.
  int64_t cp[G], rp[G], m[G];
  for (int i = 1; i + 1 < n; ++i) {
    const int64_t denom = (b[i] * (int64_t{1} << 16)) -
                          (i == 1 ? 0 : shift_round(a[i] * cp[i - 1], 30 - 16));
    cp[i] = div_round(c[i] * (int64_t{1} << 46), denom);
    rp[i] = muldiv16(i == 1 ? r[1] : r[i] - a[i] * rp[i - 1], denom);
  }
  m[n - 2] = rp[n - 2];
  for (int i = n - 3; i >= 1; --i) {
    m[i] = rp[i] - shift_round(shift_round(cp[i], 30 - kCpBits) * m[i + 1], kCpBits);
  }
  m[0] = div_round((h[0] + h[1]) * m[1] - h[0] * m[2], h[1]);
  m[n - 1] = div_round((hl + hm) * m[n - 2] - hl * m[n - 3], hm);
  // Evaluate at each missing grating: 6 h S = M_j a^3 + M_{j+1} b^3 + (6 y_j - M_j h^2) a
  // + (6 y_{j+1} - M_{j+1} h^2) b, with a = x_{j+1} - s, b = s - x_j (j clamped to the ends).
  for (int k = 0; k < G; ++k) {
    if (!missing[k]) continue;
    const int64_t s = gen::kGratingMm[k];
    int j = 0;
    while (j + 2 < n && x[j + 1] < s) ++j;
    const int64_t hj = h[j];
    const int64_t aa = x[j + 1] - s;
    const int64_t bb = s - x[j];
    const int64_t scale = int64_t{1} << kExtra;
    const int64_t num = m[j] * aa * aa * aa + m[j + 1] * bb * bb * bb +
                        (6 * y[j] * scale - m[j] * hj * hj) * aa +
                        (6 * y[j + 1] * scale - m[j + 1] * hj * hj) * bb;
    values[k] = saturate32(div_round(num, 6 * hj * scale));
  }
  return true;
}

}  // namespace fh
