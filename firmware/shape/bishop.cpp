#include "shape/bishop.hpp"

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
  int64_t f[3][3] = {{kOne, 0, 0}, {0, kOne, 0}, {0, 0, kOne}};
  int64_t p[3] = {0, 0, 0};  // 2^-32 mm
  points[0] = Vec3P{};
  for (int i = 0; i < kMaxShapeSamples - 1; ++i) {
    if (i + 1 >= n) break;
    // Mean curvature of the step (ds = 1 mm): w = (0, -k2, 1 k1), t^2 = k1^2 + k2^2.
    const int64_t c1 = shift_round(int64_t{k1[i]} + k1[i + 1], 1);
    const int64_t c2 = shift_round(int64_t{k2[i]} + k2[i + 1], 1);
    const int64_t wy = -c2;
    const int64_t wz = c1;
    const int64_t t2 = mul30(c1, c1) + mul30(c2, c2);
    int64_t a = 0;
    int64_t b = 0;
    arc_coefficients(t2, &a, &b);
    const int64_t r[3][3] = {
        {kOne - mul30(b, mul30(wy, wy) + mul30(wz, wz)), -mul30(a, wz), mul30(a, wy)},
        {mul30(a, wz), kOne - mul30(b, mul30(wz, wz)), mul30(b, mul30(wy, wz))},
        {-mul30(a, wy), mul30(b, mul30(wy, wz)), kOne - mul30(b, mul30(wy, wy))},
    };
    const int64_t chord[3] = {a, mul30(b, c1), mul30(b, c2)};  // mm, Q1.30
    for (int row = 0; row < 3; ++row) {  // step with the frame at the step's start
      int64_t s = 0;
      for (int j = 0; j < 3; ++j) s += f[row][j] * chord[j];  // Q60
      p[row] += shift_round(s, 28);                            // -> 2^-32 mm
    }
    int64_t g[3][3];
    for (int row = 0; row < 3; ++row) {
      for (int col = 0; col < 3; ++col) {
        int64_t s = 0;
        for (int j = 0; j < 3; ++j) s += f[row][j] * r[j][col];
        g[row][col] = shift_round(s, 30);
      }
    }
    for (int row = 0; row < 3; ++row) {
      for (int col = 0; col < 3; ++col) f[row][col] = g[row][col];
    }
    const int s = 32 - frac_bits;
    points[i + 1] = {Pos{saturate32(shift_round(p[0], s))}, Pos{saturate32(shift_round(p[1], s))},
                     Pos{saturate32(shift_round(p[2], s))}};
  }
  return BishopStatus::kOk;
}

}  // namespace fh
