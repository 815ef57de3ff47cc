// Per-grating curvature from one fiber's Bragg wavelengths (the reference's
// shape.curvature.curvature_from_wavelengths): wavelength shifts times the
// compiled-in solve (generated/fiber_constants.hpp), exact int64 sums, one
// rounding. A grating with any core missing, or a shift beyond +-65 nm
// (not a peak of this fiber), is marked missing.
#pragma once

#include <cstdint>

#include "generated/fiber_constants.hpp"

namespace fh {

constexpr int64_t kMaxShiftQ8 = int64_t{1} << 24;  // 65.5 nm in pm x 2^8

struct GratingCurvature {
  int32_t common[gen::kGratings];  // common-mode strain, LSB 2^-30
  int32_t k1[gen::kGratings];      // 1/mm, LSB 2^-30 (along N1)
  int32_t k2[gen::kGratings];      // 1/mm, LSB 2^-30 (along N2)
  bool missing[gen::kGratings];
};

// wavelengths: [core][grating], pm x 2^8; valid: the interrogator's flags.
void grating_curvature(const int32_t (&wavelengths)[gen::kCores][gen::kGratings],
                       const bool (&valid)[gen::kCores][gen::kGratings], GratingCurvature* out);

}  // namespace fh
