// The IK algorithm written once over a numeric policy P (the reference's
// ik.solve_frame): which parameters are free, which residual terms enter for
// which locators, the Levenberg-Marquardt schedule, the iteration bound and
// the result. ik.cpp's FixedIk is the firmware's; tests run a double policy
// on the same source, so the fixed-point error of the whole IK is separable.
//
// Work per iteration: a trial step needs only its cost (FK, the nearest
// search, the residuals); the Jacobian and J^T J are formed at a point only
// when a solve needs them (a rejected step re-solves the same equations with
// more damping), and the feet of the last accepted point serve the report.
//
// P supplies the types (Model, Fibers, Result, Workspace with eq, pose,
// trial_pose, feet[2][], hint[] and index[5], Pose, Vec, Foot, FiberIndex,
// Param, Step, Cost, Normal) and the kernels:
//   forward(shape, theta, pose)                      the kinematics
//   accumulator(eq, slot, n_free, need)              rows -> cost (+ J^T r, J^T J by need)
//   cost(acc), finish(&acc)                          its cost; J^T J completed into eq
//   lever(a, b)                                      a - b
//   point_rows(pose, digit, segment, point, residual, weight, tangent, acc)
//   axis_rows(pose, digit, fiber, n, acc)            distal axis
//   index_fiber(fiber, n, index)                     once per frame, for nearest
//   nearest(fiber, n, y, index, hint)                point-to-polyline foot
//   dorsum_rows(pose, model, acc)                    orientation, position, plane
//   param_rows(theta, previous, p, acc)              previous frame, joint limits
//   add(theta_p, step_i), small(step_i, angle)       the update and its size
//   accept(cost_new, cost_old), gradient_small(g_i)  the LM decisions
//   rms(pose, feet, fiber, n, digit), zero_len()     the per-digit report
// and weight constants kDistalPosition, kSpline. The row kernels form
// Jacobian entries only when the accumulator asks for them (acc->jacobian()).
#pragma once

#include <utility>

#include "ik/ik.hpp"

namespace fh {

namespace ik_detail {

constexpr int kLocatorDistal = 0, kLocatorIntermediate = 5, kLocatorProximal = 10;
constexpr int kMuStartExp = -4;
constexpr int kMuMinExp = -10;
constexpr int kMuMaxExp = 12;

template <class P>
struct Problem {
  const typename P::Model& model;
  const typename P::Fibers& fibers;
  const typename P::Param* previous;
  const int8_t* slot;
  int n_free;
  const typename P::FiberIndex* index;  // of each fiber (index_fiber)
  int* hint;  // kLocators: last nearest sample per locator (a start only)
};

template <class P>
void select_free(const typename P::Fibers& fibers, FreeSet* out) {
  out->n = 0;
  for (int p = 0; p < kParameters; ++p) {
    const bool digit_param = p >= kDigitParameterStart && p < kWristFlex;
    const bool on =
        p < 6 || (digit_param && fibers.points[(p - kDigitParameterStart) / 4] != nullptr);
    out->slot[p] = on ? static_cast<int8_t>(out->n) : int8_t{-1};
    if (on) {
      out->angle[out->n] = p < 3 || p > 5;
      out->param[out->n] = p;
      ++out->n;
    }
  }
}

template <class P>
Problem<P> make_problem(const P& pol, const typename P::Model& model,
                        const typename P::Fibers& fibers, const typename P::Param* previous,
                        const FreeSet& fs, int* hint, typename P::FiberIndex* index) {
  for (int l = 0; l < kLocators; ++l) hint[l] = -1;
  for (int d = 0; d < 5; ++d) {
    if (fibers.points[d] != nullptr) pol.index_fiber(fibers.points[d], fibers.n, &index[d]);
  }
  return Problem<P>{model, fibers, previous, fs.slot, fs.n, index, hint};
}

// FK at theta and the nearest fiber point of each spline locator.
template <class P>
void locate(const P& pol, const Problem<P>& pb, const typename P::Param (&theta)[kParameters],
            typename P::Pose* pose, typename P::Foot* feet) {
  pol.forward(pb.model.shape, theta, pose);
  const int n = pb.fibers.n;
  for (int d = 0; d < 5; ++d) {
    const typename P::Vec* f = pb.fibers.points[d];
    if (f == nullptr) continue;
    for (int role = 0; role < (d == 0 ? 1 : 2); ++role) {
      const int l = role == 0 ? kLocatorIntermediate + d : kLocatorProximal + d - 1;
      feet[l] = pol.nearest(f, n, pose->locators[l], pb.index[d], &pb.hint[l]);
    }
  }
}

// Every residual row at the located point (pose, feet): the cost, and J^T r /
// J^T J into eq as `need` says.
template <class P>
typename P::Cost rows(const P& pol, const Problem<P>& pb,
                      const typename P::Param (&theta)[kParameters], const typename P::Pose& pose,
                      const typename P::Foot* feet, IkNeed need, typename P::Normal* eq) {
  auto acc = pol.accumulator(eq, pb.slot, pb.n_free, need);
  const int n = pb.fibers.n;
  for (int d = 0; d < 5; ++d) {
    const typename P::Vec* f = pb.fibers.points[d];
    if (f == nullptr) continue;
    // Distal position: locator - x_N; distal axis: u - unit(x_N - x_{N-5}).
    const typename P::Vec& loc = pose.locators[kLocatorDistal + d];
    pol.point_rows(pose, d, 2, loc, pol.lever(loc, f[n - 1]), P::kDistalPosition, nullptr, &acc);
    pol.axis_rows(pose, d, f, n, &acc);
    // Point-to-spline: intermediate (all digits) and proximal (fingers).
    for (int role = 0; role < (d == 0 ? 1 : 2); ++role) {
      const int l = role == 0 ? kLocatorIntermediate + d : kLocatorProximal + d - 1;
      const int segment = role == 0 ? 1 : 0;
      const typename P::Vec& y = pose.locators[l];
      const typename P::Foot& s = feet[l];
      pol.point_rows(pose, d, segment, y, pol.lever(y, s.point), P::kSpline,
                     s.on_segment ? s.tangent : nullptr, &acc);
    }
  }
  pol.dorsum_rows(pose, pb.model, &acc);
  for (int p = 0; p < kParameters; ++p) {
    if (pb.slot[p] >= 0) pol.param_rows(theta, pb.previous, p, &acc);
  }
  pol.finish(&acc);
  return pol.cost(acc);
}

}  // namespace ik_detail

// solve: the damped step of the policy (P::StepFn).
template <class P>
void solve_ik_t(const P& pol, const typename P::Model& model, const typename P::Fibers& fibers,
                const typename P::Param (&initial)[kParameters],
                const typename P::Param* previous, typename P::Workspace* ws,
                typename P::Result* out, typename P::StepFn solve) {
  using Param = typename P::Param;
  using Step = typename P::Step;
  using ik_detail::kMuMaxExp;
  using ik_detail::kMuMinExp;
  for (int p = 0; p < kParameters; ++p) out->theta[p] = initial[p];
  for (auto& r : out->digit_rms) r = pol.zero_len();
  out->cost = {};
  out->iterations = 0;
  out->converged = false;
  out->solved = false;
  const int n = fibers.n;
  bool any = false;
  for (const typename P::Vec* f : fibers.points) any = any || f != nullptr;
  if (!any || n <= kDistalDirectionSamples || n > kIkMaxFiberPoints) return;

  FreeSet fs;
  ik_detail::select_free<P>(fibers, &fs);
  const ik_detail::Problem<P> pb =
      ik_detail::make_problem(pol, model, fibers, previous, fs, ws->hint, ws->index);
  typename P::Pose* pose = &ws->pose;  // at theta
  typename P::Pose* trial_pose = &ws->trial_pose;
  typename P::Foot* feet = ws->feet[0];
  typename P::Foot* trial_feet = ws->feet[1];
  Param theta[kParameters];
  for (int p = 0; p < kParameters; ++p) theta[p] = initial[p];
  ik_detail::locate(pol, pb, theta, pose, feet);
  typename P::Cost cost = ik_detail::rows(pol, pb, theta, *pose, feet, IkNeed::kNormal, &ws->eq);
  bool linearised = true;  // ws->eq holds J^T J and J^T r at theta
  int mu_exp = ik_detail::kMuStartExp;
  bool small_step = false;
  int done = 0;
  while (done < kIkIterations) {
    ++done;
    if (!linearised) {
      ik_detail::rows(pol, pb, theta, *pose, feet, IkNeed::kNormal, &ws->eq);
      linearised = true;
    }
    Step step[kIkMaxFree];
    if (!solve(ws->eq, fs.n, mu_exp, fs.angle, ws, step)) {
      mu_exp = mu_exp < kMuMaxExp ? mu_exp + 1 : kMuMaxExp;
      small_step = false;
      continue;
    }
    Param candidate[kParameters];
    for (int p = 0; p < kParameters; ++p) candidate[p] = theta[p];
    small_step = true;
    for (int i = 0; i < kIkMaxFree && i < fs.n; ++i) {
      const int p = fs.param[i];
      candidate[p] = pol.add(theta[p], step[i]);
      small_step = small_step && pol.small(step[i], fs.angle[i]);
    }
    ik_detail::locate(pol, pb, candidate, trial_pose, trial_feet);
    const typename P::Cost trial_cost =
        ik_detail::rows(pol, pb, candidate, *trial_pose, trial_feet, IkNeed::kCost, &ws->eq);
    if (pol.accept(trial_cost, cost)) {
      std::swap(pose, trial_pose);
      std::swap(feet, trial_feet);
      cost = trial_cost;
      linearised = false;
      for (int p = 0; p < kParameters; ++p) theta[p] = candidate[p];
      mu_exp = mu_exp > kMuMinExp ? mu_exp - 1 : kMuMinExp;
    } else {
      mu_exp = mu_exp < kMuMaxExp ? mu_exp + 1 : kMuMaxExp;
    }
    if (small_step) break;
  }
  bool gradient_small = true;
  if (!small_step) {  // the gradient test decides: J^T r at theta
    if (!linearised) ik_detail::rows(pol, pb, theta, *pose, feet, IkNeed::kGradient, &ws->eq);
    for (int i = 0; i < kIkMaxFree && i < fs.n; ++i) {
      gradient_small = gradient_small && pol.gradient_small(ws->eq.g[i]);
    }
  }
  for (int p = 0; p < kParameters; ++p) out->theta[p] = theta[p];
  out->cost = cost;
  out->iterations = done;
  out->converged = small_step || gradient_small;
  out->solved = true;
  if (pose != &ws->pose) ws->pose = *pose;
  for (int d = 0; d < 5; ++d) {
    if (fibers.points[d] != nullptr) out->digit_rms[d] = pol.rms(ws->pose, feet, fibers.points[d], n, d);
  }
}

}  // namespace fh
