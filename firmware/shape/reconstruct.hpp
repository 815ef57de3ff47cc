// One fiber's shape from one frame of wavelengths (the reference's
// shape.reconstruct.reconstruct_shape): per-grating curvature, the reference's
// missing-grating policy, missing gratings filled by the spline through the
// valid ones (shape/fill.hpp), the compiled-in spline to 1 mm samples (its
// second derivatives by one sweep, then four products per sample), Bishop
// integration. Cost on the Cortex-M4: about 57 K instructions per fiber (the
// Bishop steps 40 K, the spline 11 K), no allocation.
#pragma once

#include <cstdint>

#include "numerics/kabsch.hpp"
#include "shape/bishop.hpp"
#include "shape/grating_curvature.hpp"

namespace fh {

constexpr int kMaxConsecutiveMissing = 3;  // as the reference

enum class ShapeStatus : uint8_t {
  kOk,
  kTooManyMissing,     // more than a third of the gratings
  kEndsMissing,        // both distal or both proximal gratings
  kMissingRun,         // more than kMaxConsecutiveMissing adjacent gratings
  kCurvatureTooLarge,  // a bend under 1 mm radius
};

const char* to_string(ShapeStatus s);

struct ShapeWorkspace {
  GratingCurvature gratings;
  int32_t k1[gen::kShapePoints];
  int32_t k2[gen::kShapePoints];
};

// points: gen::kShapePoints, fiber-local (sample 0 at the origin), with
// frac_bits fraction bits (integrate_bishop: 16 = Pos, 20 for registration).
[[nodiscard]] ShapeStatus reconstruct_shape(
    const int32_t (&wavelengths)[gen::kCores][gen::kGratings],
    const bool (&valid)[gen::kCores][gen::kGratings], Vec3P* points, ShapeWorkspace* ws,
    int frac_bits = 16);

}  // namespace fh
