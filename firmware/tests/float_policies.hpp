// Floating-point numeric policies for the kernels written over one
// (handmodel/kinematics.hpp, shape/bishop_kernel.hpp,
// registration/register_kernel.hpp, ik/ik_kernel.hpp), for the tests only:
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
#include <Eigen/Cholesky>

#include "generated/fiber_constants.hpp"
#include "ik/ik_kernel.hpp"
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
  using C = T;
  using R = T;
  using P = T;
  struct Split {
    T c1, c2;
    int n;
    T h;
  };
  T one() const { return T(1); }
  T mean(T x, T y) const { return (x + y) / T(2); }
  Split split(T c1, T c2) const { return {c1, c2, 1, T(1)}; }
  T neg(T x) const { return -x; }
  T scale(T x, T c) const { return x * c; }
  // sin t / t, (1 - cos t) / t^2 and 1 - cos t for t^2 = c1^2 + c2^2.
  void arc(T c1, T c2, T* a, T* b, T* bt2) const {
    const T t2 = c1 * c1 + c2 * c2;
    const T t = std::sqrt(t2);
    if (t < T(1e-3)) {  // series: the closed forms cancel
      *a = T(1) - t2 / T(6) + t2 * t2 / T(120);
      *b = T(0.5) - t2 / T(24) + t2 * t2 / T(720);
    } else {
      *a = std::sin(t) / t;
      *b = (T(1) - std::cos(t)) / t2;
    }
    *bt2 = *b * t2;
  }
  T dot2(T a0, T b0, T a1, T b1) const { return a0 * b0 + a1 * b1; }
  T mac(T x, T a0, T b0, T a1, T b1) const { return x + a0 * b0 + a1 * b1; }
  T step(T h, T a0, T b0, T a1, T b1) const { return h * (a0 * b0 + a1 * b1); }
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

  static void misfit(Workspace* ws, int first, int last, int nk) {
    for (int j = first; j <= last; ++j) {
      T sum = T(0);
      for (int i = 0; i < nk; ++i) {
        const T e = ws->kappa[j + i] - ws->template_kappa[i];
        sum += e * e;
      }
      ws->cost[j] = sum;
    }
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

// The IK in T, term for term as the reference's residuals.py / solver.py:
// rows sqrt(w) x unit factor, Eigen's LLT for the damped solve, the strict
// "no increase" acceptance and the 1e-7 / 1e-10 convergence tests.
template <typename T>
struct FloatIk {
  using K = FloatKinematics<T>;
  using Vec = typename K::Vec;
  using Pose = HandPoseT<K>;
  using Param = T;
  using Step = T;
  struct FiberIndex {};  // the nearest search is a plain scan
  struct Model {
    HandShapeT<K> shape;
    T dorsum_r[3][3];
    Vec dorsum_p;
    T cold_start[kParameters];
  };
  struct Fibers {
    const Vec* points[5] = {nullptr, nullptr, nullptr, nullptr, nullptr};
    int n = 0;
  };
  struct Result {
    T theta[kParameters];
    T digit_rms[5];
    T cost;
    int iterations;
    bool converged;
    bool solved;
  };
  struct Normal {
    T h[kIkMaxFree][kIkMaxFree];
    T g[kIkMaxFree];
    T cost;
  };
  struct Foot {
    Vec point;
    bool on_segment;
    T tangent[3];
  };
  struct Workspace {
    Normal eq;
    Pose pose;
    Pose trial_pose;
    Foot feet[2][kLocators];
    int hint[kLocators];
    FiberIndex index[5];
  };
  using Cost = T;
  using StepFn = bool (*)(const Normal&, int, int, const bool*, Workspace*, T*);
  static constexpr T kDistalPosition = T(0.1);                  // sqrt(1) x 0.1 cm/mm
  static constexpr T kSpline = T(0.070710678118654752);         // sqrt(0.5) x 0.1
  static constexpr T kDorsumRotation = T(3.1622776601683793);   // sqrt(10)
  static constexpr T kDorsumPosition = T(0.001);                // 0.1 x 0.01
  using V3 = Eigen::Matrix<T, 3, 1>;
  static V3 v(const Vec& p) { return V3(p.x, p.y, p.z); }
  static V3 axis(const Pose& pose, int p) {
    return V3(pose.joint_axis[p][0], pose.joint_axis[p][1], pose.joint_axis[p][2]);
  }
  static bool is_angle(int p) { return p < 3 || p > 5; }

  struct Row {
    T r = T(0);
    int n = 0;
    int param[kParameters];
    T j[kParameters];
    void add(int p, T x) {
      param[n] = p;
      j[n] = x;
      ++n;
    }
  };
  // The cost always; J^T r and J^T J into eq as need says (eq untouched for a cost).
  struct Accumulator {
    Normal* eq;
    const int8_t* slot;
    IkNeed need;
    T cost = T(0);
    bool jacobian() const { return need != IkNeed::kCost; }
    void add(const Row& row) {
      cost += row.r * row.r;
      if (need == IkNeed::kCost) return;
      for (int a = 0; a < row.n; ++a) {
        const int sa = slot[row.param[a]];
        if (sa < 0) continue;
        eq->g[sa] += row.j[a] * row.r;
        for (int b = 0; need == IkNeed::kNormal && b < row.n; ++b) {
          const int sb = slot[row.param[b]];
          if (sb >= 0) eq->h[sa][sb] += row.j[a] * row.j[b];
        }
      }
    }
  };
  static void forward(const HandShapeT<K>& shape, const T (&theta)[kParameters], Pose* pose) {
    forward_t<K>(shape, theta, pose);
  }
  static Accumulator accumulator(Normal* eq, const int8_t* slot, int n_free, IkNeed need) {
    for (int a = 0; need != IkNeed::kCost && a < n_free; ++a) {
      for (int b = 0; need == IkNeed::kNormal && b < n_free; ++b) eq->h[a][b] = T(0);
      eq->g[a] = T(0);
    }
    return Accumulator{eq, slot, need};
  }
  static void finish(Accumulator* acc) {
    if (acc->need != IkNeed::kCost) acc->eq->cost = acc->cost;
  }
  static T cost(const Accumulator& acc) { return acc.cost; }
  static V3 lever(const Vec& a, const Vec& b) { return v(a) - v(b); }
  static int moving(int digit, int segment, int (&out)[kParameters]) {
    int n = 0;
    for (int p = 0; p < 6; ++p) out[n++] = p;
    for (int k = 0; segment >= 0 && k < 2 + segment; ++k) {
      out[n++] = kDigitParameterStart + 4 * digit + k;
    }
    return n;
  }
  static V3 column(const Pose& pose, int p, const V3& point) {
    if (!is_angle(p)) return V3::Unit(p - 3);
    return axis(pose, p).cross(point - V3(pose.joint_origin[p].x, pose.joint_origin[p].y,
                                          pose.joint_origin[p].z));
  }
  static void point_rows(const Pose& pose, int digit, int segment, const Vec& point,
                         const V3& residual, T c, const T* tangent, Accumulator* acc) {
    int params[kParameters];
    const int np = moving(digit, segment, params);
    V3 cols[kParameters];
    for (int k = 0; k < np; ++k) {
      cols[k] = column(pose, params[k], v(point));
      if (tangent != nullptr) {
        const V3 t(tangent[0], tangent[1], tangent[2]);
        cols[k] -= t * t.dot(cols[k]);
      }
    }
    for (int a = 0; a < 3; ++a) {
      Row row;
      row.r = c * residual(a);
      for (int k = 0; k < np; ++k) row.add(params[k], c * cols[k](a));
      acc->add(row);
    }
  }
  static void axis_rows(const Pose& pose, int d, const Vec* f, int n, Accumulator* acc) {
    const V3 dir = (v(f[n - 1]) - v(f[n - 1 - kDistalDirectionSamples])).normalized();
    const V3 u(pose.segment_rotation[d][2][0][0], pose.segment_rotation[d][2][1][0],
               pose.segment_rotation[d][2][2][0]);
    int params[kParameters];
    const int np = moving(d, 2, params);
    for (int a = 0; a < 3; ++a) {
      Row row;
      row.r = u(a) - dir(a);
      for (int k = 0; k < np; ++k) {
        if (is_angle(params[k])) row.add(params[k], axis(pose, params[k]).cross(u)(a));
      }
      acc->add(row);
    }
  }
  static Foot nearest(const Vec* pts, int n, const Vec& yv, const FiberIndex& /*index*/,
                      int* /*hint*/) {
    const V3 y = v(yv);
    int best_i = 0;
    T best = (v(pts[0]) - y).squaredNorm();
    for (int i = 1; i < n; ++i) {
      const T d = (v(pts[i]) - y).squaredNorm();
      if (d < best) {
        best = d;
        best_i = i;
      }
    }
    Foot out{pts[best_i], false, {T(0), T(0), T(0)}};
    for (int side = 0; side < 2; ++side) {
      const int a = side == 0 ? best_i - 1 : best_i;
      if (a < 0 || a + 1 >= n) continue;
      const V3 seg = v(pts[a + 1]) - v(pts[a]);
      const T u = (y - v(pts[a])).dot(seg) / seg.squaredNorm();
      if (!(u > T(0) && u < T(1))) continue;
      const V3 q = v(pts[a]) + u * seg;
      const T d = (q - y).squaredNorm();
      if (d < best) {
        best = d;
        out.point = {q(0), q(1), q(2)};
        const V3 t = seg.normalized();
        out.on_segment = true;
        for (int c = 0; c < 3; ++c) out.tangent[c] = t(c);
      }
    }
    return out;
  }
  static void dorsum_rows(const Pose& pose, const Model& model, Accumulator* acc) {
    for (int i = 0; i < 3; ++i) {
      for (int c = 0; c < 3; ++c) {
        const V3 col(pose.palm[0][c], pose.palm[1][c], pose.palm[2][c]);
        Row row;
        row.r = kDorsumRotation * (pose.palm[i][c] - model.dorsum_r[i][c]);
        for (int p = 0; p < 3; ++p) row.add(p, kDorsumRotation * axis(pose, p).cross(col)(i));
        acc->add(row);
      }
    }
    V3 dorsum = v(pose.landmarks[0]);
    for (int i = 0; i < 3; ++i) {
      dorsum(i) += pose.palm[i][0] * model.shape.dorsum.x + pose.palm[i][1] * model.shape.dorsum.y +
                   pose.palm[i][2] * model.shape.dorsum.z;
    }
    const V3 dp = dorsum - v(model.dorsum_p);
    for (int a = 0; a < 4; ++a) {
      const int ax = a < 3 ? a : 2;
      Row row;
      row.r = kDorsumPosition * dp(ax);
      for (int p = 0; p < 6; ++p) row.add(p, kDorsumPosition * column(pose, p, dorsum)(ax));
      acc->add(row);
    }
  }
  static T limit(int32_t raw, int p) {
    if (raw == INT32_MIN) return -std::numeric_limits<T>::infinity();
    if (raw == INT32_MAX) return std::numeric_limits<T>::infinity();
    return static_cast<T>(std::ldexp(raw, is_angle(p) ? -28 : -16));
  }
  static void param_rows(const T (&theta)[kParameters], const T* previous, int p,
                         Accumulator* acc) {
    if (previous != nullptr) {
      const T c = is_angle(p) ? T(2) : T(0.2);  // sqrt(4), sqrt(4) x 0.1 cm/mm
      Row row;
      row.r = c * (theta[p] - previous[p]);
      row.add(p, c);
      acc->add(row);
    }
    const T hi = limit(gen::kUpperLimit[p], p), lo = limit(gen::kLowerLimit[p], p);
    const T over = theta[p] > hi ? theta[p] - hi : (theta[p] < lo ? theta[p] - lo : T(0));
    if (over != T(0)) {
      Row row;
      row.r = T(10) * over;
      row.add(p, T(10));
      acc->add(row);
    }
  }
  static void index_fiber(const Vec* /*f*/, int /*n*/, FiberIndex* /*index*/) {}
  static T add(T theta, T step) { return theta + step; }
  static bool small(T step, bool /*angle*/) { return std::fabs(step) < T(1e-7); }
  static bool accept(T cost_new, T cost_old) { return cost_new <= cost_old; }
  static bool gradient_small(T g) { return std::fabs(g) < T(1e-10); }
  static T zero_len() { return T(0); }
  static T rms(const Pose& pose, const Foot* feet, const Vec* f, int n, int d) {
    T sum = (v(pose.locators[d]) - v(f[n - 1])).squaredNorm();
    int count = 1;
    for (int role = 0; role < (d == 0 ? 1 : 2); ++role) {
      const int l = role == 0 ? 5 + d : 10 + d - 1;
      sum += (v(pose.locators[l]) - v(feet[l].point)).squaredNorm();
      ++count;
    }
    return std::sqrt(sum / T(count));
  }

  // The damped solve of the reference: (H + mu diag(H) + 1e-12 I) step = -g.
  static bool damped_step(const Normal& eq, int n, int mu_exp, const bool* /*angle*/,
                          Workspace* /*ws*/, T* step) {
    using Matrix = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, 0, kIkMaxFree, kIkMaxFree>;
    using Vector = Eigen::Matrix<T, Eigen::Dynamic, 1, 0, kIkMaxFree, 1>;
    const T mu = static_cast<T>(std::pow(10.0, mu_exp));
    Matrix a(n, n);
    Vector g(n);
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) a(i, j) = eq.h[i][j];
      a(i, i) += mu * eq.h[i][i] + T(1e-12);
      g(i) = -eq.g[i];
    }
    const Eigen::LLT<Matrix> llt(a);
    if (llt.info() != Eigen::Success) return false;
    const Vector x = llt.solve(g);
    for (int i = 0; i < n; ++i) step[i] = x(i);
    return true;
  }
};

}  // namespace fh::test
