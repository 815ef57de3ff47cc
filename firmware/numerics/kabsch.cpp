#include "numerics/kabsch.hpp"

#include "numerics/fixed_math.hpp"

namespace fh {
namespace {

// Rounded mean of one coordinate of n points (exact int64 sum), and whether
// every point lies within kKabschMaxSpreadRaw of it (from the extremes).
bool centre(const Vec3P* pts, int n, int axis, int32_t* mean) {
  const int count = n < kKabschMaxPoints ? n : kKabschMaxPoints;
  int64_t sum = 0;
  int32_t lo = component(pts[0], axis);
  int32_t hi = lo;
  for (int i = 0; i < count; ++i) {
    const int32_t v = component(pts[i], axis);
    sum += v;
    lo = v < lo ? v : lo;
    hi = v > hi ? v : hi;
  }
  *mean = static_cast<int32_t>(div_round(sum, n));
  return int64_t{hi} - *mean < kKabschMaxSpreadRaw && int64_t{*mean} - lo < kKabschMaxSpreadRaw;
}

// v - c for a difference known to fit int32 (wrapping arithmetic, no overflow).
int32_t centred(int32_t v, int32_t c) {
  return static_cast<int32_t>(static_cast<uint32_t>(v) - static_cast<uint32_t>(c));
}

// Rotate rows/columns p, q of the symmetric 4x4 a and columns of v by the
// plane rotation that zeroes a[p][q].
void jacobi_rotate(int64_t a[4][4], int64_t v[4][4], int p, int q) {
  if (a[p][q] == 0) return;
  // tan(2 phi) = 2 a_pq / (a_pp - a_qq); arguments brought to int32 range.
  int64_t num = 2 * a[p][q];
  int64_t den = a[p][p] - a[q][q];
  while (abs64(num) > INT32_MAX || abs64(den) > INT32_MAX) {
    num = shift_round(num, 1);
    den = shift_round(den, 1);
  }
  const Angle two_phi = atan2(static_cast<int32_t>(num), static_cast<int32_t>(den));
  const SinCos sc = sincos(Angle{static_cast<int32_t>(shift_round(two_phi.raw, 1))});
  const int64_t c = sc.cos.raw;
  const int64_t s = sc.sin.raw;
  for (int k = 0; k < 4; ++k) {  // columns: A <- A J
    const int64_t akp = a[k][p];
    const int64_t akq = a[k][q];
    a[k][p] = shift_round(c * akp + s * akq, 30);
    a[k][q] = shift_round(-s * akp + c * akq, 30);
  }
  for (int k = 0; k < 4; ++k) {  // rows: A <- J^T A
    const int64_t apk = a[p][k];
    const int64_t aqk = a[q][k];
    a[p][k] = shift_round(c * apk + s * aqk, 30);
    a[q][k] = shift_round(-s * apk + c * aqk, 30);
  }
  a[p][q] = 0;
  a[q][p] = 0;
  for (int k = 0; k < 4; ++k) {
    const int64_t vkp = v[k][p];
    const int64_t vkq = v[k][q];
    v[k][p] = shift_round(c * vkp + s * vkq, 30);
    v[k][q] = shift_round(-s * vkp + c * vkq, 30);
  }
}

}  // namespace

KabschStatus kabsch(const Vec3P* source, const Vec3P* target, int n, RigidTransform* out) {
  if (n < 3) return KabschStatus::kTooFewPoints;
  if (n > kKabschMaxPoints) return KabschStatus::kTooManyPoints;
  int32_t cs[3];
  int32_t ct[3];
  bool inside = true;
  for (int a = 0; a < 3; ++a) {
    inside = centre(source, n, a, &cs[a]) && inside;
    inside = centre(target, n, a, &ct[a]) && inside;
  }
  if (!inside) return KabschStatus::kOutOfRange;
  // Cross-covariance S_ab = sum (p_a - cp_a)(q_b - cq_b): exact in int64 for
  // centred coordinates below 2^26 raw (1024 mm) and n <= 1024. Centred
  // values fit int32, so each term is one 32 x 32 -> 64 multiply-add; one row
  // a per pass keeps the three sums in registers.
  const int count = n < kKabschMaxPoints ? n : kKabschMaxPoints;
  int64_t m[3][3] = {};
  for (int a = 0; a < 3; ++a) {
    int64_t s0 = 0, s1 = 0, s2 = 0;
    for (int i = 0; i < count; ++i) {
      const int32_t p = centred(component(source[i], a), cs[a]);
      s0 += int64_t{p} * centred(target[i].x.raw, ct[0]);
      s1 += int64_t{p} * centred(target[i].y.raw, ct[1]);
      s2 += int64_t{p} * centred(target[i].z.raw, ct[2]);
    }
    m[a][0] = s0;
    m[a][1] = s1;
    m[a][2] = s2;
  }
  int64_t biggest = 0;
  for (auto& row : m) {
    for (int64_t e : row) biggest = abs64(e) > biggest ? abs64(e) : biggest;
  }
  if (biggest == 0) return KabschStatus::kDegenerate;
  int shift = 0;
  while ((biggest >> shift) >= (int64_t{1} << 28)) ++shift;  // entries < 2^28, sums < 2^30
  for (auto& row : m) {
    for (int64_t& e : row) e = shift_round(e, shift);
  }
  const int64_t sxx = m[0][0], sxy = m[0][1], sxz = m[0][2];
  const int64_t syx = m[1][0], syy = m[1][1], syz = m[1][2];
  const int64_t szx = m[2][0], szy = m[2][1], szz = m[2][2];
  int64_t nm[4][4] = {
      {sxx + syy + szz, syz - szy, szx - sxz, sxy - syx},
      {syz - szy, sxx - syy - szz, sxy + syx, szx + sxz},
      {szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy},
      {sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz},
  };
  int64_t v[4][4] = {};
  for (int k = 0; k < 4; ++k) v[k][k] = int64_t{1} << 30;
  for (int sweep = 0; sweep < kJacobiSweeps; ++sweep) {
    for (int p = 0; p < 3; ++p) {
      for (int q = p + 1; q < 4; ++q) jacobi_rotate(nm, v, p, q);
    }
  }
  int best = 0;
  for (int k = 1; k < 4; ++k) best = nm[k][k] > nm[best][best] ? k : best;
  // Unit quaternion (w, x, y, z) in Q1.30, renormalised.
  int64_t qv[4];
  uint64_t norm2 = 0;
  for (int k = 0; k < 4; ++k) {
    qv[k] = v[k][best];
    norm2 += static_cast<uint64_t>(qv[k] * qv[k]);
  }
  const int64_t norm = isqrt64(norm2);  // ~2^30
  for (int64_t& e : qv) e = (e * (int64_t{1} << 30) + (e >= 0 ? norm / 2 : -norm / 2)) / norm;
  const int64_t w = qv[0], x = qv[1], y = qv[2], z = qv[3];
  auto q30 = [](int64_t v2) { return Unit{saturate32(shift_round(v2, 30))}; };
  out->r[0][0] = q30(w * w + x * x - y * y - z * z);
  out->r[0][1] = q30(2 * (x * y - w * z));
  out->r[0][2] = q30(2 * (x * z + w * y));
  out->r[1][0] = q30(2 * (x * y + w * z));
  out->r[1][1] = q30(w * w - x * x + y * y - z * z);
  out->r[1][2] = q30(2 * (y * z - w * x));
  out->r[2][0] = q30(2 * (x * z - w * y));
  out->r[2][1] = q30(2 * (y * z + w * x));
  out->r[2][2] = q30(w * w - x * x - y * y + z * z);
  for (int a = 0; a < 3; ++a) {
    int64_t rc = 0;
    for (int b = 0; b < 3; ++b) rc += int64_t{out->r[a][b].raw} * cs[b];
    out->t[a] = Pos{saturate32(int64_t{ct[a]} - shift_round(rc, 30))};
  }
  return KabschStatus::kOk;
}

}  // namespace fh
