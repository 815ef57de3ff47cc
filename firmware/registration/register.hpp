// Algorithm 1 in fixed point: one reconstructed fiber registered to a tunnel
// table (the reference's registration.register_fiber, stage for stage).
//
// Upsample x m, circumcircle curvature, sliding curvature misfit over the
// searched start range (exact integer sums of squared differences; the
// ordering equals the reference's RMSE ordering), relative minima judged
// against the samples just outside the range, Kabsch on each candidate,
// lowest residual wins (ties to the lower index).
#pragma once

#include <cstdint>

#include "numerics/kabsch.hpp"
#include "registration/tunnel_table.hpp"
#include "registration/upsample.hpp"

namespace fh {

constexpr int kMaxFiberPoints = 256;
// What the device registers: tables up to x4 upsampling with templates of up
// to 512 points (the built-in glove's x3 tables hold 106..322), so the
// workspace is sized for that (about 45 KB), not for the table format's
// x8 / 2048 points (193 KB). Larger tables are refused (kTableTooLarge).
constexpr int kMaxRegisterMultiplier = 4;
constexpr int kMaxRegisterTemplate = 512;
static_assert(kMaxFiberPoints <= kMaxSplineKnots, "the spline takes a whole fiber");
static_assert(kMaxRegisterMultiplier <= kMaxMultiplier && kMaxRegisterTemplate <= kMaxTemplatePoints &&
                  kMaxRegisterTemplate <= kKabschMaxPoints,
              "the device's bounds lie inside the table format's and Kabsch's");
constexpr int kMaxFiberUpsampled = (kMaxFiberPoints - 1) * kMaxRegisterMultiplier + 1;

// Whether the device's workspaces hold a registration on this table (larger
// tables are refused as kTableTooLarge, already when a calibration is written).
constexpr bool registrable(const TunnelTableView& t) {
  return t.multiplier <= kMaxRegisterMultiplier && t.n_points <= kMaxRegisterTemplate;
}
// Candidates scored per frame; more relative minima than this keep the
// lowest-misfit ones (a fiber in a tunnel shows a handful).
constexpr int kMaxCandidates = 32;

enum class RegisterStatus : uint8_t {
  kOk,
  kTooFewPoints,
  kTooManyPoints,
  kEmptyRange,     // window does not overlap the digit's range
  kFiberTooShort,  // the range needs more upsampled points than the fiber has
  kBadFiber,       // spline or curvature refused the points (spikes, far apart)
  kKabschFailed,
  kTableTooLarge,  // multiplier or template beyond kMaxRegisterMultiplier / kMaxRegisterTemplate
};

const char* to_string(RegisterStatus s);

// The result of register_kernel.hpp's register_fiber_t for a policy's types.
template <class Transform, class Ssr>
struct RegistrationOf {
  RegisterStatus status = RegisterStatus::kEmptyRange;
  int start_index = -1;       // upsampled
  Transform transform = {};   // p_hub = R p_local + t
  Ssr ssr = {};               // rigid-fit residual of the winner
  int lo = 0, hi = -1;        // searched range
  int n_candidates = 0;
};

// The firmware's: ssr in raw^2 of the Q15.16 fit (mm^2 2^32).
using Registration = RegistrationOf<RigidTransform, int64_t>;

// Scratch space (45 KB), kept by the caller: no heap, no big stack.
// Fraction bits of the upsampled fiber the curvature is taken from. Q8.23
// (+-256 mm, enough for a 251 mm fiber from its proximal end): the rounding
// noise of points 1/3 mm apart moves the curvature misfit by about 1e-5 of
// itself at Q11.20, the size of the gap between two neighbouring placements
// in the rare near-ties; at Q8.23 it is 8x smaller (Q15.16: 2.7 % of start
// indices differed from the reference).
constexpr int kCurvatureFracBits = 23;

struct RegisterWorkspace {
  Vec3P up[kMaxFiberUpsampled];       // Q15.16, for the rigid fits
  Vec3P up_fine[kMaxFiberUpsampled];  // Q8.23, for the curvature
  int32_t kappa[kMaxFiberUpsampled];  // in the misfit's unit, 2^-26 /mm
  union {  // the spline's scratch is done with before the misfit is written
    uint64_t cost[kMaxFiberUpsampled];
    UpsampleScratch spline;
  };
  Vec3P segment_hub[kMaxRegisterTemplate];  // the template points
  int32_t template_kappa[kMaxRegisterTemplate];  // the template curvature, decoded once
};

// window_lo/hi: inclusive upsampled window, or -1/-1 for the digit's range.
// frac_bits (16..kCurvatureFracBits): the points' format; Q8.23 points (from
// reconstruct_shape) give the curvature their full precision.
[[nodiscard]] Registration register_fiber(const Vec3P* points, int n,
                                          const TunnelTableView& table, int window_lo,
                                          int window_hi, RegisterWorkspace* ws,
                                          int frac_bits = 16);

// p_hub = R p + t for n points (rounded, saturated); in may be out (in place).
void apply_transform(const RigidTransform& x, const Vec3P* in, int n, Vec3P* out);

}  // namespace fh
