// Bishop-frame integration of sampled curvature (the reference's
// shape.bishop.integrate_bishop): each 1 mm step is a circular arc with the
// mean curvature of its ends, turned by the Rodrigues rotation about T x kappa
// and advanced by the exact chord. sin t / t and (1 - cos t) / t^2 come from
// their even series in t^2 = |kappa|^2 ds^2, so no square root or angle is
// needed; frames are Q1.30, positions accumulate in int64 at 2^-32 mm.
#pragma once

#include <cstdint>

#include "numerics/kabsch.hpp"

namespace fh {

constexpr int kMaxShapeSamples = 512;
// |kappa| above 1 /mm (a bend radius under 1 mm) is not a fiber; the series
// error there is still below 3e-8.
constexpr int32_t kMaxBishopCurvatureQ30 = int32_t{1} << 30;

enum class BishopStatus : uint8_t { kOk, kTooFewSamples, kTooManySamples, kCurvatureTooLarge,
                                    kBadFormat };

// k1, k2: n samples 1 mm apart (1/mm, Q1.30). points: n outputs, sample 0 at
// the origin, T0 = +x, N1 = +y, N2 = +z (as the reference). frac_bits (16..24):
// the points' format, Q15.16 by default; Q8.23 keeps what registration's
// curvature needs (coordinates must then stay within +-2048 mm).
[[nodiscard]] BishopStatus integrate_bishop(const int32_t* k1, const int32_t* k2, int n,
                                            Vec3P* points, int frac_bits = 16);

}  // namespace fh
