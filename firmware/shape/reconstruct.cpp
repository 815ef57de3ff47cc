#include "shape/reconstruct.hpp"

#include "shape/fill.hpp"

namespace fh {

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
  for (int i = 0; i < gen::kShapePoints; ++i) {
    int64_t s1 = 0;
    int64_t s2 = 0;
    for (int k = 0; k < gen::kGratings; ++k) {
      s1 += int64_t{gen::kInterp[i][k]} * g.k1[k];
      s2 += int64_t{gen::kInterp[i][k]} * g.k2[k];
    }
    ws->k1[i] = saturate32(shift_round(s1, 30));
    ws->k2[i] = saturate32(shift_round(s2, 30));
  }
  if (integrate_bishop(ws->k1, ws->k2, gen::kShapePoints, points, frac_bits) != BishopStatus::kOk) {
    return ShapeStatus::kCurvatureTooLarge;
  }
  return ShapeStatus::kOk;
}

}  // namespace fh
