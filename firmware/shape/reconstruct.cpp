#include "shape/reconstruct.hpp"

#include <initializer_list>

#include "shape/fill.hpp"

namespace fh {
namespace {

constexpr int kKnots = gen::kGratings;
static_assert(gen::kSplineFirst[0] == 0 && gen::kSplineFirst[kKnots - 1] == gen::kShapePoints,
              "the spline's intervals cover the samples");

// Ties up: their direction is immaterial here, and it is cheaper than shift_round.
int32_t round30(int64_t v) { return static_cast<int32_t>(shift_round_up(v, 30)); }

// The second derivatives M_1 .. M_{n-2} of the not-a-knot spline through the
// knot values y (gen::kSplineSweep, one Thomas sweep of the constant system).
// |y| <= 2^30 keeps each sum inside int64 and each M inside int32 (the
// generator checks both bounds). Cost: 5 products per knot.
void second_derivatives(const int32_t (&y)[kKnots], int32_t (&m)[kKnots]) {
  int32_t rp = 0;
  for (int i = 1; i + 1 < kKnots; ++i) {
    const int32_t(&e)[5] = gen::kSplineSweep[i - 1];
    rp = round30(int64_t{e[0]} * y[i - 1] + int64_t{e[1]} * y[i] + int64_t{e[2]} * y[i + 1] -
                 int64_t{e[3]} * rp);
    m[i] = rp;
  }
  for (int i = kKnots - 3; i >= 1; --i) {
    m[i] = round30(int64_t{m[i]} * (int64_t{1} << 30) -
                   int64_t{gen::kSplineSweep[i - 1][4]} * m[i + 1]);
  }
}

// One curvature component from the gratings to the 1 mm samples: the
// compiled-in spline (the reference's interpolation_matrix, factored), four
// products per sample with the interval's four values held, instead of one
// product per grating. Needs |values| <= 2^30; the results then stay below
// 2^31 (generator-checked).
void spline_to_samples(const int32_t (&grating)[kKnots], int32_t* out) {
  int32_t y[kKnots];
  int32_t m[kKnots] = {};  // M_0, M_{n-1} stay unused: folded into the end intervals
  for (int i = 0; i < kKnots; ++i) y[i] = grating[gen::kKnotGrating[i]];
  second_derivatives(y, m);
  for (int j = 0; j + 1 < kKnots; ++j) {
    const int32_t y0 = y[j], y1 = y[j + 1], m0 = m[gen::kSplineM[j]], m1 = m[gen::kSplineM[j] + 1];
    // Bounded by the table's constants: kSplineFirst rises to kShapePoints.
    for (int i = gen::kSplineFirst[j]; i < gen::kSplineFirst[j + 1]; ++i) {
      const int32_t(&w)[4] = gen::kSplineCoef[i];
      out[i] = round30(int64_t{w[0]} * y0 + int64_t{w[1]} * y1 + int64_t{w[2]} * m0 +
                       int64_t{w[3]} * m1);
    }
  }
}

}  // namespace

const char* to_string(ShapeStatus s) {
  switch (s) {
    case ShapeStatus::kOk: return "ok";
    case ShapeStatus::kTooManyMissing: return "more than a third of the gratings missing";
    case ShapeStatus::kEndsMissing: return "both gratings at one end missing";
    case ShapeStatus::kMissingRun: return "more than 3 adjacent gratings missing";
    case ShapeStatus::kCurvatureTooLarge: return "bend tighter than 1 mm radius";
  }
  return "unknown";
}

ShapeStatus reconstruct_shape(const int32_t (&wavelengths)[gen::kCores][gen::kGratings],
                              const bool (&valid)[gen::kCores][gen::kGratings], Vec3P* points,
                              ShapeWorkspace* ws, int frac_bits) {
  GratingCurvature& g = ws->gratings;
  grating_curvature(wavelengths, valid, &g);
  // The reference's missing policy, in its order.
  int count = 0;
  int run = 0;
  int longest = 0;
  for (int k = 0; k < gen::kGratings; ++k) {
    count += g.missing[k] ? 1 : 0;
    run = g.missing[k] ? run + 1 : 0;
    longest = run > longest ? run : longest;
  }
  if (3 * count > gen::kGratings) return ShapeStatus::kTooManyMissing;
  if ((g.missing[0] && g.missing[1]) ||
      (g.missing[gen::kGratings - 1] && g.missing[gen::kGratings - 2])) {
    return ShapeStatus::kEndsMissing;
  }
  if (longest > kMaxConsecutiveMissing) return ShapeStatus::kMissingRun;
  if (count > 0 && !(fill_missing(g.missing, g.k1) && fill_missing(g.missing, g.k2))) {
    return ShapeStatus::kTooManyMissing;
  }
  // A grating value is a sample of the spline (knots at whole mm), so beyond
  // the Bishop bound it would be refused there; refused here, it bounds the
  // spline's sums. Knots within 2^-kSplineGainBits of the bound keep every
  // sample within it, and then the samples need no check of their own.
  uint32_t largest = 0;
  for (int k = 0; k < gen::kGratings; ++k) {
    for (int32_t v : {g.k1[k], g.k2[k]}) {
      const uint32_t mag = v < 0 ? 0U - static_cast<uint32_t>(v) : static_cast<uint32_t>(v);
      largest = mag > largest ? mag : largest;
    }
  }
  constexpr uint32_t kMax = kMaxBishopCurvatureQ30;
  if (largest > kMax) return ShapeStatus::kCurvatureTooLarge;
  spline_to_samples(g.k1, ws->k1);
  spline_to_samples(g.k2, ws->k2);
  if (largest <= (kMax >> gen::kSplineGainBits) && frac_bits >= 16 && frac_bits <= 24) {
    integrate_bishop_bounded(ws->k1, ws->k2, gen::kShapePoints, points, frac_bits);
  } else if (integrate_bishop(ws->k1, ws->k2, gen::kShapePoints, points, frac_bits) !=
             BishopStatus::kOk) {
    return ShapeStatus::kCurvatureTooLarge;
  }
  return ShapeStatus::kOk;
}

}  // namespace fh
