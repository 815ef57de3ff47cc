// Algorithm 1 for one fiber, written once over a numeric policy P (the
// reference's registration.register_fiber): the searched range, the
// curvature misfit of every placement in it (and one sample outside each
// end), relative minima, a rigid fit per candidate, lowest residual wins.
//
// P supplies the types (Point, Workspace with cost[], Cost, Transform, Ssr)
// and the kernels that differ between fixed and floating point:
//   upsample(points, n, m, first, last, ws)  the x m spline (samples first..last)
//   curvature(ws, first, count)              ws->kappa from the upsampled points
//   load_template(table, ws)                 the template's curvature and points
//   misfit(ws, first, last, nk)              ws->cost[first..last]: sums of squared
//                                            curvature differences over nk samples
//   fit(ws, j, nt, &transform, &ssr)         Kabsch of placement j and its residual
// (each returns false where the input is refused). register.cpp's
// FixedRegister is the firmware's; tests run a double policy on the same source.
#pragma once

#include "registration/register.hpp"

namespace fh {

template <class P>
RegistrationOf<typename P::Transform, typename P::Ssr> register_fiber_t(
    const P& pol, const typename P::Point* points, int n, const TunnelTableView& table,
    int window_lo, int window_hi, typename P::Workspace* ws) {
  RegistrationOf<typename P::Transform, typename P::Ssr> out;
  using Cost = typename P::Cost;
  const int m = table.multiplier;
  const int nt = table.n_points;
  int lo = table.search_lo;
  int hi = table.search_hi;
  if (window_lo >= 0 && window_hi >= 0) {
    lo = window_lo > lo ? window_lo : lo;
    hi = window_hi < hi ? window_hi : hi;
  }
  out.lo = lo;
  out.hi = hi;
  if (n < 4) {
    out.status = RegisterStatus::kTooFewPoints;
    return out;
  }
  if (n > kMaxFiberPoints) {
    out.status = RegisterStatus::kTooManyPoints;
    return out;
  }
  if (lo > hi) {
    out.status = RegisterStatus::kEmptyRange;
    return out;
  }
  const int n_up = (n - 1) * m + 1;
  if (hi + nt > n_up) {
    out.status = RegisterStatus::kFiberTooShort;
    return out;
  }
  // Upsampled points the placements in [ext_lo, ext_hi] use: ext_lo .. ext_hi + nt - 1.
  const int ext_lo = lo > 0 ? lo - 1 : 0;
  const int ext_hi = hi + 1 < n_up - nt ? hi + 1 : n_up - nt;
  const int used_end = ext_hi + nt;  // exclusive, <= n_up
  // Misfit over [ext_lo, ext_hi] (the range plus one sample each side where the
  // fiber has it), reading only curvatures ext_lo .. ext_hi + nt - 3.
  const int k_end = ext_hi + nt - 2;  // exclusive; <= n_up - 2
  if (!pol.upsample(points, n, m, ext_lo, used_end - 1, ws) ||
      !pol.curvature(ws, ext_lo, k_end - ext_lo + 2)) {
    out.status = RegisterStatus::kBadFiber;
    return out;
  }
  pol.load_template(table, ws);
  pol.misfit(ws, ext_lo, ext_hi, nt - 2);
  // Relative minima inside [lo, hi] (<= both neighbours, < one); beyond the
  // fiber's ends the neighbour is +inf.
  int cand[kMaxCandidates];
  int n_cand = 0;
  int argmin = lo;
  for (int j = lo; j <= hi && j < kMaxFiberUpsampled; ++j) {
    const Cost c = ws->cost[j];
    if (c < ws->cost[argmin]) argmin = j;
    const Cost left = j > ext_lo ? ws->cost[j - 1] : P::infinity();
    const Cost right = j < ext_hi ? ws->cost[j + 1] : P::infinity();
    if (!(c <= left && c <= right && (c < left || c < right))) continue;
    if (n_cand < kMaxCandidates) {
      cand[n_cand++] = j;
    } else {  // keep the lowest misfits
      int worst = 0;
      for (int k = 1; k < kMaxCandidates; ++k) {
        if (ws->cost[cand[k]] > ws->cost[cand[worst]]) worst = k;
      }
      if (c < ws->cost[cand[worst]]) cand[worst] = j;
    }
  }
  if (n_cand == 0) cand[n_cand++] = argmin;
  bool have = false;
  for (int k = 0; k < kMaxCandidates; ++k) {
    if (k >= n_cand) break;
    const int j = cand[k];
    typename P::Transform x{};
    typename P::Ssr ssr{};
    if (!pol.fit(ws, j, nt, &x, &ssr)) continue;
    if (!have || ssr < out.ssr || (ssr == out.ssr && j < out.start_index)) {
      have = true;
      out.ssr = ssr;
      out.start_index = j;
      out.transform = x;
    }
  }
  out.n_candidates = n_cand;
  out.status = have ? RegisterStatus::kOk : RegisterStatus::kKabschFailed;
  return out;
}

}  // namespace fh
