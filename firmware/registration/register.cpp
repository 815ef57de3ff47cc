#include "registration/register.hpp"

#include "registration/curvature.hpp"
#include "registration/register_kernel.hpp"

namespace fh {
namespace {

constexpr uint64_t kU64Max = ~uint64_t{0};

uint64_t add_sat(uint64_t a, uint64_t b) { return a > kU64Max - b ? kU64Max : a + b; }

// Curvatures enter the misfit rounded once to 2^-26 /mm (|value| < 2^27), so
// sum (a - b)^2 = sum a^2 - 2 sum a b + sum b^2 exactly: a sliding sum of a^2
// and one multiply-add per sample for the cross term.
constexpr int kMisfitShift = 4;

int32_t misfit_unit(int32_t kappa_raw) {
  return static_cast<int32_t>(shift_round(kappa_raw, kMisfitShift));
}

int32_t max_abs(const int32_t* v, int n) {
  int32_t m = 0;
  for (int i = 0; i < kMaxRegisterTemplate; ++i) {
    if (i >= n) break;
    const int32_t a = v[i] < 0 ? -v[i] : v[i];  // |v| < 2^27: no overflow
    m = a > m ? a : m;
  }
  return m;
}

// sum_i a[i] b[i], i < n (<= kMaxRegisterTemplate): one 32 x 32 -> 64
// multiply-add each (SMLAL on Cortex-M4), four per step.
int64_t dot(const int32_t* a, const int32_t* b, int n) {
  const int count = n < kMaxRegisterTemplate ? n : kMaxRegisterTemplate;
  int64_t s0 = 0, s1 = 0;
  int i = 0;
  for (; i + 4 <= count; i += 4) {
    s0 += int64_t{a[i]} * b[i];
    s1 += int64_t{a[i + 1]} * b[i + 1];
    s0 += int64_t{a[i + 2]} * b[i + 2];
    s1 += int64_t{a[i + 3]} * b[i + 3];
  }
  for (; i < count; ++i) s0 += int64_t{a[i]} * b[i];
  return s0 + s1;
}

// The same sums term by term with saturation, for values too large for the
// expansion to stay inside int64 (not a fiber: curvatures near 2 /mm).
uint64_t misfit_direct(const int32_t* a, const int32_t* b, int n) {
  uint64_t s = 0;
  for (int i = 0; i < kMaxRegisterTemplate; ++i) {
    if (i >= n) break;
    const int64_t d = int64_t{a[i]} - b[i];
    s = add_sat(s, static_cast<uint64_t>(d * d));
  }
  return s;
}

Pos transformed(const RigidTransform& x, const Vec3P& p, int axis) {
  const int64_t v = int64_t{x.r[axis][0].raw} * p.x.raw + int64_t{x.r[axis][1].raw} * p.y.raw +
                    int64_t{x.r[axis][2].raw} * p.z.raw;
  return Pos{saturate32(shift_round(v, 30) + x.t[axis].raw)};
}

int64_t residual_ssr(const RigidTransform& x, const Vec3P* seg, const Vec3P* tmpl, int nt) {
  int64_t ssr = 0;
  for (int i = 0; i < kMaxRegisterTemplate; ++i) {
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
    case RegisterStatus::kTableTooLarge: return "tunnel table beyond the device's x4 / 512 points";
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
    if (fh::upsample(points, n, m, ws->up_fine, &ws->spline, kCurvatureFracBits - frac_bits, first,
                     last, frac_bits) != UpsampleStatus::kOk) {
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

  // ws->kappa in the misfit's unit (2^-26 /mm).
  bool curvature(Workspace* ws, int first, int count) const {
    discrete_curvature(ws->up_fine + first, count, ws->kappa + first, kCurvatureFracBits);
    for (int i = 0; i < kMaxFiberUpsampled - 2; ++i) {
      if (i >= count - 2) break;
      const int32_t k = ws->kappa[first + i];
      if (k < 0) return false;  // a side over 16 mm
      ws->kappa[first + i] = misfit_unit(k);
    }
    return true;
  }

  static void load_template(const TunnelTableView& table, Workspace* ws) {
    for (int i = 0; i < kMaxRegisterTemplate - 2; ++i) {
      if (i >= table.n_points - 2) break;
      ws->template_kappa[i] = misfit_unit(table.curvature_raw(i));
    }
    for (int i = 0; i < kMaxRegisterTemplate; ++i) {  // the template, as Kabsch's target
      if (i >= table.n_points) break;
      ws->segment_hub[i] = {table.point(i, 0), table.point(i, 1), table.point(i, 2)};
    }
  }

  // cost[j] = sum_i (kappa[j + i] - template_kappa[i])^2, i < nk, j = first..last.
  static void misfit(Workspace* ws, int first, int last, int nk) {
    const int32_t* a = ws->kappa + first;
    const int32_t* b = ws->template_kappa;
    const int n_a = last - first + nk;  // curvatures read
    const int64_t max_a = max_abs(a, n_a);
    const int64_t max_b = max_abs(b, nk);
    // Every partial sum of the expansion below 2^62 (n <= 510 < 2^11).
    const int64_t big = max_a > max_b ? max_a : max_b;
    if (big >= (int64_t{1} << 25)) {
      for (int j = first; j <= last; ++j) ws->cost[j] = misfit_direct(ws->kappa + j, b, nk);
      return;
    }
    int64_t sum_bb = 0;
    int64_t sum_aa = 0;  // over the window at j
    for (int i = 0; i < kMaxRegisterTemplate; ++i) {
      if (i >= nk) break;
      sum_bb += int64_t{b[i]} * b[i];
      sum_aa += int64_t{a[i]} * a[i];
    }
    for (int j = 0; j < kMaxFiberUpsampled; ++j) {
      if (j > last - first) break;
      if (j > 0) {
        sum_aa += int64_t{a[j + nk - 1]} * a[j + nk - 1] - int64_t{a[j - 1]} * a[j - 1];
      }
      const int64_t c = sum_aa - 2 * dot(a + j, b, nk) + sum_bb;
      ws->cost[first + j] = static_cast<uint64_t>(c);  // a sum of squares: >= 0
    }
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
  if (!registrable(table)) {
    Registration out;
    out.status = RegisterStatus::kTableTooLarge;
    return out;
  }
  return register_fiber_t(FixedRegister{frac_bits}, points, n, table, window_lo, window_hi, ws);
}

}  // namespace fh
