// Per-frame inverse kinematics in fixed point: the reference's ik.solve_frame,
// term for term and weight for weight (host/fiberhand/ik/residuals.py).
//
// Every residual row is scaled as the reference stacks it (sqrt(w) x unit
// factor) and held in Q9.22 with its Jacobian row; J^T J, J^T r and the cost
// are exact int64 sums (rows and Jacobian entries are clamped to 32 units, so
// 128 rows cannot overflow: 2^54 x 2^7). The damped normal matrix is scaled
// by a power of two per column to a unit diagonal, factored by Cholesky in
// Q1.30 with the root ordered last (no fill-in: work on each row's envelope)
// and int64 arithmetic that bounds instead of checking every operation, and
// the right-hand side shares one exponent. Levenberg-Marquardt damping mu =
// 10^k follows the reference's schedule; the iteration count is bounded by
// kIkIterations. A trial step costs FK, the nearest search and the residuals;
// J^T J is formed only where a solve needs it. No allocation; about 1.2 M
// Cortex-M4 instructions for a typical tracked frame, 2.1 M at the bound.
#pragma once

#include <cstdint>

#include "handmodel/forward.hpp"

namespace fh {

constexpr int kIkIterations = 10;
constexpr int kIkMaxFiberPoints = 256;
constexpr int kDistalDirectionSamples = 5;  // paper: d = unit(x_N - x_{N-5})
constexpr int kIkMaxFree = 26;              // root 6 + 5 digits x 4 (wrist held)
constexpr int kIkRowFracBits = 22;

// p_palm = R p_hub + t: where the hub sits on the hand (the calibration's placement).
struct HubPlacementQ {
  Unit r[3][3];
  Pos t[3];
};

// Everything the IK needs that does not change between frames.
struct IkModel {
  HandShapeQ shape;
  Unit dorsum_r[3][3];  // target dorsum rotation in the hub frame, R^T
  Vec3P dorsum_p;       // target dorsum position, R^T (dorsum - t)
  int32_t cold_start[kParameters];  // palm on the placement, digits straight
};

void make_ik_model(const HandShapeQ& shape, const HubPlacementQ& placement, IkModel* out);

// Registered fibers in the hub frame, n points each (proximal first); nullptr
// where the digit has no fiber this frame.
struct IkFibers {
  const Vec3P* points[5] = {nullptr, nullptr, nullptr, nullptr, nullptr};
  int n = 0;
};

struct IkResult {
  int32_t theta[kParameters];
  Pos digit_rms[5];  // RMS of distal and locator-to-fiber distances (0 when absent)
  int64_t cost;      // the weighted objective, LSB 2^-44
  int iterations;
  bool converged;
  bool solved;       // false: bad input (no fiber, n out of range); theta = initial
};

// The nearest point of a fiber to a spline locator (nearest_on_polyline):
// a sample, or the foot inside a segment with the segment's unit tangent.
struct IkFoot {
  Vec3P point;
  bool on_segment;
  Unit tangent[3];
};

// A fiber's samples in blocks with their bounding boxes, so the nearest
// search visits the few blocks that can hold the nearest sample.
constexpr int kIkSearchBlock = 16;
constexpr int kIkSearchBlocks = kIkMaxFiberPoints / kIkSearchBlock;
struct IkFiberIndex {
  int32_t lo[kIkSearchBlocks][3];
  int32_t hi[kIkSearchBlocks][3];
};

// What the residual rows need (eq's accumulator): the cost alone (a trial
// step), J^T r too (the final gradient test), or J^T J as well (a solve).
enum class IkNeed { kCost, kGradient, kNormal };

// Scratch kept by the caller (about 18 KB).
struct IkWorkspace {
  struct Normal {
    int64_t h[kIkMaxFree][kIkMaxFree];
    int64_t g[kIkMaxFree];
    int64_t cost;
  } eq;  // at the current theta (J^T J only when a solve needs it)
  int32_t a[kIkMaxFree][kIkMaxFree];  // scaled damped matrix, then its Cholesky factor
  int32_t x[kIkMaxFree];
  // FK and the spline locators' feet at the current theta and at a trial step
  // (swapped when the step is taken); at the end pose is the result's.
  HandPoseQ pose;
  HandPoseQ trial_pose;
  IkFoot feet[2][kLocators];
  int hint[kLocators];  // nearest fiber sample per locator, between evaluations
  IkFiberIndex index[5];
};

// The parameters the solve moves: the root and the joints of digits with a
// fiber (the wrist is held); slot[p] is p's index among them or -1.
struct FreeSet {
  int n;
  int8_t slot[kParameters];
  bool angle[kIkMaxFree];
  int param[kIkMaxFree];
};
void select_free(const IkFibers& fibers, FreeSet* out);

// The objective at theta (LSB 2^-44), leaving J^T J and J^T r over the free
// parameters in ws->eq (for diagnosis and the gradient test).
int64_t ik_objective(const IkModel& model, const IkFibers& fibers,
                     const int32_t (&theta)[kParameters], const int32_t* previous,
                     IkWorkspace* ws);

// The numeric policy of the IK's linear algebra: solve (H + 10^mu_exp diag(H)
// + 1e-12 I) step = -g for the n free parameters, from the exact int64 normal
// equations (LSB 2^-44; angle[i]: parameter i is an angle), writing the step
// in theta's raw units; false when the solve fails (the caller then damps
// more). The firmware's is fixed_damped_step (power-of-two scaled Cholesky
// in Q1.30, block-floating substitution, int64 only); tests plug in float and
// double versions to separate the fixed-point solve's error from the rest.
using DampedStepFn = bool (*)(const IkWorkspace::Normal& eq, int n, int mu_exp,
                              const bool* angle, IkWorkspace* ws, int32_t* step);
bool fixed_damped_step(const IkWorkspace::Normal& eq, int n, int mu_exp, const bool* angle,
                       IkWorkspace* ws, int32_t* step);

// initial: starting theta (the previous solution, or model.cold_start).
// previous: the previous solution when the previous-frame term applies, else nullptr.
void solve_ik(const IkModel& model, const IkFibers& fibers, const int32_t (&initial)[kParameters],
              const int32_t* previous, IkWorkspace* ws, IkResult* out,
              DampedStepFn solve = fixed_damped_step);

}  // namespace fh
