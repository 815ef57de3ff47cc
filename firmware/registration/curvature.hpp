// Circumcircle curvature of point triplets in integers (the reference's
// registration.kernels.discrete_curvature, kappa = 2 |u x v| / (|u| |v| |w|)).
//
// Norms are carried as 32-bit mantissas with a power-of-two exponent, so the
// cross product (up to 2^41 raw^2 per component) never overflows and the
// result keeps about 30 significant bits whatever the point spacing.
#pragma once

#include <cstdint>

#include "numerics/fixed.hpp"
#include "numerics/kabsch.hpp"

namespace fh {

// Largest side of a triplet the kernel accepts: 16 mm (2^(frac_bits + 4) raw;
// frac_bits <= 24 keeps the cross product below 2^58).
constexpr int kCurvatureMaxSideLog2Mm = 4;

// Curvature (LSB 2^-30 /mm, the tunnel tables' unit) of the circle through
// a, b, c. 0 for collinear points or a repeated point (as the reference);
// INT32_MAX saturates radii below 0.5 mm; -1 when a side exceeds
// 16 mm (not a fiber sampled at 1 mm or finer), or frac_bits outside 16..24.
// frac_bits: the points' format (16 for Q15.16).
int32_t circumcircle_curvature(const Vec3P& a, const Vec3P& b, const Vec3P& c,
                               int frac_bits = 16);

// curvature[i] for points[i + 1], i = 0 .. n - 3 (n <= kMaxCurvaturePoints).
constexpr int kMaxCurvaturePoints = 4096;
void discrete_curvature(const Vec3P* points, int n, int32_t* curvature, int frac_bits = 16);

}  // namespace fh
