// Registration in fixed point against known answers: a fiber built around the
// real tunnels (goldens, straight beyond the tunnel's ends), moved to a random
// local frame, is registered back to within one upsampled sample of its start
// index; bad input gives a status. (Fidelity against the float reference on the
// same inputs needs the golden vectors of the next step.)
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "registration/register.hpp"
#include "tests/no_heap.hpp"
#include "tests/golden_io.hpp"

namespace {

struct V {
  double x, y, z;
};

std::vector<uint8_t> golden(const std::string& digit) {  // that digit's tunnel table
  return fh::test::read_golden("tables/" + digit + ".fhtt");
}

V rot(const double r[3][3], const V& p) {
  return {r[0][0] * p.x + r[0][1] * p.y + r[0][2] * p.z, r[1][0] * p.x + r[1][1] * p.y + r[1][2] * p.z,
          r[2][0] * p.x + r[2][1] * p.y + r[2][2] * p.z};
}

// The 1 mm tunnel (every m-th template point) inside a 251-point fiber whose
// start index is j0, straight beyond both tunnel ends (hub frame).
std::vector<V> fiber_around(const fh::TunnelTableView& t, int j0) {
  const int m = t.multiplier;
  const int n_tunnel = (t.n_points - 1) / m + 1;
  std::vector<V> knots;
  for (int i = 0; i < n_tunnel; ++i) {
    knots.push_back({t.point(i * m, 0).raw / 65536.0, t.point(i * m, 1).raw / 65536.0,
                     t.point(i * m, 2).raw / 65536.0});
  }
  std::vector<V> f(251);
  auto unit = [](V a, V b) {
    const V d{b.x - a.x, b.y - a.y, b.z - a.z};
    const double n = std::sqrt(d.x * d.x + d.y * d.y + d.z * d.z);
    return V{d.x / n, d.y / n, d.z / n};
  };
  const V back = unit(knots[1], knots[0]);
  const V ahead = unit(knots[knots.size() - 2], knots.back());
  for (int i = 0; i < 251; ++i) {
    const int k = i - j0;
    if (k < 0) {
      f[static_cast<size_t>(i)] = {knots[0].x - k * back.x, knots[0].y - k * back.y,
                                   knots[0].z - k * back.z};
    } else if (k < n_tunnel) {
      f[static_cast<size_t>(i)] = knots[static_cast<size_t>(k)];
    } else {
      const double s = k - (n_tunnel - 1);
      f[static_cast<size_t>(i)] = {knots.back().x + s * ahead.x, knots.back().y + s * ahead.y,
                                   knots.back().z + s * ahead.z};
    }
  }
  return f;
}

TEST(Register, FindsTheTunnelOfEveryDigitInARandomFrame) {
  auto ws = std::make_unique<fh::RegisterWorkspace>();
  std::mt19937_64 rng(21);
  std::normal_distribution<double> g;
  for (const char* digit : {"thumb", "index", "middle", "ring", "pinky"}) {
    const std::vector<uint8_t> bytes = golden(digit);
    fh::TunnelTableView t;
    ASSERT_EQ(fh::parse_tunnel_table(bytes.data(), bytes.size(), &t), fh::TableStatus::kOk);
    const int m = t.multiplier;
    const int lo = (t.search_lo + m - 1) / m;
    const int hi = t.search_hi / m;
    // Inside the range: the straight extensions below make the misfit minimum
    // land up to one upsampled sample off, which at a range edge falls outside.
    for (int trial = 0; trial < 6; ++trial) {
      const int j0 = lo + 1 + (hi - lo - 2) * trial / 5;
      const std::vector<V> hub = fiber_around(t, j0);
      // A random local frame: p_local = Q (p_hub - c).
      double w = g(rng), x = g(rng), y = g(rng), z = g(rng);
      const double nq = std::sqrt(w * w + x * x + y * y + z * z);
      w /= nq; x /= nq; y /= nq; z /= nq;
      const double q[3][3] = {{w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)},
                              {2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)},
                              {2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z}};
      const V c{30.0 * g(rng), 30.0 * g(rng), 30.0 * g(rng)};
      std::vector<fh::Vec3P> local;
      for (const V& p : hub) {
        const V l = rot(q, V{p.x - c.x, p.y - c.y, p.z - c.z});
        local.push_back({fh::Pos{static_cast<int32_t>(std::lround(l.x * 65536))},
                         fh::Pos{static_cast<int32_t>(std::lround(l.y * 65536))},
                         fh::Pos{static_cast<int32_t>(std::lround(l.z * 65536))}});
      }
      const unsigned long before = fh::test::g_allocations;
      const fh::Registration r = fh::register_fiber(local.data(), 251, t, -1, -1, ws.get());
      EXPECT_EQ(fh::test::g_allocations, before);
      ASSERT_EQ(r.status, fh::RegisterStatus::kOk) << digit << " " << fh::to_string(r.status);
      EXPECT_LE(std::abs(r.start_index - m * j0), 1) << digit << " j0 " << j0;
      // The misfit's expansion (sliding sum a^2, cross term, sum b^2) equals
      // the sum of squared differences term by term.
      for (int j = r.lo; j <= r.hi; ++j) {
        int64_t direct = 0;
        for (int i = 0; i < t.n_points - 2; ++i) {
          const int64_t d = int64_t{ws->kappa[j + i]} - ws->template_kappa[i];
          direct += d * d;
        }
        ASSERT_EQ(ws->cost[j], static_cast<uint64_t>(direct)) << digit << " j " << j;
      }
      // Over the tunnel, where the synthetic fiber is exact, the registered fiber
      // lies on the tunnel (a slide of one upsampled sample moves it ~0.1 mm).
      std::vector<fh::Vec3P> back(251);
      fh::apply_transform(r.transform, local.data(), 251, back.data());
      const int n_tunnel = (t.n_points - 1) / m + 1;
      double worst = 0.0;
      for (int i = j0; i < j0 + n_tunnel; ++i) {
        const fh::Vec3P& b = back[static_cast<size_t>(i)];
        const V& h = hub[static_cast<size_t>(i)];
        const double dx = b.x.raw / 65536.0 - h.x, dy = b.y.raw / 65536.0 - h.y,
                     dz = b.z.raw / 65536.0 - h.z;
        worst = std::fmax(worst, std::sqrt(dx * dx + dy * dy + dz * dz));
      }
      EXPECT_LT(worst, 0.35) << digit << " j0 " << j0;
    }
  }
}

TEST(Register, TightBendsTakeTheTermByTermMisfit) {
  // A 1.5 mm radius coil (curvature 0.67 /mm) is beyond the expansion's range
  // (0.5 /mm); the saturating term-by-term sums give the same costs.
  auto ws = std::make_unique<fh::RegisterWorkspace>();
  const std::vector<uint8_t> bytes = golden("ring");
  fh::TunnelTableView t;
  ASSERT_EQ(fh::parse_tunnel_table(bytes.data(), bytes.size(), &t), fh::TableStatus::kOk);
  std::vector<fh::Vec3P> pts(251);
  for (int i = 0; i < 251; ++i) {
    const double a = i / 1.5;  // 1 mm steps on a 1.5 mm circle, rising 0.2 mm a turn
    pts[static_cast<size_t>(i)] = {fh::Pos{static_cast<int32_t>(std::lround(1.5 * std::cos(a) * 65536))},
                                   fh::Pos{static_cast<int32_t>(std::lround(1.5 * std::sin(a) * 65536))},
                                   fh::Pos{static_cast<int32_t>(std::lround(0.03 * i * 65536))}};
  }
  const fh::Registration r = fh::register_fiber(pts.data(), 251, t, -1, -1, ws.get());
  ASSERT_EQ(r.status, fh::RegisterStatus::kOk) << fh::to_string(r.status);
  EXPECT_GT(ws->kappa[r.lo], 1 << 25);
  for (int j = r.lo; j <= r.hi; ++j) {
    int64_t direct = 0;
    for (int i = 0; i < t.n_points - 2; ++i) {
      const int64_t d = int64_t{ws->kappa[j + i]} - ws->template_kappa[i];
      direct += d * d;
    }
    ASSERT_EQ(ws->cost[j], static_cast<uint64_t>(direct)) << " j " << j;
  }
}

TEST(Register, BadInputAndWindows) {
  auto ws = std::make_unique<fh::RegisterWorkspace>();
  const std::vector<uint8_t> bytes = golden("ring");
  fh::TunnelTableView t;
  ASSERT_EQ(fh::parse_tunnel_table(bytes.data(), bytes.size(), &t), fh::TableStatus::kOk);
  std::vector<fh::Vec3P> pts(251);
  for (int i = 0; i < 251; ++i) pts[static_cast<size_t>(i)].x.raw = i * 65536;
  EXPECT_EQ(fh::register_fiber(pts.data(), 3, t, -1, -1, ws.get()).status,
            fh::RegisterStatus::kTooFewPoints);
  EXPECT_EQ(fh::register_fiber(pts.data(), 251, t, 0, t.search_lo - 1, ws.get()).status,
            fh::RegisterStatus::kEmptyRange);
  EXPECT_EQ(fh::register_fiber(pts.data(), 60, t, -1, -1, ws.get()).status,
            fh::RegisterStatus::kFiberTooShort);
  // Tables beyond what the workspace holds: refused before any work.
  fh::TunnelTableView big = t;
  big.multiplier = fh::kMaxRegisterMultiplier + 1;
  EXPECT_EQ(fh::register_fiber(pts.data(), 251, big, -1, -1, ws.get()).status,
            fh::RegisterStatus::kTableTooLarge);
  big = t;
  big.n_points = fh::kMaxRegisterTemplate + 1;
  EXPECT_EQ(fh::register_fiber(pts.data(), 251, big, -1, -1, ws.get()).status,
            fh::RegisterStatus::kTableTooLarge);
  pts[100].y.raw = 1 << 24;  // a 256 mm spike
  EXPECT_EQ(fh::register_fiber(pts.data(), 251, t, -1, -1, ws.get()).status,
            fh::RegisterStatus::kBadFiber);
  std::vector<fh::Vec3P> zeros(251);  // an all-zero fiber: no curvature, coincident points
  const fh::Registration z = fh::register_fiber(zeros.data(), 251, t, -1, -1, ws.get());
  EXPECT_NE(z.status, fh::RegisterStatus::kOk);
}

}  // namespace
