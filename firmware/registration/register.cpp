#include "registration/register.hpp"

#include "registration/curvature.hpp"

namespace fh {
namespace {

constexpr uint64_t kU64Max = ~uint64_t{0};

uint64_t add_sat(uint64_t a, uint64_t b) { return a > kU64Max - b ? kU64Max : a + b; }

// Sum over the template of (kappa_f[i] - kappa_t[i])^2, differences rounded to
// 2^-26 /mm (|d| < 2^28, so a block of 256 squares stays below 2^64; blocks
// add with saturation, which gives the same sum as saturating every term).
constexpr int kMisfitBlock = 256;

uint64_t misfit(const int32_t* kappa_f, const int32_t* kappa_t, int nk) {
  uint64_t sum = 0;
  for (int b = 0; b < kMaxTemplatePoints; b += kMisfitBlock) {
    if (b >= nk) break;
    const int end = nk - b < kMisfitBlock ? nk : b + kMisfitBlock;
    uint64_t block = 0;
    for (int i = b; i < end; ++i) {
      const int64_t v = int64_t{kappa_f[i]} - kappa_t[i];
      const uint64_t mag = static_cast<uint64_t>(v < 0 ? -v : v);
      const uint64_t d = (mag + 8) >> 4;  // |shift_round(v, 4)|: ties away from zero
      block += d * d;
    }
    sum = add_sat(sum, block);
  }
  return sum;
}

Pos transformed(const RigidTransform& x, const Vec3P& p, int axis) {
  const int64_t v = int64_t{x.r[axis][0].raw} * p.x.raw + int64_t{x.r[axis][1].raw} * p.y.raw +
                    int64_t{x.r[axis][2].raw} * p.z.raw;
  return Pos{saturate32(shift_round(v, 30) + x.t[axis].raw)};
}

int64_t residual_ssr(const RigidTransform& x, const Vec3P* seg, const TunnelTableView& t) {
  int64_t ssr = 0;
  for (int i = 0; i < kMaxTemplatePoints; ++i) {
    if (i >= t.n_points) break;
    for (int a = 0; a < 3; ++a) {
      const int64_t e = int64_t{transformed(x, seg[i], a).raw} - t.point(i, a).raw;
      ssr += e * e;
    }
  }
  return ssr;
}

}  // namespace

const char* to_string(RegisterStatus s) {
  switch (s) {
    case RegisterStatus::kOk: return "ok";
    case RegisterStatus::kTooFewPoints: return "fiber has fewer than 4 points";
    case RegisterStatus::kTooManyPoints: return "fiber has more points than the firmware holds";
    case RegisterStatus::kEmptyRange: return "empty search range";
    case RegisterStatus::kFiberTooShort: return "fiber too short for the search range";
    case RegisterStatus::kBadFiber: return "fiber points refused (spike or gap)";
    case RegisterStatus::kKabschFailed: return "rigid fit failed";
  }
  return "unknown";
}

void apply_transform(const RigidTransform& x, const Vec3P* in, int n, Vec3P* out) {
  for (int i = 0; i < kMaxFiberUpsampled; ++i) {
    if (i >= n) break;
    out[i] = {transformed(x, in[i], 0), transformed(x, in[i], 1), transformed(x, in[i], 2)};
  }
}

Registration register_fiber(const Vec3P* points, int n, const TunnelTableView& table,
                            int window_lo, int window_hi, RegisterWorkspace* ws, int frac_bits) {
  Registration out;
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
  if (frac_bits < 16 || frac_bits > kCurvatureFracBits) {
    out.status = RegisterStatus::kBadFiber;
    return out;
  }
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
  if (upsample(points, n, m, ws->up_fine, kCurvatureFracBits - frac_bits, ext_lo, used_end - 1,
               frac_bits) != UpsampleStatus::kOk) {
    out.status = RegisterStatus::kBadFiber;
    return out;
  }
  // The Q15.16 copy for the rigid fits, rounded from the fine one (knots stay exact).
  for (int i = 0; i < kMaxFiberUpsampled; ++i) {
    if (i >= used_end) break;
    if (i < ext_lo) continue;
    const Vec3P& f = ws->up_fine[i];
    ws->up[i] = {Pos{static_cast<int32_t>(shift_round(f.x.raw, kCurvatureFracBits - 16))},
                 Pos{static_cast<int32_t>(shift_round(f.y.raw, kCurvatureFracBits - 16))},
                 Pos{static_cast<int32_t>(shift_round(f.z.raw, kCurvatureFracBits - 16))}};
  }
  // Misfit over [ext_lo, ext_hi] (the range plus one sample each side where the fiber
  // has it), reading only curvatures ext_lo .. ext_hi + nt - 3.
  const int k_end = ext_hi + nt - 2;  // exclusive; <= n_up - 2
  discrete_curvature(ws->up_fine + ext_lo, k_end - ext_lo + 2, ws->kappa + ext_lo,
                     kCurvatureFracBits);
  for (int i = 0; i < kMaxFiberUpsampled - 2; ++i) {
    if (i + ext_lo >= k_end) break;
    if (ws->kappa[ext_lo + i] < 0) {
      out.status = RegisterStatus::kBadFiber;
      return out;
    }
  }
  for (int i = 0; i < kMaxTemplatePoints - 2; ++i) {
    if (i >= nt - 2) break;
    ws->template_kappa[i] = table.curvature_raw(i);
  }
  for (int j = ext_lo; j <= ext_hi && j < kMaxFiberUpsampled; ++j) {
    ws->cost[j] = misfit(ws->kappa + j, ws->template_kappa, nt - 2);
  }
  // Relative minima inside [lo, hi] (<= both neighbours, < one); beyond the
  // fiber's ends the neighbour is +inf.
  int cand[kMaxCandidates];
  int n_cand = 0;
  int argmin = lo;
  for (int j = lo; j <= hi && j < kMaxFiberUpsampled; ++j) {
    const uint64_t c = ws->cost[j];
    if (c < ws->cost[argmin]) argmin = j;
    const uint64_t left = j > ext_lo ? ws->cost[j - 1] : kU64Max;
    const uint64_t right = j < ext_hi ? ws->cost[j + 1] : kU64Max;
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
  for (int i = 0; i < kKabschMaxPoints; ++i) {  // the template, as Kabsch's target
    if (i >= nt) break;
    ws->segment_hub[i] = {table.point(i, 0), table.point(i, 1), table.point(i, 2)};
  }
  bool have = false;
  for (int k = 0; k < kMaxCandidates; ++k) {
    if (k >= n_cand) break;
    const int j = cand[k];
    RigidTransform x{};
    if (kabsch(ws->up + j, ws->segment_hub, nt, &x) != KabschStatus::kOk) continue;
    const int64_t ssr = residual_ssr(x, ws->up + j, table);
    if (!have || ssr < out.ssr_raw2 || (ssr == out.ssr_raw2 && j < out.start_index)) {
      have = true;
      out.ssr_raw2 = ssr;
      out.start_index = j;
      out.transform = x;
    }
  }
  out.n_candidates = n_cand;
  out.status = have ? RegisterStatus::kOk : RegisterStatus::kKabschFailed;
  return out;
}

}  // namespace fh
