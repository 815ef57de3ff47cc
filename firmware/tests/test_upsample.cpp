// Spline upsampling: reproduces cubics exactly, matches a dense double solve of
// the not-a-knot system on fiber-like curves, keeps the knots, refuses bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <memory>
#include <random>
#include <vector>

#include "registration/upsample.hpp"
#include "tests/no_heap.hpp"

namespace {

using Points = std::vector<fh::Vec3P>;

int32_t raw(double v) { return static_cast<int32_t>(std::lround(v)); }

// Dense double oracle: solve the full (n x n) not-a-knot system for M by
// Gaussian elimination with partial pivoting, then evaluate the cubic pieces.
std::vector<double> spline_double(const std::vector<double>& y, int m) {
  const int n = static_cast<int>(y.size());
  std::vector<std::vector<double>> a(static_cast<size_t>(n), std::vector<double>(static_cast<size_t>(n + 1), 0.0));
  auto at = [&](int r, int c) -> double& { return a[static_cast<size_t>(r)][static_cast<size_t>(c)]; };
  at(0, 0) = 1; at(0, 1) = -2; at(0, 2) = 1;
  at(n - 1, n - 3) = 1; at(n - 1, n - 2) = -2; at(n - 1, n - 1) = 1;
  for (int i = 1; i < n - 1; ++i) {
    at(i, i - 1) = 1; at(i, i) = 4; at(i, i + 1) = 1;
    at(i, n) = 6 * (y[static_cast<size_t>(i - 1)] - 2 * y[static_cast<size_t>(i)] +
                    y[static_cast<size_t>(i + 1)]);
  }
  for (int c = 0; c < n; ++c) {
    int piv = c;
    for (int r = c + 1; r < n; ++r) if (std::fabs(at(r, c)) > std::fabs(at(piv, c))) piv = r;
    std::swap(a[static_cast<size_t>(c)], a[static_cast<size_t>(piv)]);
    for (int r = c + 1; r < n; ++r) {
      const double f = at(r, c) / at(c, c);
      for (int k = c; k <= n; ++k) at(r, k) -= f * at(c, k);
    }
  }
  std::vector<double> mm(static_cast<size_t>(n));
  for (int r = n - 1; r >= 0; --r) {
    double s = at(r, n);
    for (int k = r + 1; k < n; ++k) s -= at(r, k) * mm[static_cast<size_t>(k)];
    mm[static_cast<size_t>(r)] = s / at(r, r);
  }
  std::vector<double> out;
  for (int i = 0; i + 1 < n; ++i) {
    for (int k = 0; k < m; ++k) {
      const double t = static_cast<double>(k) / m, s = 1.0 - t;
      const size_t u = static_cast<size_t>(i);
      out.push_back(s * y[u] + t * y[u + 1] + (s * s * s - s) * mm[u] / 6 +
                    (t * t * t - t) * mm[u + 1] / 6);
    }
  }
  out.push_back(y.back());
  return out;
}

Points run(const Points& p, int m) {
  Points out(static_cast<size_t>((static_cast<int>(p.size()) - 1) * m + 1));
  EXPECT_EQ(fh::upsample(p.data(), static_cast<int>(p.size()), m, out.data()),
            fh::UpsampleStatus::kOk);
  return out;
}

TEST(Upsample, ReproducesCubicsAndKeepsKnots) {
  for (int n : {4, 5, 6, 17, 251}) {
    for (int m : {1, 2, 3, 5}) {
      Points p;
      auto cubic = [](double u, double a, double b, double c, double d) {
        return a + b * u + c * u * u + d * u * u * u;
      };
      for (int i = 0; i < n; ++i) {
        const double u = i;
        p.push_back({fh::Pos{raw(cubic(u, -1e6, 4096, -40, 1))}, fh::Pos{raw(cubic(u, 5e5, -300, 7, 0))},
                     fh::Pos{raw(cubic(u, 0, 65536, 0, 0))}});
      }
      const Points out = run(p, m);
      for (size_t j = 0; j < out.size(); ++j) {
        const double u = static_cast<double>(j) / m;
        ASSERT_LE(std::fabs(out[j].x.raw - cubic(u, -1e6, 4096, -40, 1)), 1.0) << n << " " << m;
        ASSERT_LE(std::fabs(out[j].y.raw - cubic(u, 5e5, -300, 7, 0)), 1.0);
        ASSERT_LE(std::fabs(out[j].z.raw - cubic(u, 0, 65536, 0, 0)), 1.0);
        if (j % static_cast<size_t>(m) == 0) {
          ASSERT_EQ(out[j].x.raw, p[j / static_cast<size_t>(m)].x.raw);
        }
      }
    }
  }
}

TEST(Upsample, MatchesADenseDoubleSolveOnFiberLikeCurves) {
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  double worst = 0.0;
  for (int trial = 0; trial < 40; ++trial) {
    const int n = 40 + trial * 5;
    const double radius = 8.0 + 30.0 * (1.0 + u(rng));
    std::vector<double> ys[3];
    Points p;
    for (int i = 0; i < n; ++i) {  // helix-like, 1 mm apart, with a wobble
      const double s = i / radius;
      const double q[3] = {radius * std::cos(s) + 2 * std::sin(0.3 * i), radius * std::sin(s),
                           0.2 * i + u(rng) * 0.01};
      p.push_back({fh::Pos{raw(q[0] * 65536)}, fh::Pos{raw(q[1] * 65536)},
                   fh::Pos{raw(q[2] * 65536)}});
      ys[0].push_back(p.back().x.raw);
      ys[1].push_back(p.back().y.raw);
      ys[2].push_back(p.back().z.raw);
    }
    const Points out = run(p, 3);
    for (int a = 0; a < 3; ++a) {
      const std::vector<double> want = spline_double(ys[a], 3);
      for (size_t j = 0; j < out.size(); ++j) {
        const int32_t got = a == 0 ? out[j].x.raw : (a == 1 ? out[j].y.raw : out[j].z.raw);
        worst = std::fmax(worst, std::fabs(got - want[j]));
      }
    }
  }
  RecordProperty("max_diff_lsb", std::to_string(worst));
  EXPECT_LE(worst, 1.0);  // raw LSB of Q15.16
}

TEST(Upsample, EveryMultiplierAndExtraBitsMatchTheDoubleSolve) {
  // Each multiplier has its own denominator 6 m^3 2^(10 - extra bits), divided
  // as a shift and a 64 / 32 division; the caller's scratch gives the same samples.
  std::mt19937_64 rng(14);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  auto scratch = std::make_unique<fh::UpsampleScratch>();
  for (int m = 1; m <= fh::kMaxMultiplier; ++m) {
    for (int extra : {0, 3, 7}) {
      const int n = 30 + 7 * m;
      std::vector<double> ys[3];
      Points p;
      for (int i = 0; i < n; ++i) {
        const double q[3] = {20.0 * std::cos(i / 15.0) + u(rng) * 0.1, 20.0 * std::sin(i / 15.0),
                             0.3 * i};
        p.push_back({fh::Pos{raw(q[0] * 65536)}, fh::Pos{raw(q[1] * 65536)},
                     fh::Pos{raw(q[2] * 65536)}});
        ys[0].push_back(p.back().x.raw);
        ys[1].push_back(p.back().y.raw);
        ys[2].push_back(p.back().z.raw);
      }
      Points out(static_cast<size_t>((n - 1) * m + 1)), again(out.size());
      ASSERT_EQ(fh::upsample(p.data(), n, m, out.data(), extra), fh::UpsampleStatus::kOk);
      ASSERT_EQ(fh::upsample(p.data(), n, m, again.data(), scratch.get(), extra),
                fh::UpsampleStatus::kOk);
      double worst = 0.0;
      for (int a = 0; a < 3; ++a) {
        const std::vector<double> want = spline_double(ys[a], m);
        for (size_t j = 0; j < out.size(); ++j) {
          const int32_t got = a == 0 ? out[j].x.raw : (a == 1 ? out[j].y.raw : out[j].z.raw);
          worst = std::fmax(worst, std::fabs(got - std::ldexp(want[j], extra)));
          EXPECT_EQ(got, a == 0 ? again[j].x.raw : (a == 1 ? again[j].y.raw : again[j].z.raw));
        }
      }
      EXPECT_LE(worst, 1.0) << "m " << m << " extra bits " << extra;
    }
  }
}

TEST(Upsample, TheLargestAcceptedKinkAtQ8_23StaysExact) {
  // A 3.9 mm kink passes the 4 mm guard at 23 fraction bits; the sweep's
  // products then exceed int64 (found by fuzz_device_command), so they are
  // split. The result still matches the dense double solve.
  for (int n : {6, 7, 40}) {
    std::vector<double> xs(static_cast<size_t>(n), 0.0), ys(static_cast<size_t>(n), 0.0);
    xs[2] = (1 << 24) - (1 << 20) - 1;  // the second difference at knot 2 is -2x: in range
    ys[static_cast<size_t>(n) - 3] = -((1 << 23) + 12345);
    Points p;
    for (size_t i = 0; i < xs.size(); ++i) p.push_back({fh::Pos{raw(xs[i])}, fh::Pos{raw(ys[i])}, fh::Pos{0}});
    Points out(static_cast<size_t>((n - 1) * 3 + 1));
    ASSERT_EQ(fh::upsample(p.data(), n, 3, out.data(), 0, -1, -1, 23), fh::UpsampleStatus::kOk);
    const std::vector<double> wx = spline_double(xs, 3), wy = spline_double(ys, 3);
    for (size_t j = 0; j < out.size(); ++j) {
      EXPECT_LE(std::fabs(out[j].x.raw - wx[j]), 1.0) << "n " << n << " sample " << j;
      EXPECT_LE(std::fabs(out[j].y.raw - wy[j]), 1.0) << "n " << n << " sample " << j;
    }
  }
}

TEST(Upsample, BadInputIsAStatusAndNothingAllocates) {
  Points p(10, fh::Vec3P{});
  Points out(100);
  p[5].x.raw = 1 << 20;  // a 16 mm spike
  const unsigned long before = fh::test::g_allocations;
  EXPECT_EQ(fh::upsample(p.data(), 3, 3, out.data()), fh::UpsampleStatus::kTooFewPoints);
  EXPECT_EQ(fh::upsample(p.data(), 10, 0, out.data()), fh::UpsampleStatus::kBadMultiplier);
  EXPECT_EQ(fh::upsample(p.data(), 10, 9, out.data()), fh::UpsampleStatus::kBadMultiplier);
  EXPECT_EQ(fh::upsample(p.data(), fh::kMaxSplineKnots + 1, 3, out.data()),
            fh::UpsampleStatus::kTooManyPoints);
  EXPECT_EQ(fh::upsample(p.data(), 10, 3, out.data()), fh::UpsampleStatus::kOutOfRange);
  EXPECT_EQ(fh::test::g_allocations, before);
}

}  // namespace
