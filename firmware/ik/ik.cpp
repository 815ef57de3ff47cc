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
  int32_t m;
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

// v (any fraction bits `from`) scaled by c into Q9.22, clamped (so it fits int32).
int32_t scaled(int64_t v, int from, Scale c) {
  if (from >= kRowBits) {
    const int64_t q22 = clamp(shift_round(v, from - kRowBits), int64_t{1} << 33);
    return static_cast<int32_t>(clamp(shift_round(q22 * c.m, c.shift), kRowClamp));
  }
  const int up = kRowBits - from;
  // Bring v to at most 2^33 in Q22 first so v x m stays below 2^62. Below
  // both clamps, v 2^up m shifted by `shift` rounds as v m shifted by shift -
  // up: one 32 x 32 product.
  if (abs64(v) < (int64_t{1} << 31) && abs64(v) <= (int64_t{1} << (33 - up))) {
    return static_cast<int32_t>(
        clamp(shift_round(int64_t{static_cast<int32_t>(v)} * c.m, c.shift - up), kRowClamp));
  }
  const int64_t q22 = clamp(v, int64_t{1} << 40) * (int64_t{1} << up);
  return static_cast<int32_t>(
      clamp(shift_round(clamp(q22, int64_t{1} << 33) * c.m, c.shift), kRowClamp));
}

bool is_angle(int p) { return p < 3 || p > 5; }

// Up to three scaled residual rows over the same parameters (a point's x, y,
// z; a row alone for the rest: the others stay zero), with their Jacobian
// entries when the accumulator wants them. Entries are clamped to 2^27, so
// int32; params ascend (so do their slots).
constexpr int kMaxRowParams = 10;  // root 6 + a digit's 4
struct Rows {
  int n = 0;  // Jacobian columns (0 for a cost)
  int param[kMaxRowParams];
  int32_t r[3] = {0, 0, 0};
  int32_t j[kMaxRowParams][3];  // column k: the rows' entries
};

// Rows -> cost, and by need J^T r and the upper triangle of J^T J (exact
// int64 sums in any order; finish() mirrors it).
class Accumulator {
 public:
  Accumulator(IkWorkspace::Normal* eq, const int8_t* slot, int n_free, IkNeed need)
      : eq_(eq), slot_(slot), n_(n_free), need_(need) {
    if (need == IkNeed::kCost) return;
    for (int a = 0; a < kIkMaxFree && a < n_free; ++a) {
      if (need == IkNeed::kNormal) {
        for (int b = a; b < kIkMaxFree && b < n_free; ++b) eq->h[a][b] = 0;
      }
      eq->g[a] = 0;
    }
  }
  bool jacobian() const { return need_ != IkNeed::kCost; }
  void add(const Rows& rows) {
    const int32_t r0 = rows.r[0], r1 = rows.r[1], r2 = rows.r[2];
    cost_ += int64_t{r0} * r0 + int64_t{r1} * r1 + int64_t{r2} * r2;
    if (need_ == IkNeed::kCost) return;
    int s[kMaxRowParams];
    int32_t c[kMaxRowParams][3];  // the free columns
    int m = 0;
    for (int k = 0; k < kMaxRowParams && k < rows.n; ++k) {
      const int sl = slot_[rows.param[k]];
      if (sl < 0) continue;
      s[m] = sl;
      for (int a = 0; a < 3; ++a) c[m][a] = rows.j[k][a];
      ++m;
    }
    for (int a = 0; a < kMaxRowParams && a < m; ++a) {
      const int32_t c0 = c[a][0], c1 = c[a][1], c2 = c[a][2];
      eq_->g[s[a]] += int64_t{c0} * r0 + int64_t{c1} * r1 + int64_t{c2} * r2;
      if (need_ != IkNeed::kNormal) continue;
      int64_t* h = eq_->h[s[a]];
      for (int b = a; b < kMaxRowParams && b < m; ++b) {
        h[s[b]] += int64_t{c0} * c[b][0] + int64_t{c1} * c[b][1] + int64_t{c2} * c[b][2];
      }
    }
  }
  void finish() {
    if (need_ == IkNeed::kCost) return;
    eq_->cost = cost_;
    if (need_ != IkNeed::kNormal) return;
    for (int a = 0; a < kIkMaxFree && a < n_; ++a) {
      for (int b = 0; b < a; ++b) eq_->h[a][b] = eq_->h[b][a];
    }
  }
  int64_t cost() const { return cost_; }

 private:
  IkWorkspace::Normal* eq_;
  const int8_t* slot_;
  int n_;
  IkNeed need_;
  int64_t cost_ = 0;
};

// A difference of two points, clamped to 1024 mm (Q15.16, so int32).
struct D3 {
  int32_t v[3];
};

// a - b clamped to +-2^26 (as in int64), in 32-bit arithmetic.
int32_t clamped_diff(int32_t a, int32_t b) {
  constexpr int32_t kLim = static_cast<int32_t>(kLeverClamp);
  int32_t d;
  if (__builtin_sub_overflow(a, b, &d)) return a > b ? kLim : -kLim;
  return d > kLim ? kLim : (d < -kLim ? -kLim : d);
}

D3 diff(const Vec3P& a, const Vec3P& b) {
  return {{clamped_diff(a.x.raw, b.x.raw), clamped_diff(a.y.raw, b.y.raw),
           clamped_diff(a.z.raw, b.z.raw)}};
}

int64_t dot(const D3& a, const D3& b) {
  return int64_t{a.v[0]} * b.v[0] + int64_t{a.v[1]} * b.v[1] + int64_t{a.v[2]} * b.v[2];
}

struct V3 {
  int64_t v[3];
};

// axis (Q1.30) x lever (Q15.16): Q46.
V3 cross(const Unit (&axis)[3], const D3& l) {
  const int32_t a0 = axis[0].raw, a1 = axis[1].raw, a2 = axis[2].raw;
  return {{int64_t{a1} * l.v[2] - int64_t{a2} * l.v[1], int64_t{a2} * l.v[0] - int64_t{a0} * l.v[2],
           int64_t{a0} * l.v[1] - int64_t{a1} * l.v[0]}};
}

// The parameters that move a point on segment `segment` of digit `digit`
// (segment -1: the palm): root, then the digit's joints up to the segment.
int moving_params(int digit, int segment, int (&out)[kMaxRowParams]) {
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
                const D3& residual_q16, Scale c, const Unit* tangent, Accumulator* acc) {
  Rows rows;
  for (int a = 0; a < 3; ++a) rows.r[a] = scaled(residual_q16.v[a], kPosBits, c);
  if (acc->jacobian()) {
    rows.n = moving_params(digit, segment, rows.param);
    for (int k = 0; k < kMaxRowParams && k < rows.n; ++k) {
      // Columns in Q11.20 mm/rad: the tangent projection's Q1.30 products stay below 2^61.
      V3 col = point_column(pose, rows.param[k], point);
      for (int64_t& v : col.v) v = shift_round(v, 26);
      if (tangent != nullptr) {
        int64_t dt = 0;
        for (int a = 0; a < 3; ++a) dt += tangent[a].raw * col.v[a];
        dt = shift_round(dt, 30);
        for (int a = 0; a < 3; ++a) col.v[a] -= shift_round(tangent[a].raw * dt, 30);
      }
      for (int a = 0; a < 3; ++a) rows.j[k][a] = scaled(col.v[a], 20, c);
    }
  }
  acc->add(rows);
}

// Unit vector of v, Q1.30; false for a zero vector.
bool normalize(const D3& v, Unit (&out)[3]) {
  const uint64_t n2 = static_cast<uint64_t>(dot(v, v));
  if (n2 == 0) return false;
  // v / |v| = v m 2^-e (rsqrt64): |v_a| < 2^27 and m <= 2^31, so the product is exact.
  const Rsqrt r = rsqrt64(n2);
  for (int a = 0; a < 3; ++a) {
    out[a] = Unit{saturate32(shift_round(v.v[a] * int64_t{r.m}, r.e - 30))};
  }
  return true;
}

int64_t dist2(const Vec3P& a, const Vec3P& b) {
  const D3 d = diff(a, b);
  return dot(d, d);
}

// The fiber's bounding boxes, built once per frame (index_fiber).
void index_fiber(const Vec3P* pts, int n, IkFiberIndex* out) {
  for (int b = 0; b < kIkSearchBlocks && b * kIkSearchBlock < n; ++b) {
    for (int a = 0; a < 3; ++a) out->lo[b][a] = out->hi[b][a] = component(pts[b * kIkSearchBlock], a);
    for (int i = b * kIkSearchBlock + 1; i < (b + 1) * kIkSearchBlock && i < n; ++i) {
      for (int a = 0; a < 3; ++a) {
        const int32_t v = component(pts[i], a);
        out->lo[b][a] = v < out->lo[b][a] ? v : out->lo[b][a];
        out->hi[b][a] = v > out->hi[b][a] ? v : out->hi[b][a];
      }
    }
  }
}

// A lower bound of dist2(p, y) over the samples p of block b: y's squared
// distance to the box, with dist2's per-axis clamp (monotone, so still below).
int64_t box_dist2(const IkFiberIndex& index, int b, const Vec3P& y) {
  int64_t sum = 0;
  for (int a = 0; a < 3; ++a) {
    const int32_t v = component(y, a), lo = index.lo[b][a], hi = index.hi[b][a];
    const int64_t gap = v < lo ? clamped_diff(lo, v) : (v > hi ? clamped_diff(v, hi) : 0);
    sum += gap * gap;
  }
  return sum;
}

// The first nearest sample (lowest index among equals), found from a guess:
// sample `hint` (the last answer for this locator) and its block first, then
// every other block whose box could hold a sample as close (box_dist2 <=
// best). A block left out holds only samples farther than the best, so the
// answer is the plain argmin's whatever the hint. Then the closer of the
// sample's two segments where the foot falls inside, as the reference.
IkFoot nearest_on_polyline(const Vec3P* pts, int n, const Vec3P& y, const IkFiberIndex& index,
                           int* hint) {
  int best_i = *hint >= 0 && *hint < n ? *hint : 0;
  int64_t best = dist2(pts[best_i], y);
  const int first_block = best_i / kIkSearchBlock;
  for (int k = 0; k <= kIkSearchBlocks; ++k) {
    const int b = k == 0 ? first_block : k - 1;
    if ((k > 0 && b == first_block) || b * kIkSearchBlock >= n) continue;
    if (box_dist2(index, b, y) > best) continue;
    for (int i = b * kIkSearchBlock; i < (b + 1) * kIkSearchBlock && i < n; ++i) {
      const int64_t d = dist2(pts[i], y);
      if (d < best || (d == best && i < best_i)) {
        best = d;
        best_i = i;
      }
    }
  }
  *hint = best_i;
  IkFoot out{pts[best_i], false, {}};
  for (int side = 0; side < 2; ++side) {
    const int a = side == 0 ? best_i - 1 : best_i;
    const int b = a + 1;
    if (a < 0 || b >= n) continue;
    const D3 seg = diff(pts[b], pts[a]);
    const D3 ya = diff(y, pts[a]);
    const int64_t len2 = dot(seg, seg);
    const int64_t num = dot(ya, seg);
    // Samples are about 1 mm apart; a segment of 1.4 mm or more is not a fiber's
    // (and would overflow the products below).
    if (len2 == 0 || len2 >= (int64_t{1} << 33) || num <= 0 || num >= len2) continue;
    // |y - foot|^2 = |y - a|^2 - u num, u = num / len2: exact to about one raw^2
    // (the rounded foot would be off by |y - foot| LSB, which for a locator
    // centimetres away hides a foot a few micrometres inside the segment).
    const int64_t u30 = div_round(num * (int64_t{1} << 30), len2);
    const int64_t d = dot(ya, ya) - shift_round(u30 * num, 30);
    if (d < best) {
      best = d;
      for (int c = 0; c < 3; ++c) {
        set_component(&out.point, c,
                      saturate32(component(pts[a], c) + div_round(seg.v[c] * num, len2)));
      }
      out.on_segment = normalize(seg, out.tangent);
    }
  }
  return out;
}

// Distal axis rows: u - unit(x_N - x_{N-5}), du = w x u.
void axis_rows(const HandPoseQ& pose, int d, const Vec3P* f, int n, Accumulator* acc) {
  Unit dir[3] = {};
  normalize(diff(f[n - 1], f[n - 1 - kDistalDirectionSamples]), dir);
  const Unit(&rot)[3][3] = pose.segment_rotation[d][2];
  const Unit u[3] = {rot[0][0], rot[1][0], rot[2][0]};
  Rows rows;
  for (int a = 0; a < 3; ++a) rows.r[a] = scaled(int64_t{u[a].raw} - dir[a].raw, 30, kOne);
  if (acc->jacobian()) {
    int params[kMaxRowParams];
    const int np = moving_params(d, 2, params);
    for (int k = 0; k < kMaxRowParams && k < np; ++k) {
      const int p = params[k];
      if (!is_angle(p)) continue;
      const Unit(&w)[3] = pose.joint_axis[p];
      for (int a = 0; a < 3; ++a) {
        const int b = (a + 1) % 3, c = (a + 2) % 3;
        const int64_t wxu = int64_t{w[b].raw} * u[c].raw - int64_t{w[c].raw} * u[b].raw;
        rows.j[rows.n][a] = scaled(wxu, 60, kOne);
      }
      rows.param[rows.n++] = p;
    }
  }
  acc->add(rows);
}

// Dorsum orientation (R_palm - R_target, dR = [w]x R), position, and the plane
// term (n = hub +z: the z row again).
void dorsum_rows(const HandPoseQ& pose, const IkModel& model, Accumulator* acc) {
  const Unit(&palm)[3][3] = pose.palm;
  const bool jacobian = acc->jacobian();
  for (int c = 0; c < 3; ++c) {  // column c of R: rows i = 0..2 over the root angles
    Rows rows;
    for (int i = 0; i < 3; ++i) {
      rows.r[i] = scaled(int64_t{palm[i][c].raw} - model.dorsum_r[i][c].raw, 30, kDorsumRotation);
    }
    if (jacobian) {
      rows.n = 3;
      for (int p = 0; p < 3; ++p) {
        rows.param[p] = p;
        const Unit(&w)[3] = pose.joint_axis[p];
        for (int i = 0; i < 3; ++i) {
          const int b = (i + 1) % 3, e = (i + 2) % 3;
          const int64_t wxr =
              int64_t{w[b].raw} * palm[e][c].raw - int64_t{w[e].raw} * palm[b][c].raw;
          rows.j[p][i] = scaled(wxr, 60, kDorsumRotation);
        }
      }
    }
    acc->add(rows);
  }
  Vec3P dorsum = pose.landmarks[0];
  const Vec3P& local = model.shape.dorsum;
  for (int i = 0; i < 3; ++i) {
    const int64_t rv = int64_t{palm[i][0].raw} * local.x.raw + int64_t{palm[i][1].raw} * local.y.raw +
                       int64_t{palm[i][2].raw} * local.z.raw;
    set_component(&dorsum, i, saturate32(component(dorsum, i) + shift_round(rv, 30)));
  }
  const D3 dp = diff(dorsum, model.dorsum_p);
  // Rows x, y, z, then the plane's z row again.
  for (int block = 0; block < 2; ++block) {
    const int count = block == 0 ? 3 : 1;
    Rows rows;
    for (int a = 0; a < count; ++a) {
      rows.r[a] = scaled(dp.v[block == 0 ? a : 2], kPosBits, kDorsumPosition);
    }
    if (jacobian) {
      rows.n = moving_params(0, -1, rows.param);
      for (int k = 0; k < kMaxRowParams && k < rows.n; ++k) {
        const V3 col = point_column(pose, rows.param[k], dorsum);
        for (int a = 0; a < 3; ++a) {
          rows.j[k][a] = a < count ? scaled(col.v[block == 0 ? a : 2], 46, kDorsumPosition) : 0;
        }
      }
    }
    acc->add(rows);
  }
}

// One row of c (v - target) over parameter p alone.
void param_row(int p, int64_t v, int bits, Scale c, Accumulator* acc) {
  Rows rows;
  rows.r[0] = scaled(v, bits, c);
  if (acc->jacobian()) {
    rows.n = 1;
    rows.param[0] = p;
    rows.j[0][0] = scaled(int64_t{1} << bits, bits, c);
    rows.j[0][1] = rows.j[0][2] = 0;
  }
  acc->add(rows);
}

// Previous frame and joint limit rows of free parameter p.
void param_rows(const int32_t (&theta)[kParameters], const int32_t* previous, int p,
                Accumulator* acc) {
  const int bits = is_angle(p) ? kAngleBits : kPosBits;
  if (previous != nullptr) {
    param_row(p, int64_t{theta[p]} - previous[p], bits,
              is_angle(p) ? kPreviousAngle : kPreviousMm, acc);
  }
  const int64_t over = theta[p] > gen::kUpperLimit[p]   ? int64_t{theta[p]} - gen::kUpperLimit[p]
                       : theta[p] < gen::kLowerLimit[p] ? int64_t{theta[p]} - gen::kLowerLimit[p]
                                                        : 0;
  if (over != 0) param_row(p, over, bits, kLimit, acc);
}

int bit_length(uint64_t v) { return 64 - clz64(v); }

using Matrix = int32_t[kIkMaxFree][kIkMaxFree];

// The factor's order: the digits' joints first, the root (slots 0..5, always
// free) last. J^T J couples a digit only with itself and the root (no row
// holds two digits), so in this order the Cholesky factor has no fill-in
// beyond each row's envelope (its first non-zero column): about 900
// multiply-adds at 26 unknowns instead of 26^3 / 6 = 2900.
constexpr int kRootSlots = 6;

// Bounds that make the factor's int64 arithmetic overflow-free without a
// check per operation: every |L_ij| < 2^31 and every row's sum of squares
// below 2^61 (a row with more cannot be positive definite: A_ii 2^30 <= 2^60),
// so by Cauchy-Schwarz every partial dot product of two rows stays below 2^61;
// the substitutions keep |x| below 2^27, so 25 products of |L| x |x| stay
// below 2^62.7.
constexpr int64_t kEntryLimit = int64_t{1} << 31;
constexpr uint64_t kRowNormLimit = uint64_t{1} << 61;
constexpr int64_t kSolutionLimit = int64_t{1} << 27;

// L y = b, then L^T z = y (L: Q1.30 lower triangle of a, zero left of
// first[i]; x: b in, z out). x is block floating point, true value x 2^block:
// when an entry reaches kSolutionLimit every entry drops 8 bits.
constexpr int kBlockStep = 8;
constexpr int kMaxBlockShifts = 6;

// round(t / d) for d in [1, 2^31), when |result| < kEntryLimit (else false):
// one 64 / 32 division with a 32-bit quotient (div64_32), exactly div_round.
bool div_round_small(int64_t t, int32_t d, int32_t* out) {
  const uint64_t mag = static_cast<uint64_t>(abs64(t)) + static_cast<uint64_t>(d / 2);
  if (mag >= static_cast<uint64_t>(d) << 31) return false;
  const int32_t q = static_cast<int32_t>(div64_32(mag, static_cast<uint32_t>(d)));
  *out = t < 0 ? -q : q;
  return true;
}

bool substitute(const Matrix& a, const int* first, int n, int32_t* x, int* block) {
  int shifts = 0;
  // x_i <- t / L_ii, rescaling the whole block until it is inside the limit.
  const auto settle = [&](int i, int64_t t) {
    int32_t q;
    int64_t v = div_round_small(t, a[i][i], &q) ? q : div_round(t, a[i][i]);
    while (abs64(v) >= kSolutionLimit) {
      if (shifts == kMaxBlockShifts) return false;
      ++shifts;
      *block += kBlockStep;
      for (int k = 0; k < kIkMaxFree && k < n; ++k) {
        x[k] = static_cast<int32_t>(shift_round(x[k], kBlockStep));
      }
      v = shift_round(v, kBlockStep);
    }
    x[i] = static_cast<int32_t>(v);
    return true;
  };
  for (int i = 0; i < kIkMaxFree && i < n; ++i) {
    int64_t t = int64_t{x[i]} * (int64_t{1} << 30);
    for (int k = first[i]; k < i; ++k) t -= int64_t{a[i][k]} * x[k];
    if (!settle(i, t)) return false;
  }
  for (int i = n - 1; i >= 0 && i < kIkMaxFree; --i) {
    int64_t t = int64_t{x[i]} * (int64_t{1} << 30);
    for (int k = i + 1; k < kIkMaxFree && k < n; ++k) {
      if (first[k] <= i) t -= int64_t{a[k][i]} * x[k];
    }
    if (!settle(i, t)) return false;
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
  // order[q]: the slot at factor position q.
  int order[kIkMaxFree];
  const int digits = n > kRootSlots ? n - kRootSlots : 0;
  for (int q = 0; q < kIkMaxFree && q < n; ++q) {
    order[q] = q < digits ? q + (n - digits) : q - digits;
  }
  // A = D H D with D = 2^-e (lower triangle, factor order): diagonal in
  // [2^28, 2^30], |A_ij| <= sqrt(A_ii A_jj) for the positive semidefinite H.
  int first[kIkMaxFree];
  for (int i = 0; i < kIkMaxFree && i < n; ++i) {
    first[i] = i;
    const int oi = order[i];
    for (int j = 0; j <= i; ++j) {
      const int oj = order[j];
      const int64_t h = i == j ? diag[oi] : eq.h[oi][oj];
      if (h == 0) {  // between two digits, always
        a[i][j] = 0;
        continue;
      }
      const int s = e[oi] + e[oj];
      int64_t v;
      if (s >= 0) {
        v = shift_round(h, s < 62 ? s : 62);
      } else if (__builtin_mul_overflow(h, int64_t{1} << (-s), &v)) {
        return false;
      }
      if (abs64(v) >= kEntryLimit) return false;
      a[i][j] = static_cast<int32_t>(v);
      if (v != 0 && j < first[i]) first[i] = j;
    }
  }
  // Cholesky in Q1.30 over the envelope: A = L L^T, L in the lower triangle of a.
  uint64_t norm[kIkMaxFree];  // sum of L_ik^2 over the columns done
  for (int i = 0; i < kIkMaxFree && i < n; ++i) norm[i] = 0;
  for (int j = 0; j < kIkMaxFree && j < n; ++j) {
    const int64_t s = int64_t{a[j][j]} * (int64_t{1} << 30) - static_cast<int64_t>(norm[j]);
    if (s <= 0) return false;
    const int32_t ljj = static_cast<int32_t>(isqrt64(static_cast<uint64_t>(s)));  // <= 2^30
    a[j][j] = ljj;
    for (int i = j + 1; i < kIkMaxFree && i < n; ++i) {
      if (first[i] > j) continue;
      int64_t t = int64_t{a[i][j]} * (int64_t{1} << 30);
      for (int k = first[i] > first[j] ? first[i] : first[j]; k < j; ++k) {
        t -= int64_t{a[i][k]} * a[j][k];
      }
      int32_t l = 0;
      if (t != 0 && !div_round_small(t, ljj, &l)) return false;
      norm[i] += static_cast<uint64_t>(int64_t{l} * l);
      if (norm[i] >= kRowNormLimit) return false;
      a[i][j] = l;
    }
  }
  // b = D g 2^-s with one shared s: max |b| below 2^26 (kSolutionLimit / 2).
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
  const int shared = top - 26;
  int32_t (&x)[kIkMaxFree] = ws->x;
  for (int q = 0; q < kIkMaxFree && q < n; ++q) {
    const int i = order[q];
    const int s = e[i] + shared;  // |x| <= 2^26
    x[q] = static_cast<int32_t>(s >= 0 ? shift_round(eq.g[i], s < 62 ? s : 62)
                                       : eq.g[i] * (int64_t{1} << (-s)));
  }
  int block = 0;
  if (!substitute(a, first, n, x, &block)) return false;
  // step = -z 2^(shared - e - 30) in rad or mm, to Q3.28 / Q15.16.
  for (int q = 0; q < kIkMaxFree && q < n; ++q) {
    const int i = order[q];
    const int s = shared + block - e[i] - 30 + (angle[i] ? kAngleBits : kPosBits);
    int64_t v;
    if (s <= 0) {
      v = shift_round(-int64_t{x[q]}, -s < 62 ? -s : 62);
    } else if (s >= 32 || __builtin_mul_overflow(-int64_t{x[q]}, int64_t{1} << s, &v)) {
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

// RMS of the distal and the spline locators' distances at the result (its feet).
Pos digit_rms(const HandPoseQ& pose, const IkFoot* feet, const Vec3P* f, int n, int d) {
  int64_t sum = dist2(pose.locators[kLocatorDistal + d], f[n - 1]);
  int count = 1;
  for (int role = 0; role < (d == 0 ? 1 : 2); ++role) {
    const int l = role == 0 ? kLocatorIntermediate + d : kLocatorProximal + d - 1;
    sum += dist2(pose.locators[l], feet[l].point);
    ++count;
  }
  return Pos{saturate32(isqrt64(static_cast<uint64_t>(sum / count)))};
}

// The firmware's policy for ik_kernel.hpp.
struct FixedIk {
  using Model = IkModel;
  using Fibers = IkFibers;
  using Result = IkResult;
  using Workspace = IkWorkspace;
  using Pose = HandPoseQ;
  using Vec = Vec3P;
  using Foot = IkFoot;
  using Param = int32_t;
  using Step = int32_t;
  using FiberIndex = IkFiberIndex;
  using Cost = int64_t;
  using Normal = IkWorkspace::Normal;
  using StepFn = DampedStepFn;
  static constexpr Scale kDistalPosition = fh::kDistalPosition;
  static constexpr Scale kSpline = fh::kSpline;

  static void forward(const HandShapeQ& shape, const int32_t (&theta)[kParameters],
                      HandPoseQ* pose) {
    fh::forward(shape, theta, pose);
  }
  static Accumulator accumulator(Normal* eq, const int8_t* slot, int n_free, IkNeed need) {
    return Accumulator(eq, slot, n_free, need);
  }
  static void finish(Accumulator* acc) { acc->finish(); }
  static int64_t cost(const Accumulator& acc) { return acc.cost(); }
  static D3 lever(const Vec3P& a, const Vec3P& b) { return diff(a, b); }
  static void point_rows(const HandPoseQ& pose, int digit, int segment, const Vec3P& point,
                         const D3& residual, Scale c, const Unit* tangent, Accumulator* acc) {
    fh::point_rows(pose, digit, segment, point, residual, c, tangent, acc);
  }
  static void axis_rows(const HandPoseQ& pose, int d, const Vec3P* f, int n, Accumulator* acc) {
    fh::axis_rows(pose, d, f, n, acc);
  }
  static IkFoot nearest(const Vec3P* f, int n, const Vec3P& y, const IkFiberIndex& index,
                        int* hint) {
    return nearest_on_polyline(f, n, y, index, hint);
  }
  static void dorsum_rows(const HandPoseQ& pose, const IkModel& model, Accumulator* acc) {
    fh::dorsum_rows(pose, model, acc);
  }
  static void param_rows(const int32_t (&theta)[kParameters], const int32_t* previous, int p,
                         Accumulator* acc) {
    fh::param_rows(theta, previous, p, acc);
  }
  static void index_fiber(const Vec3P* f, int n, IkFiberIndex* index) {
    fh::index_fiber(f, n, index);
  }
  static int32_t add(int32_t theta, int32_t step) { return saturate32(int64_t{theta} + step); }
  static bool small(int32_t step, bool angle) {
    return abs64(step) < (angle ? kStepTolAngleRaw : kStepTolMmRaw);
  }
  static bool accept(int64_t cost_new, int64_t cost_old) {
    return cost_new <= cost_old + kCostNoiseRaw;
  }
  static bool gradient_small(int64_t g) { return abs64(g) < kGradientTolRaw; }
  static Pos zero_len() { return Pos{}; }
  static Pos rms(const HandPoseQ& pose, const IkFoot* feet, const Vec3P* f, int n, int d) {
    return digit_rms(pose, feet, f, n, d);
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
  const auto pb = ik_detail::make_problem(pol, model, fibers, previous, fs, ws->hint, ws->index);
  ik_detail::locate(pol, pb, theta, &ws->pose, ws->feet[0]);
  return ik_detail::rows(pol, pb, theta, ws->pose, ws->feet[0], IkNeed::kNormal, &ws->eq);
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
