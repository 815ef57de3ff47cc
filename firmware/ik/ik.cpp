#include "ik/ik.hpp"

#include "ik/ik_kernel.hpp"

#include <limits>

#include "generated/fiber_constants.hpp"
#include "numerics/fixed_math.hpp"

namespace fh {
namespace {

constexpr int kRowBits = kIkRowFracBits;
constexpr int64_t kRowClamp = int64_t{1} << 27;  // 32 units in Q9.22
constexpr int64_t kLeverClamp = int64_t{1} << 26;  // 1024 mm in Q15.16
constexpr int kAngleBits = 28;
constexpr int kPosBits = 16;

// A positive constant c = m 2^-shift with m in [2^28, 2^29): 4e-9 relative.
struct Scale {
  int64_t m;
  int shift;
};
// The reference's row factors (residuals.py): sqrt(w) x unit factor.
constexpr Scale kDistalPosition = {429496730, 32};  // sqrt(1) x 0.1 cm/mm
constexpr Scale kSpline = {303700050, 32};          // sqrt(0.5) x 0.1
constexpr Scale kDorsumRotation = {424433723, 27};  // sqrt(10)
constexpr Scale kDorsumPosition = {274877907, 38};  // sqrt(1) x 0.1 x 0.01
constexpr Scale kPreviousAngle = {268435456, 27};   // sqrt(4)
constexpr Scale kPreviousMm = {429496730, 31};      // sqrt(4) x 0.1
constexpr Scale kLimit = {335544320, 25};           // sqrt(100)
constexpr Scale kOne = {268435456, 28};

// Resolution of the fixed-point objective. Positions in Q15.16 make the
// cost noisy by about 1e-6 (2^24 raw) and the gradient by about 1e-5, so a
// step is accepted when it raises the cost by less than kCostNoiseRaw (a
// strict "no increase" would reject every step below 1e-4 rad, whose gain
// the cost cannot see), and the solve has converged when the step falls
// below 4e-6 rad / 2.4e-4 mm (the reference: 1e-7, in double) or the
// gradient below 1e-10 (as the reference).
constexpr int64_t kCostNoiseRaw = int64_t{1} << 26;
constexpr int64_t kStepTolAngleRaw = 1024;
constexpr int64_t kStepTolMmRaw = 16;
constexpr int64_t kGradientTolRaw = 1759;  // 1e-10 x 2^44
constexpr int64_t kDiagonalFloorRaw = 18;  // the reference's 1e-12 I, x 2^44
using ik_detail::kMuMaxExp;
using ik_detail::kMuMinExp;

int64_t clamp(int64_t v, int64_t lim) { return v > lim ? lim : (v < -lim ? -lim : v); }

// v (any fraction bits `from`) scaled by c into Q9.22, clamped.
int64_t scaled(int64_t v, int from, Scale c) {
  // Bring v to at most 2^33 in Q22 first so v x m stays below 2^62.
  const int64_t q22 = from >= kRowBits ? shift_round(v, from - kRowBits)
                                       : clamp(v, int64_t{1} << 40) * (int64_t{1} << (kRowBits - from));
  return clamp(shift_round(clamp(q22, int64_t{1} << 33) * c.m, c.shift), kRowClamp);
}

bool is_angle(int p) { return p < 3 || p > 5; }

// One scaled residual row with its sparse Jacobian.
struct Row {
  int64_t r = 0;
  int n = 0;
  int param[kParameters];
  int64_t j[kParameters];
  void add(int p, int64_t v) {
    param[n] = p;
    j[n] = v;
    ++n;
  }
};

class Accumulator {
 public:
  Accumulator(IkWorkspace::Normal* eq, const int8_t* slot, int n_free) : eq_(eq), slot_(slot) {
    for (int a = 0; a < kIkMaxFree && a < n_free; ++a) {
      for (int b = 0; b < kIkMaxFree && b < n_free; ++b) eq->h[a][b] = 0;
      eq->g[a] = 0;
    }
    eq->cost = 0;
  }
  void add(const Row& row) {
    eq_->cost += row.r * row.r;
    int s[kParameters];
    int64_t v[kParameters];
    int m = 0;
    for (int k = 0; k < kParameters && k < row.n; ++k) {
      const int sl = slot_[row.param[k]];
      if (sl < 0 || row.j[k] == 0) continue;
      s[m] = sl;
      v[m] = row.j[k];
      ++m;
    }
    for (int a = 0; a < kParameters && a < m; ++a) {
      eq_->g[s[a]] += v[a] * row.r;
      for (int b = 0; b < kParameters && b < m; ++b) eq_->h[s[a]][s[b]] += v[a] * v[b];
    }
  }
 private:
  IkWorkspace::Normal* eq_;
  const int8_t* slot_;
};

struct V3 {
  int64_t v[3];
};

V3 diff(const Vec3P& a, const Vec3P& b) {
  return {{clamp(int64_t{a.x.raw} - b.x.raw, kLeverClamp),
           clamp(int64_t{a.y.raw} - b.y.raw, kLeverClamp),
           clamp(int64_t{a.z.raw} - b.z.raw, kLeverClamp)}};
}

// axis (Q1.30) x lever (Q15.16): Q46.
V3 cross(const Unit (&axis)[3], const V3& l) {
  const int64_t a0 = axis[0].raw, a1 = axis[1].raw, a2 = axis[2].raw;
  return {{a1 * l.v[2] - a2 * l.v[1], a2 * l.v[0] - a0 * l.v[2], a0 * l.v[1] - a1 * l.v[0]}};
}

// The parameters that move a point on segment `segment` of digit `digit`
// (segment -1: the palm): root, then the digit's joints up to the segment.
int moving_params(int digit, int segment, int (&out)[kParameters]) {
  int n = 0;
  for (int p = 0; p < 6; ++p) out[n++] = p;
  if (segment >= 0) {
    const int first = kDigitParameterStart + 4 * digit;
    for (int k = 0; k < 2 + segment; ++k) out[n++] = first + k;
  }
  return n;
}

// Jacobian column (Q46 for rotations, Q16 x 2^30 for translations) of a
// point p: axis x (p - origin), or the unit axis.
V3 point_column(const HandPoseQ& pose, int p, const Vec3P& point) {
  if (p >= 3 && p <= 5) {
    V3 c = {{0, 0, 0}};
    c.v[p - 3] = int64_t{1} << 46;
    return c;
  }
  return cross(pose.joint_axis[p], diff(point, pose.joint_origin[p]));
}

// Three rows (x, y, z) of c (point - target) with the point's Jacobian;
// a tangent removes the component along a unit tangent (point-to-segment).
void point_rows(const HandPoseQ& pose, int digit, int segment, const Vec3P& point,
                const V3& residual_q16, Scale c, const Unit* tangent, Accumulator* acc) {
  int params[kParameters];
  const int np = moving_params(digit, segment, params);
  // Columns in Q11.20 mm/rad: the tangent projection's Q1.30 products stay below 2^61.
  V3 cols[kParameters];
  for (int k = 0; k < kParameters && k < np; ++k) {
    cols[k] = point_column(pose, params[k], point);
    for (int64_t& v : cols[k].v) v = shift_round(v, 26);
    if (tangent != nullptr) {
      int64_t dot = 0;
      for (int a = 0; a < 3; ++a) dot += tangent[a].raw * cols[k].v[a];
      dot = shift_round(dot, 30);
      for (int a = 0; a < 3; ++a) cols[k].v[a] -= shift_round(tangent[a].raw * dot, 30);
    }
  }
  for (int a = 0; a < 3; ++a) {
    Row row;
    row.r = scaled(residual_q16.v[a], kPosBits, c);
    for (int k = 0; k < kParameters && k < np; ++k) {
      row.add(params[k], scaled(cols[k].v[a], 20, c));
    }
    acc->add(row);
  }
}

// Unit vector of v (any fixed-point scale), Q1.30; false for a zero vector.
bool normalize(const V3& v, Unit (&out)[3]) {
  uint64_t n2 = 0;
  for (int64_t c : v.v) n2 += static_cast<uint64_t>(c * c);  // components below 2^31
  if (n2 == 0) return false;
  // v / |v| = v m 2^-e (rsqrt64): |v_a| < 2^27 and m <= 2^31, so the product is exact.
  const Rsqrt r = rsqrt64(n2);
  for (int a = 0; a < 3; ++a) {
    out[a] = Unit{saturate32(shift_round(v.v[a] * int64_t{r.m}, r.e - 30))};
  }
  return true;
}

// Nearest point of the polyline to y (nearest sample, then the closer of its
// two segments where the foot falls inside), as the reference.
struct Nearest {
  Vec3P point;
  bool on_segment;
  Unit tangent[3];
};

int64_t dist2(const Vec3P& a, const Vec3P& b) {
  const V3 d = diff(a, b);
  return d.v[0] * d.v[0] + d.v[1] * d.v[1] + d.v[2] * d.v[2];
}

// Cheap bounds of sqrt(v) (within 3 %) for the search's skips, where an exact
// root per sample would cost more than it saves: the top 6 bits t of v,
// normalised by an even shift, through tables of floor(sqrt(t 2^58)) and
// ceil(sqrt((t + 1) 2^58)).
struct RootBoundTables {
  uint64_t lo[64];
  uint64_t hi[64];
};

constexpr RootBoundTables make_root_bound_tables() {
  RootBoundTables t{};
  for (int i = 16; i < 64; ++i) {
    t.lo[i] = floor_sqrt_constexpr(static_cast<uint64_t>(i) << 58);
    // (i + 1) 2^58 - 1 < (i + 1) 2^58: floor root + 1 bounds every v in the interval.
    t.hi[i] = floor_sqrt_constexpr((static_cast<uint64_t>(i + 1) << 58) - 1) + 1;
  }
  return t;
}

constexpr RootBoundTables kRootBounds = make_root_bound_tables();

int64_t sqrt_lower_bound(uint64_t v) {
  if (v == 0) return 0;
  const int s = clz64(v) & ~1;
  return static_cast<int64_t>(kRootBounds.lo[(v << s) >> 58] >> (s / 2));
}

int64_t sqrt_upper_bound(uint64_t v) {
  if (v == 0) return 0;
  const int s = clz64(v) & ~1;
  return static_cast<int64_t>(kRootBounds.hi[(v << s) >> 58] >> (s / 2)) + 1;
}

// The longest segment of a polyline, raw, rounded up (the nearest-sample search's step).
int64_t longest_segment(const Vec3P* pts, int n) {
  int64_t worst = 0;
  for (int i = 1; i < kIkMaxFiberPoints && i < n; ++i) {
    const int64_t d = dist2(pts[i], pts[i - 1]);
    worst = d > worst ? d : worst;
  }
  return int64_t{isqrt64(static_cast<uint64_t>(worst))} + 1;
}

// The first nearest sample (lowest index among equals), found from a guess:
// start from sample `hint` (the last answer for this locator), then scan
// skipping the samples that cannot be as close, since |p_k - y| >= |p_i - y|
// - |k - i| step with step at least every segment's length (longest_segment).
// The answer is the plain argmin's whatever the hint.
Nearest nearest_on_polyline(const Vec3P* pts, int n, const Vec3P& y, int64_t step, int* hint) {
  int best_i = *hint >= 0 && *hint < n ? *hint : 0;
  int64_t best = dist2(pts[best_i], y);
  int64_t best_root = sqrt_upper_bound(static_cast<uint64_t>(best));  // > |p - y|
  for (int i = 0; i < kIkMaxFiberPoints && i < n;) {
    const int64_t d = dist2(pts[i], y);
    if (d < best || (d == best && i < best_i)) {
      best = d;
      best_i = i;
      best_root = sqrt_upper_bound(static_cast<uint64_t>(best));
      ++i;
      continue;
    }
    // Skipped samples are farther than best_root > sqrt(best): never equal either.
    const int64_t gap = sqrt_lower_bound(static_cast<uint64_t>(d)) - best_root;
    i += 1 + static_cast<int>(gap > 0 ? gap / step : 0);
  }
  *hint = best_i;
  Nearest out{pts[best_i], false, {}};
  for (int side = 0; side < 2; ++side) {
    const int a = side == 0 ? best_i - 1 : best_i;
    const int b = a + 1;
    if (a < 0 || b >= n) continue;
    const V3 seg = diff(pts[b], pts[a]);
    const V3 ya = diff(y, pts[a]);
    const int64_t len2 = seg.v[0] * seg.v[0] + seg.v[1] * seg.v[1] + seg.v[2] * seg.v[2];
    const int64_t num = ya.v[0] * seg.v[0] + ya.v[1] * seg.v[1] + ya.v[2] * seg.v[2];
    // Samples are about 1 mm apart; a segment of 1.4 mm or more is not a fiber's
    // (and would overflow the products below).
    if (len2 == 0 || len2 >= (int64_t{1} << 33) || num <= 0 || num >= len2) continue;
    // |y - foot|^2 = |y - a|^2 - u num, u = num / len2: exact to about one raw^2
    // (the rounded foot would be off by |y - foot| LSB, which for a locator
    // centimetres away hides a foot a few micrometres inside the segment).
    const int64_t u30 = div_round(num * (int64_t{1} << 30), len2);
    const int64_t ya2 = ya.v[0] * ya.v[0] + ya.v[1] * ya.v[1] + ya.v[2] * ya.v[2];
    const int64_t d = ya2 - shift_round(u30 * num, 30);
    Vec3P q;
    for (int c = 0; c < 3; ++c) {
      set_component(&q, c, saturate32(component(pts[a], c) + div_round(seg.v[c] * num, len2)));
    }
    if (d < best) {
      best = d;
      out.point = q;
      out.on_segment = normalize(seg, out.tangent);
    }
  }
  return out;
}

// Distal axis rows: u - unit(x_N - x_{N-5}), du = w x u.
void axis_rows(const HandPoseQ& pose, int d, const Vec3P* f, int n, Accumulator* acc) {
  Unit dir[3] = {};
  normalize(diff(f[n - 1], f[n - 1 - kDistalDirectionSamples]), dir);
  int params[kParameters];
  const int np = moving_params(d, 2, params);
  const Unit(&rot)[3][3] = pose.segment_rotation[d][2];
  const Unit u[3] = {rot[0][0], rot[1][0], rot[2][0]};
  for (int a = 0; a < 3; ++a) {
    Row row;
    row.r = scaled(int64_t{u[a].raw} - dir[a].raw, 30, kOne);
    for (int k = 0; k < kParameters && k < np; ++k) {
      const int p = params[k];
      if (!is_angle(p)) continue;
      const Unit(&w)[3] = pose.joint_axis[p];
      const int b = (a + 1) % 3, c = (a + 2) % 3;
      const int64_t wxu = int64_t{w[b].raw} * u[c].raw - int64_t{w[c].raw} * u[b].raw;
      row.add(p, scaled(wxu, 60, kOne));
    }
    acc->add(row);
  }
}

// Dorsum orientation (R_palm - R_target, dR = [w]x R), position, and the plane
// term (n = hub +z: the z row again).
void dorsum_rows(const HandPoseQ& pose, const IkModel& model, Accumulator* acc) {
  const Unit(&palm)[3][3] = pose.palm;
  for (int i = 0; i < 3; ++i) {
    for (int c = 0; c < 3; ++c) {
      Row row;
      row.r = scaled(int64_t{palm[i][c].raw} - model.dorsum_r[i][c].raw, 30, kDorsumRotation);
      for (int p = 0; p < 3; ++p) {
        const Unit(&w)[3] = pose.joint_axis[p];
        const int b = (i + 1) % 3, e = (i + 2) % 3;
        const int64_t wxr = int64_t{w[b].raw} * palm[e][c].raw - int64_t{w[e].raw} * palm[b][c].raw;
        row.add(p, scaled(wxr, 60, kDorsumRotation));
      }
      acc->add(row);
    }
  }
  Vec3P dorsum = pose.landmarks[0];
  const Vec3P& local = model.shape.dorsum;
  for (int i = 0; i < 3; ++i) {
    const int64_t rv = int64_t{palm[i][0].raw} * local.x.raw + int64_t{palm[i][1].raw} * local.y.raw +
                       int64_t{palm[i][2].raw} * local.z.raw;
    set_component(&dorsum, i, saturate32(component(dorsum, i) + shift_round(rv, 30)));
  }
  const V3 dp = diff(dorsum, model.dorsum_p);
  int params[kParameters];
  const int np = moving_params(0, -1, params);
  V3 cols[6];
  for (int k = 0; k < kParameters && k < np; ++k) cols[k] = point_column(pose, params[k], dorsum);
  for (int a = 0; a < 4; ++a) {
    const int axis = a < 3 ? a : 2;
    Row row;
    row.r = scaled(dp.v[axis], kPosBits, kDorsumPosition);
    for (int k = 0; k < kParameters && k < np; ++k) {
      row.add(params[k], scaled(cols[k].v[axis], 46, kDorsumPosition));
    }
    acc->add(row);
  }
}

// Previous frame and joint limit rows of free parameter p.
void param_rows(const int32_t (&theta)[kParameters], const int32_t* previous, int p,
                Accumulator* acc) {
  const int bits = is_angle(p) ? kAngleBits : kPosBits;
  if (previous != nullptr) {
    const Scale c = is_angle(p) ? kPreviousAngle : kPreviousMm;
    Row row;
    row.r = scaled(int64_t{theta[p]} - previous[p], bits, c);
    row.add(p, scaled(int64_t{1} << bits, bits, c));
    acc->add(row);
  }
  const int64_t over = theta[p] > gen::kUpperLimit[p]   ? int64_t{theta[p]} - gen::kUpperLimit[p]
                       : theta[p] < gen::kLowerLimit[p] ? int64_t{theta[p]} - gen::kLowerLimit[p]
                                                        : 0;
  if (over != 0) {
    Row row;
    row.r = scaled(over, bits, kLimit);
    row.add(p, scaled(int64_t{1} << bits, bits, kLimit));
    acc->add(row);
  }
}

int bit_length(uint64_t v) { return 64 - clz64(v); }

bool checked_mul_sub(int64_t acc, int64_t a, int64_t b, int64_t* out) {
  int64_t p;
  if (__builtin_mul_overflow(a, b, &p)) return false;
  return !__builtin_sub_overflow(acc, p, out);
}

using Matrix = int64_t[kIkMaxFree][kIkMaxFree];

// x_i <- (x_i 2^30 - sum_k L_ik x_k) / L_ii over k in [k0, k1), with L_ik =
// a[i][k] or, transposed, a[k][i]; false on overflow.
bool substitute_one(const Matrix& a, bool transposed, int k0, int k1, int64_t* x, int i) {
  int64_t t;
  if (__builtin_mul_overflow(x[i], int64_t{1} << 30, &t)) return false;
  for (int k = k0; k < kIkMaxFree && k < k1; ++k) {
    if (!checked_mul_sub(t, transposed ? a[k][i] : a[i][k], x[k], &t)) return false;
  }
  const int64_t v = div_round(t, a[i][i]);
  if (abs64(v) >= (int64_t{1} << 31)) return false;
  x[i] = v;
  return true;
}

// L y = b, then L^T z = y (L: Q1.30 lower triangle of a; x: b in, z out). x is
// block floating point, true value x 2^block: when an entry would outgrow
// 2^31 (so the next products could overflow) every entry drops 8 bits.
constexpr int kBlockStep = 8;
constexpr int kMaxBlockShifts = 6;

bool substitute(const Matrix& a, int n, int64_t* x, int* block) {
  int shifts = 0;
  const auto rescale = [&]() {
    if (shifts == kMaxBlockShifts) return false;
    ++shifts;
    *block += kBlockStep;
    for (int k = 0; k < kIkMaxFree && k < n; ++k) x[k] = shift_round(x[k], kBlockStep);
    return true;
  };
  for (int i = 0; i < kIkMaxFree && i < n; ++i) {
    while (!substitute_one(a, false, 0, i, x, i)) {
      if (!rescale()) return false;
    }
  }
  for (int i = n - 1; i >= 0 && i < kIkMaxFree; --i) {
    while (!substitute_one(a, true, i + 1, n, x, i)) {
      if (!rescale()) return false;
    }
  }
  return true;
}

}  // namespace

// The fixed-point damped solve: see the header and this file's top comment.
bool fixed_damped_step(const IkWorkspace::Normal& eq, int n, int mu_exp, const bool* angle,
                       IkWorkspace* ws, int32_t* step) {
  int e[kIkMaxFree];
  Matrix& a = ws->a;
  int64_t pow10 = 1;
  for (int k = 0; k < kMuMaxExp - kMuMinExp && k < (mu_exp < 0 ? -mu_exp : mu_exp); ++k) pow10 *= 10;
  int64_t diag[kIkMaxFree];
  for (int i = 0; i < kIkMaxFree && i < n; ++i) {
    const int64_t h = eq.h[i][i];
    int64_t damp;
    if (mu_exp < 0) {
      damp = div_round(h, pow10);
    } else if (__builtin_mul_overflow(h, pow10, &damp)) {
      damp = std::numeric_limits<int64_t>::max() / 4;
    }
    int64_t d;
    if (__builtin_add_overflow(h, damp, &d) || __builtin_add_overflow(d, kDiagonalFloorRaw, &d)) {
      d = std::numeric_limits<int64_t>::max() / 2;
    }
    diag[i] = d;
    const int excess = bit_length(static_cast<uint64_t>(d)) - 30;
    e[i] = excess >= 0 ? (excess + 1) / 2 : -((-excess) / 2);
  }
  // A = D H D with D = 2^-e: unit-ish diagonal, |A_ij| <= sqrt(A_ii A_jj) <= 2^30.
  for (int i = 0; i < kIkMaxFree && i < n; ++i) {
    for (int j = 0; j < kIkMaxFree && j < n; ++j) {
      const int64_t h = i == j ? diag[i] : eq.h[i][j];
      const int s = e[i] + e[j];
      a[i][j] = s >= 0 ? shift_round(h, s) : h * (int64_t{1} << (-s));
    }
  }
  // Cholesky in Q1.30: A = L L^T, L in the lower triangle of a.
  for (int j = 0; j < kIkMaxFree && j < n; ++j) {
    int64_t s = a[j][j] * (int64_t{1} << 30);
    for (int k = 0; k < kIkMaxFree && k < j; ++k) {
      if (!checked_mul_sub(s, a[j][k], a[j][k], &s)) return false;
    }
    if (s <= 0) return false;
    const int64_t ljj = isqrt64(static_cast<uint64_t>(s));
    if (ljj == 0) return false;
    a[j][j] = ljj;
    for (int i = j + 1; i < kIkMaxFree && i < n; ++i) {
      int64_t t = a[i][j] * (int64_t{1} << 30);
      for (int k = 0; k < kIkMaxFree && k < j; ++k) {
        if (!checked_mul_sub(t, a[i][k], a[j][k], &t)) return false;
      }
      a[i][j] = div_round(t, ljj);
    }
  }
  // b = D g 2^-s with one shared s: max |b| about 2^29.
  int top = std::numeric_limits<int>::min();
  for (int i = 0; i < kIkMaxFree && i < n; ++i) {
    if (eq.g[i] == 0) continue;
    const int bits = bit_length(static_cast<uint64_t>(abs64(eq.g[i]))) - e[i];
    if (bits > top) top = bits;
  }
  if (top == std::numeric_limits<int>::min()) {
    for (int i = 0; i < kIkMaxFree && i < n; ++i) step[i] = 0;
    return true;
  }
  const int shared = top - 29;
  int64_t (&x)[kIkMaxFree] = ws->x;
  for (int i = 0; i < kIkMaxFree && i < n; ++i) {
    const int s = e[i] + shared;
    x[i] = s >= 0 ? shift_round(eq.g[i], s) : eq.g[i] * (int64_t{1} << (-s));
  }
  int block = 0;
  if (!substitute(a, n, x, &block)) return false;
  // step = -z 2^(shared - e - 30) in rad or mm, to Q3.28 / Q15.16.
  for (int i = 0; i < kIkMaxFree && i < n; ++i) {
    const int s = shared + block - e[i] - 30 + (angle[i] ? kAngleBits : kPosBits);
    int64_t v;
    if (s <= 0) {
      v = shift_round(-x[i], -s < 62 ? -s : 62);
    } else if (s >= 32 || __builtin_mul_overflow(-x[i], int64_t{1} << s, &v)) {
      return false;
    }
    step[i] = saturate32(v);
  }
  return true;
}

namespace {

using ik_detail::kLocatorDistal;
using ik_detail::kLocatorIntermediate;
using ik_detail::kLocatorProximal;

Pos digit_rms(const HandPoseQ& pose, const Vec3P* f, int n, int d, int64_t step) {
  int64_t sum = dist2(pose.locators[kLocatorDistal + d], f[n - 1]);
  int count = 1;
  for (int role = 0; role < (d == 0 ? 1 : 2); ++role) {
    const int l = role == 0 ? kLocatorIntermediate + d : kLocatorProximal + d - 1;
    const Vec3P& y = pose.locators[l];
    int hint = -1;
    sum += dist2(y, nearest_on_polyline(f, n, y, step, &hint).point);
    ++count;
  }
  return Pos{saturate32(isqrt64(static_cast<uint64_t>(sum / count)))};
}

}  // namespace

namespace {

// The firmware's policy for ik_kernel.hpp.
struct FixedIk {
  using Model = IkModel;
  using Fibers = IkFibers;
  using Result = IkResult;
  using Workspace = IkWorkspace;
  using Pose = HandPoseQ;
  using Vec = Vec3P;
  using Param = int32_t;
  using Step = int32_t;
  using SegStep = int64_t;
  using Normal = IkWorkspace::Normal;
  using StepFn = DampedStepFn;
  static constexpr Scale kDistalPosition = fh::kDistalPosition;
  static constexpr Scale kSpline = fh::kSpline;

  static void forward(const HandShapeQ& shape, const int32_t (&theta)[kParameters],
                      HandPoseQ* pose) {
    fh::forward(shape, theta, pose);
  }
  static Accumulator accumulator(Normal* eq, const int8_t* slot, int n_free) {
    return Accumulator(eq, slot, n_free);
  }
  static V3 lever(const Vec3P& a, const Vec3P& b) { return diff(a, b); }
  static void point_rows(const HandPoseQ& pose, int digit, int segment, const Vec3P& point,
                         const V3& residual, Scale c, const Unit* tangent, Accumulator* acc) {
    fh::point_rows(pose, digit, segment, point, residual, c, tangent, acc);
  }
  static void axis_rows(const HandPoseQ& pose, int d, const Vec3P* f, int n, Accumulator* acc) {
    fh::axis_rows(pose, d, f, n, acc);
  }
  static Nearest nearest(const Vec3P* f, int n, const Vec3P& y, int64_t step, int* hint) {
    return nearest_on_polyline(f, n, y, step, hint);
  }
  static void dorsum_rows(const HandPoseQ& pose, const IkModel& model, Accumulator* acc) {
    fh::dorsum_rows(pose, model, acc);
  }
  static void param_rows(const int32_t (&theta)[kParameters], const int32_t* previous, int p,
                         Accumulator* acc) {
    fh::param_rows(theta, previous, p, acc);
  }
  static int64_t longest_segment(const Vec3P* f, int n) { return fh::longest_segment(f, n); }
  static int32_t add(int32_t theta, int32_t step) { return saturate32(int64_t{theta} + step); }
  static bool small(int32_t step, bool angle) {
    return abs64(step) < (angle ? kStepTolAngleRaw : kStepTolMmRaw);
  }
  static bool accept(int64_t cost_new, int64_t cost_old) {
    return cost_new <= cost_old + kCostNoiseRaw;
  }
  static bool gradient_small(int64_t g) { return abs64(g) < kGradientTolRaw; }
  static Pos zero_len() { return Pos{}; }
  static Pos rms(const HandPoseQ& pose, const Vec3P* f, int n, int d, int64_t step) {
    return digit_rms(pose, f, n, d, step);
  }
};

}  // namespace

void select_free(const IkFibers& fibers, FreeSet* out) {
  ik_detail::select_free<FixedIk>(fibers, out);
}

int64_t ik_objective(const IkModel& model, const IkFibers& fibers,
                     const int32_t (&theta)[kParameters], const int32_t* previous,
                     IkWorkspace* ws) {
  FreeSet fs;
  select_free(fibers, &fs);
  const FixedIk pol;
  const auto pb = ik_detail::make_problem(pol, model, fibers, previous, fs, ws->hint);
  ik_detail::evaluate(pol, pb, theta, &ws->pose, &ws->eq[0]);
  return ws->eq[0].cost;
}

void make_ik_model(const HandShapeQ& shape, const HubPlacementQ& placement, IkModel* out) {
  out->shape = shape;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out->dorsum_r[i][j] = placement.r[j][i];
  }
  // Target dorsum R^T (dorsum - t); cold-start root translation -R^T t.
  int64_t rel[3], t[3];
  for (int i = 0; i < 3; ++i) {
    rel[i] = int64_t{component(shape.dorsum, i)} - placement.t[i].raw;
    t[i] = placement.t[i].raw;
  }
  for (int i = 0; i < 3; ++i) {
    int64_t p = 0;
    for (int j = 0; j < 3; ++j) p += int64_t{placement.r[j][i].raw} * rel[j];
    set_component(&out->dorsum_p, i, saturate32(shift_round(p, 30)));
  }
  // Root rotation R^T = Rx(a) Ry(b) Rz(c): a = atan2(-r12, r22), b = atan2(r02,
  // hypot(r12, r22)), c = atan2(-r01, r00) (intrinsic X-Y-Z, as scipy's "XYZ").
  const Unit(&m)[3][3] = out->dorsum_r;
  const int64_t r12 = m[1][2].raw, r22 = m[2][2].raw;
  const uint64_t h2 = static_cast<uint64_t>(r12 * r12 + r22 * r22);
  const int32_t hyp = saturate32(isqrt64(h2));
  for (int32_t& v : out->cold_start) v = 0;
  out->cold_start[0] = atan2(saturate32(-r12), m[2][2].raw).raw;
  out->cold_start[1] = atan2(m[0][2].raw, hyp).raw;
  out->cold_start[2] = atan2(saturate32(-int64_t{m[0][1].raw}), m[0][0].raw).raw;
  for (int i = 0; i < 3; ++i) {
    int64_t q = 0;
    for (int j = 0; j < 3; ++j) q += int64_t{placement.r[j][i].raw} * t[j];
    out->cold_start[3 + i] = saturate32(-shift_round(q, 30));
  }
}

void solve_ik(const IkModel& model, const IkFibers& fibers, const int32_t (&initial)[kParameters],
              const int32_t* previous, IkWorkspace* ws, IkResult* out, DampedStepFn solve) {
  solve_ik_t(FixedIk{}, model, fibers, initial, previous, ws, out, solve);
}

}  // namespace fh
