// The Bishop-frame integration written once over a numeric policy B (the
// reference's shape.bishop.integrate_bishop): each 1 mm step is a circular
// arc with the mean curvature c = (c1, c2) of its ends, turned by the
// Rodrigues rotation R = I + a [w]x + b [w]x^2 about w = T x kappa and
// advanced by the exact chord (a, b c1, b c2), with a = sin t / t and
// b = (1 - cos t) / t^2, t = |c| ds.
//
// The frame F = [T | N1 | N2] times R, written out with the curvature vector
// K = c1 N1 + c2 N2 (world): T' = T + a K - b t^2 T, N1' = N1 - a c1 T - b c1 K,
// N2' = N2 - a c2 T - b c2 K, and the chord is a T + b K. That is the
// reference's step exactly (no approximation), with 10 products per world axis
// instead of the 3x3 product's 12 and the rotation matrix's own.
//
// A step may be taken as n equal substeps (the same curvature over 1/n mm
// each: exactly the same arc), so a fixed-point policy can keep every step's
// rotation small and its formats tight.
//
// B supplies: Curv (a curvature sample), C (a step's mean curvature), R (frame
// entry and step scalar), P (position accumulator), Point, Split (c1, c2: one
// substep's rotation vector, n: substeps, h: a substep chord's weight), one(),
// mean(Curv, Curv) -> C, split(c1, c2) -> Split, arc(c1, c2, &a, &b, &bt2)
// (bt2 = b t^2), neg(x), scale(x, c) = x c, dot2(c1, x1, c2, x2) = c1 x1 + c2 x2,
// mac(x, a0, b0, a1, b1) = x + a0 b0 + a1 b1, step(h, a0, b0, a1, b1) = h (a0 b0
// + a1 b1) as a position increment, and point(p[3]). bishop.cpp's FixedBishop
// is the firmware's; tests run floating-point policies on the same source.
#pragma once

#include "shape/bishop.hpp"

namespace fh {

constexpr int kMaxBishopSubsteps = 16;

// points[0] = origin; T0 = +x, N1 = +y, N2 = +z. n is checked by the caller.
// Cost: n - 1 steps (substeps) of 41 products each, no allocation.
template <class B>
void integrate_bishop_t(const B& pol, const typename B::Curv* k1, const typename B::Curv* k2,
                        int n, typename B::Point* points) {
  using R = typename B::R;
  using P = typename B::P;
  const R one = pol.one();
  const R zero{};
  // World components (rows) of the frame's columns.
  R t[3] = {one, zero, zero};
  R n1[3] = {zero, one, zero};
  R n2[3] = {zero, zero, one};
  P p[3] = {P{}, P{}, P{}};
  points[0] = pol.point(p);
  for (int i = 0; i < kMaxShapeSamples - 1; ++i) {
    if (i + 1 >= n) break;
    const typename B::Split sp = pol.split(pol.mean(k1[i], k1[i + 1]), pol.mean(k2[i], k2[i + 1]));
    for (int sub = 0; sub < kMaxBishopSubsteps; ++sub) {
      if (sub >= sp.n) break;
      R a{}, b{}, bt2{};
      pol.arc(sp.c1, sp.c2, &a, &b, &bt2);
      const R nbt2 = pol.neg(bt2);
      const R nac1 = pol.neg(pol.scale(a, sp.c1));
      const R nac2 = pol.neg(pol.scale(a, sp.c2));
      const R nbc1 = pol.neg(pol.scale(b, sp.c1));
      const R nbc2 = pol.neg(pol.scale(b, sp.c2));
      for (int row = 0; row < 3; ++row) {
        const R tr = t[row];
        const R kr = pol.dot2(sp.c1, n1[row], sp.c2, n2[row]);
        p[row] += pol.step(sp.h, a, tr, b, kr);  // with the frame at the step's start
        t[row] = pol.mac(tr, a, kr, nbt2, tr);
        n1[row] = pol.mac(n1[row], nac1, tr, nbc1, kr);
        n2[row] = pol.mac(n2[row], nac2, tr, nbc2, kr);
      }
    }
    points[i + 1] = pol.point(p);
  }
}

}  // namespace fh
