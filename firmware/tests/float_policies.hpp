// Floating-point numeric policies for the kernels written over one
// (handmodel/kinematics.hpp, shape/bishop_kernel.hpp), for the tests only:
// the firmware libraries are built without floating point. Run beside the
// fixed-point policy on the same source they separate the algorithm's error
// (floating point against the reference) from fixed point's (fixed against
// floating point).
#pragma once

#include <cmath>

#include "handmodel/forward.hpp"
#include "shape/bishop_kernel.hpp"

namespace fh::test {

template <typename T>
struct FloatKinematics {
  struct Vec {
    T x, y, z;
  };
  using Len = T;
  using Rot = T;
  using Param = T;  // rad, and mm for the root translation
  using R = T;
  static constexpr T one() { return T(1); }
  static void sincos(T a, T* s, T* c) {
    *s = std::sin(a);
    *c = std::cos(a);
  }
  static T dot(T a0, T b0, T a1, T b1, T a2, T b2) { return a0 * b0 + a1 * b1 + a2 * b2; }
  static T scale(T frac, T len) { return frac * len; }
  static T r(T v) { return v; }
  static T len(T v) { return v; }
  static T rot(T v) { return v; }
  static Vec vec(T x, T y, T z) { return {x, y, z}; }
  static T get(const Vec& v, int axis) { return axis == 0 ? v.x : (axis == 1 ? v.y : v.z); }
};

// The fixed-point hand's exact values in T.
template <typename T>
HandShapeT<FloatKinematics<T>> to_float(const HandShapeQ& q) {
  using K = FloatKinematics<T>;
  const auto pos = [](Pos p) { return static_cast<T>(std::ldexp(p.raw, -16)); };
  const auto unit = [](Unit u) { return static_cast<T>(std::ldexp(u.raw, -30)); };
  const auto vec = [&](const Vec3P& v) { return typename K::Vec{pos(v.x), pos(v.y), pos(v.z)}; };
  HandShapeT<K> s{};
  for (int d = 0; d < 5; ++d) {
    s.base[d] = vec(q.base[d]);
    for (int k = 0; k < 3; ++k) s.bone[d][k] = pos(q.bone[d][k]);
  }
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) s.thumb_rest[i][j] = unit(q.thumb_rest[i][j]);
  }
  s.palm_centre = vec(q.palm_centre);
  s.dorsum = vec(q.dorsum);
  for (int l = 0; l < kLocators; ++l) {
    s.locator_fraction[l] = unit(q.locator_fraction[l]);
    s.locator_height[l] = pos(q.locator_height[l]);
  }
  return s;
}

template <typename T>
struct FloatBishop {
  struct Point {
    T x, y, z;
  };
  using Curv = T;  // 1/mm
  using R = T;
  T one() const { return T(1); }
  T r(T k) const { return k; }
  T half_sum(T x, T y) const { return (x + y) / T(2); }
  T mul(T x, T y) const { return x * y; }
  void arc(T t2, T* a, T* b) const {  // sin t / t and (1 - cos t) / t^2
    const T t = std::sqrt(t2);
    if (t < T(1e-3)) {  // series: the closed forms cancel
      *a = T(1) - t2 / T(6) + t2 * t2 / T(120);
      *b = T(0.5) - t2 / T(24) + t2 * t2 / T(720);
    } else {
      *a = std::sin(t) / t;
      *b = (T(1) - std::cos(t)) / t2;
    }
  }
  T dot(T a0, T b0, T a1, T b1, T a2, T b2) const { return a0 * b0 + a1 * b1 + a2 * b2; }
  T step(T a0, T b0, T a1, T b1, T a2, T b2) const { return dot(a0, b0, a1, b1, a2, b2); }
  Point point(const T (&p)[3]) const { return {p[0], p[1], p[2]}; }
};

}  // namespace fh::test
