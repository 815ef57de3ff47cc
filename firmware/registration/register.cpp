#include "registration/register.hpp"

#include "registration/curvature.hpp"
#include "registration/register_kernel.hpp"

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

int64_t residual_ssr(const RigidTransform& x, const Vec3P* seg, const Vec3P* tmpl, int nt) {
  int64_t ssr = 0;
  for (int i = 0; i < kMaxTemplatePoints; ++i) {
    if (i >= nt) break;
    for (int a = 0; a < 3; ++a) {
      const int64_t e = int64_t{transformed(x, seg[i], a).raw} - component(tmpl[i], a);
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

namespace {

// The firmware's policy for register_kernel.hpp.
struct FixedRegister {
  using Point = Vec3P;
  using Workspace = RegisterWorkspace;
  using Cost = uint64_t;
  using Transform = RigidTransform;
  using Ssr = int64_t;
  int frac_bits;  // of the input points

  static Cost infinity() { return kU64Max; }

  // Q8.23 for the curvature, and the Q15.16 copy for the rigid fits rounded
  // from it (knots stay exact).
  bool upsample(const Vec3P* points, int n, int m, int first, int last, Workspace* ws) const {
    if (fh::upsample(points, n, m, ws->up_fine, kCurvatureFracBits - frac_bits, first, last,
                     frac_bits) != UpsampleStatus::kOk) {
      return false;
    }
    for (int i = 0; i < kMaxFiberUpsampled; ++i) {
      if (i > last) break;
      if (i < first) continue;
      const Vec3P& f = ws->up_fine[i];
      ws->up[i] = {Pos{static_cast<int32_t>(shift_round(f.x.raw, kCurvatureFracBits - 16))},
                   Pos{static_cast<int32_t>(shift_round(f.y.raw, kCurvatureFracBits - 16))},
                   Pos{static_cast<int32_t>(shift_round(f.z.raw, kCurvatureFracBits - 16))}};
    }
    return true;
  }

  bool curvature(Workspace* ws, int first, int count) const {
    discrete_curvature(ws->up_fine + first, count, ws->kappa + first, kCurvatureFracBits);
    for (int i = 0; i < kMaxFiberUpsampled - 2; ++i) {
      if (i >= count - 2) break;
      if (ws->kappa[first + i] < 0) return false;  // a side over 16 mm
    }
    return true;
  }

  static void load_template(const TunnelTableView& table, Workspace* ws) {
    for (int i = 0; i < kMaxTemplatePoints - 2; ++i) {
      if (i >= table.n_points - 2) break;
      ws->template_kappa[i] = table.curvature_raw(i);
    }
    for (int i = 0; i < kKabschMaxPoints; ++i) {  // the template, as Kabsch's target
      if (i >= table.n_points) break;
      ws->segment_hub[i] = {table.point(i, 0), table.point(i, 1), table.point(i, 2)};
    }
  }

  static Cost misfit(const Workspace& ws, int j, int nk) {
    return fh::misfit(ws.kappa + j, ws.template_kappa, nk);
  }

  bool fit(Workspace* ws, int j, int nt, RigidTransform* x, int64_t* ssr) const {
    if (kabsch(ws->up + j, ws->segment_hub, nt, x) != KabschStatus::kOk) return false;
    *ssr = residual_ssr(*x, ws->up + j, ws->segment_hub, nt);
    return true;
  }
};

}  // namespace

Registration register_fiber(const Vec3P* points, int n, const TunnelTableView& table,
                            int window_lo, int window_hi, RegisterWorkspace* ws, int frac_bits) {
  if (frac_bits < 16 || frac_bits > kCurvatureFracBits) {
    Registration out;
    out.status = RegisterStatus::kBadFiber;
    return out;
  }
  return register_fiber_t(FixedRegister{frac_bits}, points, n, table, window_lo, window_hi, ws);
}

}  // namespace fh
