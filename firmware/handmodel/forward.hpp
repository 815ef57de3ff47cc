// Forward kinematics of the scaled hand model in fixed point: kinematics.hpp's
// forward_t over FixedKinematics. Rotations Q1.30 (from fh::sincos),
// positions Q15.16, theta's angles Q3.28 rad and root translation Q15.16 mm.
#pragma once

#include <cstdint>

#include "handmodel/kinematics.hpp"
#include "numerics/fixed.hpp"
#include "numerics/kabsch.hpp"

namespace fh {

// The firmware's numeric policy for kinematics.hpp: int64 working values
// (rotation entries Q1.30, positions Q15.16 raw), one rounding per product
// sum, saturation on store.
struct FixedKinematics {
  using Vec = Vec3P;
  using Len = Pos;
  using Rot = Unit;
  using Param = int32_t;  // theta raw
  using R = int64_t;
  static constexpr R one() { return int64_t{1} << 30; }
  static void sincos(int32_t angle, R* s, R* c);
  static R dot(R a0, R b0, R a1, R b1, R a2, R b2) {
    return shift_round(a0 * b0 + a1 * b1 + a2 * b2, 30);
  }
  static R scale(R frac, R len) { return shift_round(frac * len, 30); }
  static R r(Pos v) { return v.raw; }
  static R r(Unit v) { return v.raw; }
  static R r(int32_t v) { return v; }
  static Pos len(R v) { return Pos{saturate32(v)}; }
  static Unit rot(R v) { return Unit{saturate32(v)}; }
  static Vec3P vec(R x, R y, R z) { return {len(x), len(y), len(z)}; }
  static R get(const Vec3P& v, int axis) { return component(v, axis); }
};

using HandShapeQ = HandShapeT<FixedKinematics>;
using HandPoseQ = HandPoseT<FixedKinematics>;

// theta: angles Q3.28 rad, except theta[3..5] = root translation (Q15.16 mm raw).
void forward(const HandShapeQ& shape, const int32_t (&theta)[kParameters], HandPoseQ* out);

}  // namespace fh
