// The Bishop-frame integration written once over a numeric policy B (the
// reference's shape.bishop.integrate_bishop): each 1 mm step is a circular
// arc with the mean curvature of its ends, turned by the Rodrigues rotation
// about T x kappa and advanced by the exact chord, from a = sin t / t and
// b = (1 - cos t) / t^2.
//
// B supplies: Curv (a curvature sample), R (working scalar), Point, one(),
// r(Curv), half_sum(x, y), mul(x, y), arc(t2, &a, &b), dot(a0,b0,a1,b1,a2,b2)
// (a frame product entry), step(...) (the same sum as a position increment)
// and point(p[3]). bishop.cpp's FixedBishop is the firmware's; tests run a
// floating-point policy on the same source.
#pragma once

#include "shape/bishop.hpp"

namespace fh {

// points[0] = origin; T0 = +x, N1 = +y, N2 = +z. n is checked by the caller.
template <class B>
void integrate_bishop_t(const B& pol, const typename B::Curv* k1, const typename B::Curv* k2,
                        int n, typename B::Point* points) {
  using R = typename B::R;
  const R one = pol.one();
  const R zero{};
  R f[3][3] = {{one, zero, zero}, {zero, one, zero}, {zero, zero, one}};
  R p[3] = {zero, zero, zero};
  points[0] = pol.point(p);
  for (int i = 0; i < kMaxShapeSamples - 1; ++i) {
    if (i + 1 >= n) break;
    // Mean curvature of the step (ds = 1 mm): w = (0, -k2, k1), t^2 = k1^2 + k2^2.
    const R c1 = pol.half_sum(pol.r(k1[i]), pol.r(k1[i + 1]));
    const R c2 = pol.half_sum(pol.r(k2[i]), pol.r(k2[i + 1]));
    const R wy = -c2;
    const R wz = c1;
    const R t2 = pol.mul(c1, c1) + pol.mul(c2, c2);
    R a{}, b{};
    pol.arc(t2, &a, &b);
    const R r[3][3] = {
        {one - pol.mul(b, pol.mul(wy, wy) + pol.mul(wz, wz)), -pol.mul(a, wz), pol.mul(a, wy)},
        {pol.mul(a, wz), one - pol.mul(b, pol.mul(wz, wz)), pol.mul(b, pol.mul(wy, wz))},
        {-pol.mul(a, wy), pol.mul(b, pol.mul(wy, wz)), one - pol.mul(b, pol.mul(wy, wy))},
    };
    const R chord[3] = {a, pol.mul(b, c1), pol.mul(b, c2)};  // mm, in the frame
    for (int row = 0; row < 3; ++row) {  // step with the frame at the step's start
      p[row] += pol.step(f[row][0], chord[0], f[row][1], chord[1], f[row][2], chord[2]);
    }
    R g[3][3];
    for (int row = 0; row < 3; ++row) {
      for (int col = 0; col < 3; ++col) {
        g[row][col] = pol.dot(f[row][0], r[0][col], f[row][1], r[1][col], f[row][2], r[2][col]);
      }
    }
    for (int row = 0; row < 3; ++row) {
      for (int col = 0; col < 3; ++col) f[row][col] = g[row][col];
    }
    points[i + 1] = pol.point(p);
  }
}

}  // namespace fh
