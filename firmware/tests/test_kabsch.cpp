// Fixed-point Kabsch: recovers known transforms, is optimal on noisy data
// (no small rotation or shift lowers its residual), refuses bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "numerics/kabsch.hpp"
#include "tests/no_heap.hpp"

namespace {

struct Mat {
  double m[3][3];
};

Mat random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> g;
  double w = g(rng), x = g(rng), y = g(rng), z = g(rng);
  const double n = std::sqrt(w * w + x * x + y * y + z * z);
  w /= n; x /= n; y /= n; z /= n;
  return {{{w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)},
           {2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)},
           {2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z}}};
}

fh::Pos to_pos(double mm) { return fh::Pos{static_cast<int32_t>(std::lround(mm * 65536.0))}; }
double mm(fh::Pos p) { return p.raw / 65536.0; }

struct Case {
  std::vector<fh::Vec3P> src, dst;
  Mat r;
  double t[3];
};

Case make_case(std::mt19937_64& rng, int n, double noise_mm) {
  std::uniform_real_distribution<double> u(-100.0, 100.0);
  std::normal_distribution<double> g(0.0, noise_mm);
  Case c{{}, {}, random_rotation(rng), {u(rng), u(rng), u(rng)}};
  for (int i = 0; i < n; ++i) {
    const double p[3] = {u(rng), 0.3 * u(rng), 0.1 * u(rng)};  // elongated, like a fiber
    double q[3];
    for (int a = 0; a < 3; ++a) {
      q[a] = c.t[a] + g(rng);
      for (int b = 0; b < 3; ++b) q[a] += c.r.m[a][b] * p[b];
    }
    c.src.push_back({to_pos(p[0]), to_pos(p[1]), to_pos(p[2])});
    c.dst.push_back({to_pos(q[0]), to_pos(q[1]), to_pos(q[2])});
  }
  return c;
}

double ssr(const Case& c, const Mat& r, const double t[3]) {
  double sum = 0.0;
  for (size_t i = 0; i < c.src.size(); ++i) {
    const double p[3] = {mm(c.src[i].x), mm(c.src[i].y), mm(c.src[i].z)};
    const double q[3] = {mm(c.dst[i].x), mm(c.dst[i].y), mm(c.dst[i].z)};
    for (int a = 0; a < 3; ++a) {
      double e = t[a] - q[a];
      for (int b = 0; b < 3; ++b) e += r.m[a][b] * p[b];
      sum += e * e;
    }
  }
  return sum;
}

Mat as_double(const fh::RigidTransform& x, double t[3]) {
  Mat r{};
  for (int a = 0; a < 3; ++a) {
    t[a] = mm(x.t[a]);
    for (int b = 0; b < 3; ++b) r.m[a][b] = x.r[a][b].raw / 1073741824.0;
  }
  return r;
}

TEST(Kabsch, RecoversKnownTransforms) {
  std::mt19937_64 rng(7);
  double worst_r = 0.0, worst_t = 0.0;
  for (int trial = 0; trial < 300; ++trial) {
    const Case c = make_case(rng, 20 + trial * 3, 0.0);
    fh::RigidTransform out{};
    ASSERT_EQ(fh::kabsch(c.src.data(), c.dst.data(), static_cast<int>(c.src.size()), &out),
              fh::KabschStatus::kOk);
    double t[3];
    const Mat r = as_double(out, t);
    for (int a = 0; a < 3; ++a) {
      worst_t = std::fmax(worst_t, std::fabs(t[a] - c.t[a]));
      for (int b = 0; b < 3; ++b) worst_r = std::fmax(worst_r, std::fabs(r.m[a][b] - c.r.m[a][b]));
    }
  }
  RecordProperty("rotation_entry_max_error", std::to_string(worst_r * 1e9) + "e-9");
  RecordProperty("translation_max_error_mm", std::to_string(worst_t * 1e6) + "e-6");
  EXPECT_LT(worst_r, 2e-7);   // Q16 rounding of the points (1.5e-5 mm over ~100 mm)
  EXPECT_LT(worst_t, 1e-4);   // mm
}

TEST(Kabsch, NoisyFitIsOptimal) {
  std::mt19937_64 rng(8);
  for (int trial = 0; trial < 100; ++trial) {
    const Case c = make_case(rng, 251, 0.5);
    fh::RigidTransform out{};
    ASSERT_EQ(fh::kabsch(c.src.data(), c.dst.data(), 251, &out), fh::KabschStatus::kOk);
    double t[3];
    const Mat r = as_double(out, t);
    const double best = ssr(c, r, t);
    EXPECT_LE(best, ssr(c, c.r, c.t) * (1.0 + 1e-9));  // at least as good as the truth
    // First-order optimality: no small rotation about any axis or shift helps.
    for (int axis = 0; axis < 6; ++axis) {
      for (double eps : {-1e-5, 1e-5}) {
        Mat rp = r;
        double tp[3] = {t[0], t[1], t[2]};
        if (axis < 3) {
          const int i = (axis + 1) % 3, j = (axis + 2) % 3;
          for (int b = 0; b < 3; ++b) {  // R <- (I + eps [e_axis]x) R
            rp.m[i][b] = r.m[i][b] - eps * r.m[j][b];
            rp.m[j][b] = r.m[j][b] + eps * r.m[i][b];
          }
        } else {
          tp[axis - 3] += eps * 100.0;
        }
        EXPECT_GE(ssr(c, rp, tp), best * (1.0 - 1e-7)) << "trial " << trial << " axis " << axis;
      }
    }
  }
}

TEST(Kabsch, BadInputIsAStatusAndNothingAllocates) {
  std::vector<fh::Vec3P> same(10, fh::Vec3P{to_pos(1.0), to_pos(2.0), to_pos(3.0)});
  std::vector<fh::Vec3P> far = same;
  far[0].x = to_pos(-20000.0);
  far[1].x = to_pos(20000.0);
  std::mt19937_64 rng(9);
  const Case c = make_case(rng, 100, 0.1);
  fh::RigidTransform out{};
  const unsigned long before = fh::test::g_allocations;
  const fh::KabschStatus few = fh::kabsch(same.data(), same.data(), 2, &out);
  const fh::KabschStatus degenerate = fh::kabsch(same.data(), same.data(), 10, &out);
  const fh::KabschStatus many =
      fh::kabsch(same.data(), same.data(), fh::kKabschMaxPoints + 1, &out);
  const fh::KabschStatus range = fh::kabsch(far.data(), same.data(), 10, &out);
  const fh::KabschStatus ok = fh::kabsch(c.src.data(), c.dst.data(), 100, &out);
  EXPECT_EQ(fh::test::g_allocations, before);
  EXPECT_EQ(few, fh::KabschStatus::kTooFewPoints);
  EXPECT_EQ(degenerate, fh::KabschStatus::kDegenerate);
  EXPECT_EQ(many, fh::KabschStatus::kTooManyPoints);
  EXPECT_EQ(range, fh::KabschStatus::kOutOfRange);
  EXPECT_EQ(ok, fh::KabschStatus::kOk);
}

}  // namespace
