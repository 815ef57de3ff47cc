// Bishop-frame integration of sampled curvature (the reference's
// shape.bishop.integrate_bishop): each 1 mm step is a circular arc with the
// mean curvature of its ends, turned by the Rodrigues rotation about T x kappa
// and advanced by the exact chord. sin t / t and (1 - cos t) / t^2 come from
// their even series in t^2 = |kappa|^2 ds^2, so no square root or angle is
// needed; a bend under 16 mm radius is taken in 2..16 equal substeps (the same
// arc), so every rotation is small and each product is one 32-bit high-word
// multiply (SMMULR/SMMLAR on the Cortex-M4); frames are Q1.30, positions
// accumulate in int64 at 2^-32 mm. Cost: about 160 Cortex-M4 instructions per
// 1 mm sample (Q8.23 points), no allocation.
#pragma once

#include <cstdint>

#include "numerics/kabsch.hpp"

namespace fh {

constexpr int kMaxShapeSamples = 512;
// |kappa| of 1 /mm or more (a bend radius of 1 mm or less) is not a fiber; the
// series error below it is under 3e-8, and a step's mean curvature
// k_i + k_{i+1} fits int32 in Q0.31.
constexpr int32_t kMaxBishopCurvatureQ30 = (int32_t{1} << 30) - 1;

enum class BishopStatus : uint8_t { kOk, kTooFewSamples, kTooManySamples, kCurvatureTooLarge,
                                    kBadFormat };

// k1, k2: n samples 1 mm apart (1/mm, Q1.30). points: n outputs, sample 0 at
// the origin, T0 = +x, N1 = +y, N2 = +z (as the reference). frac_bits (16..24):
// the points' format, Q15.16 by default; Q8.23 keeps what registration's
// curvature needs (coordinates saturate at +-256 mm; n <= 256 stays inside).
[[nodiscard]] BishopStatus integrate_bishop(const int32_t* k1, const int32_t* k2, int n,
                                            Vec3P* points, int frac_bits = 16);

// The same for a caller that has bounded its input: 1 <= n <= kMaxShapeSamples,
// every |k| <= kMaxBishopCurvatureQ30, frac_bits 16..24 (not checked again).
void integrate_bishop_bounded(const int32_t* k1, const int32_t* k2, int n, Vec3P* points,
                              int frac_bits);

}  // namespace fh
