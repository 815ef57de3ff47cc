// Floating-point numeric policies for the kernels written over one
// (handmodel/kinematics.hpp, shape/bishop_kernel.hpp,
// registration/register_kernel.hpp), for the tests only:
// the firmware libraries are built without floating point. Run beside the
// fixed-point policy on the same source they separate the algorithm's error
// (floating point against the reference) from fixed point's (fixed against
// floating point).
#pragma once

#include <cmath>
#include <limits>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/SVD>

#include "handmodel/forward.hpp"
#include "registration/register_kernel.hpp"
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

// Registration in T: the reference's not-a-knot spline (uniform knots: the
// end rows reduce to 6 M_1 = d_1, then a Thomas sweep), circumcircle
// curvature, squared-difference misfit, Kabsch by Eigen's SVD.
template <typename T>
struct FloatRegister {
  struct Point {
    T x, y, z;
  };
  struct Workspace {
    Point up[kMaxFiberUpsampled];
    T kappa[kMaxFiberUpsampled];
    T cost[kMaxFiberUpsampled];
    T template_kappa[kMaxTemplatePoints];
    Point tmpl[kMaxTemplatePoints];
  };
  using Cost = T;
  struct Transform {
    Eigen::Matrix<T, 3, 3> r;
    Eigen::Matrix<T, 3, 1> t;
  };
  using Ssr = T;
  using V3 = Eigen::Matrix<T, 3, 1>;

  static T infinity() { return std::numeric_limits<T>::infinity(); }
  static V3 v(const Point& p) { return V3(p.x, p.y, p.z); }

  bool upsample(const Point* pts, int n, int m, int /*first*/, int /*last*/, Workspace* ws) const {
    if (n < 4 || n > kMaxSplineKnots) return false;
    for (int axis = 0; axis < 3; ++axis) {
      T y[kMaxSplineKnots], mm[kMaxSplineKnots], cp[kMaxSplineKnots], dp[kMaxSplineKnots];
      for (int i = 0; i < n; ++i) y[i] = axis == 0 ? pts[i].x : (axis == 1 ? pts[i].y : pts[i].z);
      const auto d = [&y](int i) { return T(6) * (y[i - 1] - T(2) * y[i] + y[i + 1]); };
      mm[1] = d(1) / T(6);
      mm[n - 2] = d(n - 2) / T(6);
      if (n > 4) {
        T prev_c = T(0), prev_d = mm[1];
        for (int i = 2; i <= n - 3; ++i) {
          cp[i] = T(1) / (T(4) - prev_c);
          T rhs = d(i) - prev_d;
          if (i == n - 3) rhs -= mm[n - 2];
          dp[i] = rhs * cp[i];
          prev_c = cp[i];
          prev_d = dp[i];
        }
        mm[n - 3] = dp[n - 3];
        for (int i = n - 4; i >= 2; --i) mm[i] = dp[i] - cp[i] * mm[i + 1];
      }
      mm[0] = T(2) * mm[1] - mm[2];
      mm[n - 1] = T(2) * mm[n - 2] - mm[n - 3];
      const T mt = static_cast<T>(m);
      for (int i = 0; i < n - 1; ++i) {
        for (int k = 0; k < m; ++k) {
          const T t = static_cast<T>(k) / mt, r = T(1) - t;
          const T s = r * y[i] + t * y[i + 1] +
                      ((r * r * r - r) * mm[i] + (t * t * t - t) * mm[i + 1]) / T(6);
          Point& o = ws->up[i * m + k];
          (axis == 0 ? o.x : (axis == 1 ? o.y : o.z)) = s;
        }
      }
      Point& last = ws->up[(n - 1) * m];
      (axis == 0 ? last.x : (axis == 1 ? last.y : last.z)) = y[n - 1];
    }
    return true;
  }

  static bool curvature(Workspace* ws, int first, int count) {
    for (int i = 0; i + 2 < count; ++i) {
      const V3 a = v(ws->up[first + i]), b = v(ws->up[first + i + 1]), c = v(ws->up[first + i + 2]);
      const V3 u = b - a, w = c - a, vv = c - b;
      const T den = u.norm() * vv.norm() * w.norm();
      ws->kappa[first + i] = den > T(0) ? T(2) * u.cross(vv).norm() / den : T(0);
    }
    return true;
  }

  static void load_template(const TunnelTableView& table, Workspace* ws) {
    for (int i = 0; i + 2 < table.n_points; ++i) {
      ws->template_kappa[i] = static_cast<T>(std::ldexp(table.curvature_raw(i), -30));
    }
    for (int i = 0; i < table.n_points; ++i) {
      ws->tmpl[i] = {static_cast<T>(std::ldexp(table.point(i, 0).raw, -16)),
                     static_cast<T>(std::ldexp(table.point(i, 1).raw, -16)),
                     static_cast<T>(std::ldexp(table.point(i, 2).raw, -16))};
    }
  }

  static T misfit(const Workspace& ws, int j, int nk) {
    T sum = T(0);
    for (int i = 0; i < nk; ++i) {
      const T e = ws.kappa[j + i] - ws.template_kappa[i];
      sum += e * e;
    }
    return sum;
  }

  static bool fit(Workspace* ws, int j, int nt, Transform* x, T* ssr) {
    V3 cp = V3::Zero(), cq = V3::Zero();
    for (int i = 0; i < nt; ++i) {
      cp += v(ws->up[j + i]);
      cq += v(ws->tmpl[i]);
    }
    cp /= static_cast<T>(nt);
    cq /= static_cast<T>(nt);
    Eigen::Matrix<T, 3, 3> h = Eigen::Matrix<T, 3, 3>::Zero();
    for (int i = 0; i < nt; ++i) h += (v(ws->up[j + i]) - cp) * (v(ws->tmpl[i]) - cq).transpose();
    const Eigen::JacobiSVD<Eigen::Matrix<T, 3, 3>> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix<T, 3, 3> d = Eigen::Matrix<T, 3, 3>::Identity();
    d(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < T(0) ? T(-1) : T(1);
    x->r = svd.matrixV() * d * svd.matrixU().transpose();
    x->t = cq - x->r * cp;
    T s = T(0);
    for (int i = 0; i < nt; ++i) s += (x->r * v(ws->up[j + i]) + x->t - v(ws->tmpl[i])).squaredNorm();
    *ssr = s;
    return true;
  }
};

}  // namespace fh::test
