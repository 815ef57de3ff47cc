// Best rigid transform between two point sets (Kabsch), in integers: Horn's
// quaternion method with a bounded cyclic Jacobi eigen-solve.
//
// For paired points p_i, q_i (Q15.16 mm) find R, t minimising
// sum |R p_i + t - q_i|^2. Centroids are rounded int64 means; the cross-
// covariance of the centred points is an exact int64 sum, shifted to 30
// bits (a common power of two does not change the eigenvectors); Horn's
// 4x4 matrix is diagonalised by at most kJacobiSweeps sweeps of plane
// rotations whose angles come from fh::atan2 / fh::sincos (rotations keep
// every entry bounded, so nothing overflows); the eigenvector of the largest
// eigenvalue is the unit quaternion of R.
#pragma once

#include <cstdint>

#include "numerics/fixed.hpp"

namespace fh {

constexpr int kKabschMaxPoints = 1024;
constexpr int kJacobiSweeps = 8;
// Centred coordinates below 2^26 raw (1024 mm) keep the covariance sums exact.
constexpr int64_t kKabschMaxSpreadRaw = int64_t{1} << 26;

struct Vec3P {
  Pos x, y, z;
};

// Raw coordinate `axis` (0 x, 1 y, 2 z) of a point, and setting it.
inline int32_t component(const Vec3P& p, int axis) {
  return axis == 0 ? p.x.raw : (axis == 1 ? p.y.raw : p.z.raw);
}
inline void set_component(Vec3P* p, int axis, int32_t v) {
  (axis == 0 ? p->x : (axis == 1 ? p->y : p->z)).raw = v;
}

enum class KabschStatus : uint8_t { kOk, kTooFewPoints, kTooManyPoints, kOutOfRange, kDegenerate };

struct RigidTransform {
  Unit r[3][3];  // p_target = R p_source + t
  Pos t[3];
};

// n pairs (3 <= n <= kKabschMaxPoints), each set within kKabschMaxSpreadRaw of its
// centroid (kOutOfRange otherwise). kDegenerate: all points coincide.
[[nodiscard]] KabschStatus kabsch(const Vec3P* source, const Vec3P* target, int n,
                                  RigidTransform* out);

}  // namespace fh
