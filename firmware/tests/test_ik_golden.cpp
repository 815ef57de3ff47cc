// Fixed-point IK against the float reference's solve_frame on the same
// (rounded) fibers, hand, placement and starting poses: ik.bin from
// tools/goldens/make_goldens.py.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "generated/fiber_constants.hpp"
#include "ik/ik.hpp"
#include "tests/golden_io.hpp"
#include "tests/no_heap.hpp"

namespace {

using fh::test::get;

constexpr int kTips[5] = {4, 8, 12, 16, 20};  // landmark index of each fingertip

double diff_mm(const fh::Vec3P& a, const double* b) {
  const double dx = a.x.raw / 65536.0 - b[0], dy = a.y.raw / 65536.0 - b[1],
               dz = a.z.raw / 65536.0 - b[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

double theta_value(int p, int32_t raw) {
  return (p >= 3 && p <= 5) ? raw / 65536.0 : raw / 268435456.0;
}

struct Golden {
  fh::IkModel model;
  double cold[fh::kParameters];
  int n_points;
  int records;
  std::vector<uint8_t> blob;
  const uint8_t* first;
};

Golden load() {
  Golden g{};
  g.blob = fh::test::read_golden("ik.bin");
  const fh::test::IkGoldenFile f = fh::test::parse_ik_golden(g.blob);
  EXPECT_GT(f.records, 0);
  g.records = f.records;
  g.n_points = f.header.n_points;
  for (int q = 0; q < fh::kParameters; ++q) g.cold[q] = f.header.cold[q];
  fh::make_ik_model(f.header.shape, f.header.placement, &g.model);
  g.first = f.first;
  return g;
}

int32_t theta_raw(int p, double v) {
  return static_cast<int32_t>(std::lround(v * ((p >= 3 && p <= 5) ? 65536.0 : 268435456.0)));
}

TEST(IkGolden, GradientIsTheDerivativeOfTheObjective) {
  // The objective at the reference's answers equals the reference's cost, and
  // 2 J^T r equals central differences of the fixed-point objective.
  Golden g = load();
  const uint8_t* p = g.first;
  static fh::IkWorkspace ws;
  static fh::Vec3P storage[5][fh::kIkMaxFiberPoints];
  double worst = 0.0;
  for (int r = 0; r < 16; ++r) {
    const fh::test::IkRecord rec = fh::test::get_ik_record(p, g.n_points, storage);
    int32_t theta[fh::kParameters];
    for (int q = 0; q < fh::kParameters; ++q) theta[q] = theta_raw(q, rec.theta[q]);
    const int32_t* prev = rec.has_previous ? rec.previous : nullptr;
    // The objective itself agrees with the reference's (Q15.16 positions: ~1e-6).
    const double cost = static_cast<double>(fh::ik_objective(g.model, rec.fibers, theta, prev, &ws));
    EXPECT_NEAR(cost / std::pow(2.0, 44), rec.cost, 1e-5 * (1.0 + rec.cost)) << "record " << r;
    // Half-way between the start and the reference's answer: gradients well
    // above the fixed-point noise.
    for (int q = 0; q < fh::kParameters; ++q) {
      theta[q] = theta_raw(q, 0.5 * (rec.theta[q] + theta_value(q, rec.initial[q])));
    }
    fh::ik_objective(g.model, rec.fibers, theta, prev, &ws);
    int64_t grad[fh::kIkMaxFree];
    for (int i = 0; i < fh::kIkMaxFree; ++i) grad[i] = ws.eq.g[i];
    fh::FreeSet fs;
    fh::select_free(rec.fibers, &fs);
    for (int i = 0; i < fs.n; ++i) {
      const int q = fs.param[i];
      const int32_t h = fs.angle[i] ? 268435 : 6554;  // 1e-3 rad, 0.1 mm
      // The limit term is a hinge: no central difference across it.
      const int64_t lo = fh::gen::kLowerLimit[q], hi = fh::gen::kUpperLimit[q];
      if (std::min(std::llabs(theta[q] - lo), std::llabs(theta[q] - hi)) < 2 * h) continue;
      int32_t plus[fh::kParameters], minus[fh::kParameters];
      for (int k = 0; k < fh::kParameters; ++k) plus[k] = minus[k] = theta[k];
      plus[q] += h;
      minus[q] -= h;
      const double dc = static_cast<double>(fh::ik_objective(g.model, rec.fibers, plus, prev, &ws) -
                                            fh::ik_objective(g.model, rec.fibers, minus, prev, &ws));
      const double fd = dc / (2.0 * theta_value(q, h));  // d cost / d theta, raw cost units
      const double analytic = 2.0 * static_cast<double>(grad[i]);
      // The objective's own rounding, measured: the spread about the finite
      // difference's line of the objective over +-1024 LSB of theta[q] (4e-6 rad,
      // 2e-5 mm), where the positions' Q15.16 steps show. Each end of the central
      // difference carries up to that spread, so the difference up to spread / h.
      double spread = 0.0;
      const double c0 = static_cast<double>(fh::ik_objective(g.model, rec.fibers, theta, prev, &ws));
      for (int k = -1024; k <= 1024; k += 128) {
        plus[q] = theta[q] + k;
        const double c = static_cast<double>(fh::ik_objective(g.model, rec.fibers, plus, prev, &ws));
        spread = std::fmax(spread, std::fabs(c - c0 - fd * theta_value(q, k)));
      }
      const double rounding = 2.0 * spread / (2.0 * theta_value(q, h));
      // Truncation (h^2 f''' / 6): within 5 % of the larger of the gradient and 1e-2.
      const double scale = std::fmax(std::fabs(fd), 1e-2 * std::pow(2.0, 44));
      const double rel = std::fmax(std::fabs(fd - analytic) - rounding, 0.0) / scale;
      worst = std::fmax(worst, rel);
      EXPECT_LE(rel, 5e-2) << "record " << r << " parameter " << q << ": analytic " << analytic
                           << " finite difference " << fd << " rounding " << rounding;
    }
  }
  RecordProperty("gradient_worst_relative_error", std::to_string(worst));
}

TEST(IkGolden, ColdStartPutsThePalmOnThePlacementAsTheReference) {
  const Golden g = load();
  for (int p = 0; p < fh::kParameters; ++p) {
    const double tol = (p >= 3 && p <= 5) ? 1e-4 : 1e-7;  // mm, rad
    EXPECT_NEAR(theta_value(p, g.model.cold_start[p]), g.cold[p], tol) << "parameter " << p;
  }
}

TEST(IkGolden, FingertipsAgreeWithTheFloatReference) {
  Golden g = load();
  const uint8_t* p = g.first;
  static fh::IkWorkspace ws;
  static fh::Vec3P fibers[5][fh::kIkMaxFiberPoints];
  std::vector<double> tip_diffs;
  double worst_landmark = 0.0;
  int same_iterations = 0, same_converged = 0;
  for (int r = 0; r < g.records; ++r) {
    const fh::test::IkRecord rec = fh::test::get_ik_record(p, g.n_points, fibers);
    const uint8_t mask = rec.mask;
    const bool has_previous = rec.has_previous;
    const int32_t(&initial)[fh::kParameters] = rec.initial;
    const int32_t(&previous)[fh::kParameters] = rec.previous;
    const fh::IkFibers& in = rec.fibers;
    const double(&landmarks)[fh::kLandmarks][3] = rec.landmarks;
    const int iterations = rec.iterations;
    const bool converged = rec.converged;
    fh::IkResult out{};
    const unsigned long before = fh::test::g_allocations;
    fh::solve_ik(g.model, in, initial, has_previous ? previous : nullptr, &ws, &out);
    ASSERT_EQ(fh::test::g_allocations, before);
    ASSERT_TRUE(out.solved);
    fh::HandPoseQ pose{};
    fh::forward(g.model.shape, out.theta, &pose);
    for (int t : kTips) tip_diffs.push_back(diff_mm(pose.landmarks[t], landmarks[t]));
    for (int l = 0; l < fh::kLandmarks; ++l) {
      worst_landmark = std::fmax(worst_landmark, diff_mm(pose.landmarks[l], landmarks[l]));
    }
    if (std::getenv("FH_IK_TRACE") != nullptr) {  // one line per frame, to diagnose a change
      double w = 0.0;
      for (int t : kTips) w = std::fmax(w, diff_mm(pose.landmarks[t], landmarks[t]));
      std::printf("record %d mask %u prev %d: ref it %d conv %d, fw it %d conv %d, tip %.2e\n", r,
                  mask, has_previous, iterations, converged, out.iterations, out.converged, w);
    }
    same_iterations += out.iterations == iterations ? 1 : 0;
    same_converged += out.converged == converged ? 1 : 0;
    // Held joints keep their starting values exactly.
    for (int d = 0; d < 5; ++d) {
      if ((mask & (1U << d)) != 0U) continue;
      for (int k = 0; k < 4; ++k) {
        const int q = fh::kDigitParameterStart + 4 * d + k;
        EXPECT_EQ(out.theta[q], initial[q]) << "record " << r << " parameter " << q;
      }
    }
    EXPECT_EQ(out.theta[fh::kWristFlex], initial[fh::kWristFlex]);
    EXPECT_EQ(out.theta[fh::kWristDev], initial[fh::kWristDev]);
  }
  ASSERT_EQ(static_cast<size_t>(p - g.blob.data()), g.blob.size());
  std::sort(tip_diffs.begin(), tip_diffs.end());
  const double p50 = tip_diffs[tip_diffs.size() / 2];
  const double p99 = tip_diffs[static_cast<size_t>(0.99 * static_cast<double>(tip_diffs.size() - 1))];
  const double worst = tip_diffs.back();
  RecordProperty("frames", g.records);
  RecordProperty("fingertip_diff_mm_p50", std::to_string(p50));
  RecordProperty("fingertip_diff_mm_p99", std::to_string(p99));
  RecordProperty("fingertip_diff_mm_max", std::to_string(worst));
  RecordProperty("landmark_diff_mm_max", std::to_string(worst_landmark));
  RecordProperty("same_iterations", same_iterations);
  RecordProperty("same_converged", same_converged);
  std::printf("IK golden: %d frames, fingertip diff p50 %.2e p99 %.2e max %.2e mm; "
              "same iterations %d, same converged %d\n",
              g.records, p50, p99, worst, same_iterations, same_converged);
  EXPECT_LE(p99, 0.01);
  EXPECT_LE(worst, 0.1);
}

}  // namespace
