// The IK algorithm written once over a numeric policy P (the reference's
// ik.solve_frame): which parameters are free, which residual terms enter for
// which locators, the Levenberg-Marquardt schedule, the iteration bound and
// the result. ik.cpp's FixedIk is the firmware's; tests run a double policy
// on the same source, so the fixed-point error of the whole IK is separable.
//
// P supplies the types (Model, Fibers, Result, Workspace with eq[2] and
// hint[], Pose, Vec, Param, Step, SegStep, Acc, Normal) and the kernels:
//   forward(shape, theta, pose)                      the kinematics
//   accumulator(eq, slot, n_free)                    rows -> J^T J, J^T r, cost
//   lever(a, b)                                      a - b
//   point_rows(pose, digit, segment, point, residual, weight, tangent, acc)
//   axis_rows(pose, digit, fiber, n, acc)            distal axis
//   nearest(fiber, n, y, step, hint)                 point-to-polyline foot
//   dorsum_rows(pose, model, acc)                    orientation, position, plane
//   param_rows(theta, previous, p, acc)              previous frame, joint limits
//   longest_segment(fiber, n)                        the nearest search's step
//   add(theta_p, step_i), small(step_i, angle)       the update and its size
//   accept(cost_new, cost_old), gradient_small(g_i)  the LM decisions
//   rms(pose, fiber, n, digit, step), zero_len()     the per-digit report
// and weight constants kDistalPosition, kSpline.
#pragma once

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
  typename P::SegStep step[5];  // longest_segment of each fiber
  int* hint;                    // kLocators: last nearest sample per locator (a start only)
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
                        const FreeSet& fs, int* hint) {
  Problem<P> pb{model, fibers, previous, fs.slot, fs.n, {}, hint};
  for (int l = 0; l < kLocators; ++l) hint[l] = -1;
  for (int d = 0; d < 5; ++d) {
    pb.step[d] = fibers.points[d] != nullptr ? pol.longest_segment(fibers.points[d], fibers.n)
                                             : pol.longest_segment(nullptr, 0);
  }
  return pb;
}

// FK at theta, then every residual row into eq.
template <class P>
void evaluate(const P& pol, const Problem<P>& pb, const typename P::Param (&theta)[kParameters],
              typename P::Pose* pose, typename P::Normal* eq) {
  pol.forward(pb.model.shape, theta, pose);
  auto acc = pol.accumulator(eq, pb.slot, pb.n_free);
  const int n = pb.fibers.n;
  for (int d = 0; d < 5; ++d) {
    const typename P::Vec* f = pb.fibers.points[d];
    if (f == nullptr) continue;
    // Distal position: locator - x_N; distal axis: u - unit(x_N - x_{N-5}).
    const typename P::Vec& loc = pose->locators[kLocatorDistal + d];
    pol.point_rows(*pose, d, 2, loc, pol.lever(loc, f[n - 1]), P::kDistalPosition, nullptr, &acc);
    pol.axis_rows(*pose, d, f, n, &acc);
    // Point-to-spline: intermediate (all digits) and proximal (fingers).
    for (int role = 0; role < (d == 0 ? 1 : 2); ++role) {
      const int l = role == 0 ? kLocatorIntermediate + d : kLocatorProximal + d - 1;
      const int segment = role == 0 ? 1 : 0;
      const typename P::Vec& y = pose->locators[l];
      const auto s = pol.nearest(f, n, y, pb.step[d], &pb.hint[l]);
      pol.point_rows(*pose, d, segment, y, pol.lever(y, s.point), P::kSpline,
                     s.on_segment ? s.tangent : nullptr, &acc);
    }
  }
  pol.dorsum_rows(*pose, pb.model, &acc);
  for (int p = 0; p < kParameters; ++p) {
    if (pb.slot[p] >= 0) pol.param_rows(theta, pb.previous, p, &acc);
  }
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
  const ik_detail::Problem<P> pb = ik_detail::make_problem(pol, model, fibers, previous, fs, ws->hint);
  int cur = 0;
  Param theta[kParameters];
  for (int p = 0; p < kParameters; ++p) theta[p] = initial[p];
  ik_detail::evaluate(pol, pb, theta, &ws->pose, &ws->eq[cur]);
  int mu_exp = ik_detail::kMuStartExp;
  bool small_step = false;
  int done = 0;
  while (done < kIkIterations) {
    ++done;
    Step step[kIkMaxFree];
    if (!solve(ws->eq[cur], fs.n, mu_exp, fs.angle, ws, step)) {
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
    ik_detail::evaluate(pol, pb, candidate, &ws->pose, &ws->eq[1 - cur]);
    if (pol.accept(ws->eq[1 - cur].cost, ws->eq[cur].cost)) {
      cur = 1 - cur;
      for (int p = 0; p < kParameters; ++p) theta[p] = candidate[p];
      mu_exp = mu_exp > kMuMinExp ? mu_exp - 1 : kMuMinExp;
    } else {
      mu_exp = mu_exp < kMuMaxExp ? mu_exp + 1 : kMuMaxExp;
    }
    if (small_step) break;
  }
  bool gradient_small = true;
  for (int i = 0; i < kIkMaxFree && i < fs.n; ++i) {
    gradient_small = gradient_small && pol.gradient_small(ws->eq[cur].g[i]);
  }
  for (int p = 0; p < kParameters; ++p) out->theta[p] = theta[p];
  out->cost = ws->eq[cur].cost;
  out->iterations = done;
  out->converged = small_step || gradient_small;
  out->solved = true;
  pol.forward(model.shape, out->theta, &ws->pose);
  for (int d = 0; d < 5; ++d) {
    if (fibers.points[d] != nullptr) {
      out->digit_rms[d] = pol.rms(ws->pose, fibers.points[d], n, d, pb.step[d]);
    }
  }
}

}  // namespace fh
