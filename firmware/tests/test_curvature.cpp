// Fixed-point circumcircle curvature against double on the same quantised
// points, and against the host's tunnel tables (curvature computed in double).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "numerics/fixed_math.hpp"
#include "registration/curvature.hpp"
#include "registration/tunnel_table.hpp"
#include "tests/golden_io.hpp"

namespace {

fh::Pos to_pos(double mm) { return fh::Pos{static_cast<int32_t>(std::lround(mm * 65536.0))}; }

double curvature_double(const fh::Vec3P& a, const fh::Vec3P& b, const fh::Vec3P& c) {
  const double pa[3] = {a.x.raw / 65536.0, a.y.raw / 65536.0, a.z.raw / 65536.0};
  const double pb[3] = {b.x.raw / 65536.0, b.y.raw / 65536.0, b.z.raw / 65536.0};
  const double pc[3] = {c.x.raw / 65536.0, c.y.raw / 65536.0, c.z.raw / 65536.0};
  double u[3], v[3], w[3];
  for (int k = 0; k < 3; ++k) {
    u[k] = pb[k] - pa[k];
    v[k] = pc[k] - pb[k];
    w[k] = pc[k] - pa[k];
  }
  const double cx = u[1] * v[2] - u[2] * v[1], cy = u[2] * v[0] - u[0] * v[2],
               cz = u[0] * v[1] - u[1] * v[0];
  const double den = std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]) *
                     std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) *
                     std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
  return den > 0 ? 2.0 * std::sqrt(cx * cx + cy * cy + cz * cz) / den : 0.0;
}

TEST(Curvature, MatchesDoubleOnCirclesOfEveryRadiusAndSpacing) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  double worst = 0.0;
  for (int i = 0; i < 200000; ++i) {
    const double radius = std::exp(std::log(0.6) + (std::log(5000.0) - std::log(0.6)) *
                                   (0.5 + 0.5 * unit(rng)));
    const double step = (i % 3 == 0) ? 1.0 : (i % 3 == 1 ? 1.0 / 3.0 : 0.1);
    const double phi = step / radius;
    const double c0[3] = {100 * unit(rng), 100 * unit(rng), 100 * unit(rng)};
    const double th = unit(rng) * M_PI;
    auto at = [&](double ang) {
      return fh::Vec3P{to_pos(c0[0] + radius * std::cos(th + ang)),
                       to_pos(c0[1] + radius * std::sin(th + ang)), to_pos(c0[2] + 0.3 * ang)};
    };
    const fh::Vec3P a = at(0.0), b = at(phi), c = at(2 * phi);
    const double want = curvature_double(a, b, c) * (1 << 30);
    const int32_t got = fh::circumcircle_curvature(a, b, c);
    if (want >= 2147483647.0) {
      EXPECT_EQ(got, INT32_MAX);
      continue;
    }
    // Relative 2^-29 of the value (the mantissas' precision) plus the final rounding.
    const double tol = 0.5 + want * 4e-9;
    if (want > 1048576.0) worst = std::fmax(worst, std::fabs(got - want) / want);  // > 1e-3 /mm
    ASSERT_LE(std::fabs(got - want), tol) << "radius " << radius << " step " << step;
  }
  RecordProperty("relative_error_max_above_1e-3_per_mm", std::to_string(worst * 1e9) + "e-9");
}

TEST(Curvature, DegenerateTripletsAndOutOfRange) {
  const fh::Vec3P a{to_pos(1), to_pos(2), to_pos(3)};
  const fh::Vec3P b{to_pos(2), to_pos(3), to_pos(4)};
  const fh::Vec3P c{to_pos(3), to_pos(4), to_pos(5)};
  EXPECT_EQ(fh::circumcircle_curvature(a, b, c), 0);  // collinear
  EXPECT_EQ(fh::circumcircle_curvature(a, a, c), 0);  // repeated point
  const fh::Vec3P far{to_pos(40), to_pos(2), to_pos(3)};
  EXPECT_EQ(fh::circumcircle_curvature(a, far, c), -1);
}

TEST(Curvature, ReproducesTheTunnelTables) {
  // The host computed the table curvature in double from the unquantised points;
  // here it is recomputed from the quantised ones: agreement to the point rounding.
  for (const char* digit : {"thumb", "index", "middle", "ring", "pinky"}) {
    const std::vector<uint8_t> bytes =
        fh::test::read_golden(std::string("tables/") + digit + ".fhtt");
    fh::TunnelTableView t;
    ASSERT_EQ(fh::parse_tunnel_table(bytes.data(), bytes.size(), &t), fh::TableStatus::kOk);
    std::vector<fh::Vec3P> pts(static_cast<size_t>(t.n_points));
    for (int i = 0; i < t.n_points; ++i) {
      pts[static_cast<size_t>(i)] = {t.point(i, 0), t.point(i, 1), t.point(i, 2)};
    }
    std::vector<int32_t> kappa(static_cast<size_t>(t.n_points - 2));
    fh::discrete_curvature(pts.data(), t.n_points, kappa.data());
    double worst = 0.0;
    for (int i = 0; i + 2 < t.n_points; ++i) {
      const int32_t mine = kappa[static_cast<size_t>(i)];
      worst = std::fmax(worst, std::fabs(double(mine) - t.curvature_raw(i)) / 1073741824.0);
    }
    // Point rounding (7.6e-6 mm) over a 1/3 mm spacing moves curvature by up to ~2e-4 /mm.
    EXPECT_LT(worst, 3e-4) << digit;
    RecordProperty(std::string(digit) + "_table_curvature_diff_per_mm", std::to_string(worst));
  }
}

// The curvature's exact floors without 64-bit division (fixed_math.hpp), against
// the compiler's 64-bit division and isqrt64 over random and edge inputs.
TEST(Curvature, DivisionAndRootHelpersAreExactFloors) {
  std::mt19937_64 rng(13);
  long wrong = 0;
  for (int i = 0; i < 2000000; ++i) {
    const uint64_t n = rng() >> (rng() % 64);
    wrong += fh::isqrt64_nodiv(n) != fh::isqrt64(n) ? 1 : 0;
    uint32_t d = static_cast<uint32_t>(rng() >> (32 + rng() % 32));
    d = d == 0 ? 1 : d;
    const uint64_t num = ((rng() % d) << 32) | (rng() & 0xFFFFFFFFU);  // quotient < 2^32
    wrong += fh::div64_32(num, d) != num / d ? 1 : 0;
  }
  for (uint64_t r = 1; r < (uint64_t{1} << 32); r += 65521) {  // around perfect squares
    for (uint64_t n : {r * r - 1, r * r, r * r + 1}) wrong += fh::isqrt64_nodiv(n) != fh::isqrt64(n) ? 1 : 0;
  }
  for (uint64_t n : {uint64_t{0}, uint64_t{1}, ~uint64_t{0}, ~uint64_t{0} - 1, uint64_t{1} << 62}) {
    wrong += fh::isqrt64_nodiv(n) != fh::isqrt64(n) ? 1 : 0;
  }
  const uint32_t ds[] = {1U, 2U, 0xFFFFU, 0x10000U, 0x80000000U, 0xFFFFFFFFU};
  for (uint32_t d : ds) {
    const uint64_t top = uint64_t{d} * 0xFFFFFFFFULL + (d - 1);  // the largest n with n / d < 2^32
    wrong += fh::div64_32(top, d) != top / d ? 1 : 0;
    wrong += fh::div64_32(0, d) != 0 ? 1 : 0;
  }
  EXPECT_EQ(wrong, 0);
}

}  // namespace
