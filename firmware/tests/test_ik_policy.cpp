// The IK's numeric policy: the damped solve in fixed point (the firmware's),
// in double and in float, on the same fixed-point normal equations of the
// IK golden frames. What differs between the fixed and double runs is the
// fixed-point solve's own error; what remains between the double run and the
// float reference is the rest (fixed-point FK, residual rows, inputs).
// (The float and double solves live here, outside the firmware libraries,
// which are built without floating point.)
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "ik/ik.hpp"
#include "tests/float_policies.hpp"
#include "tests/golden_io.hpp"

namespace {

// The damped system solved by Eigen's Cholesky (LLT) in T, as the
// reference's numpy solve; fixed-size storage, no heap (EIGEN_NO_MALLOC).
template <typename T>
bool float_damped_step(const fh::IkWorkspace::Normal& eq, int n, int mu_exp, const bool* angle,
                       fh::IkWorkspace* /*ws*/, int32_t* step) {
  using Matrix = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, 0, fh::kIkMaxFree,
                               fh::kIkMaxFree>;
  using Vector = Eigen::Matrix<T, Eigen::Dynamic, 1, 0, fh::kIkMaxFree, 1>;
  const T lsb = static_cast<T>(std::ldexp(1.0, -44));
  const T mu = static_cast<T>(std::pow(10.0, mu_exp));
  Matrix a(n, n);
  Vector g(n);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) a(i, j) = static_cast<T>(eq.h[i][j]) * lsb;
    a(i, i) += mu * a(i, i) + static_cast<T>(1e-12);
    g(i) = -static_cast<T>(eq.g[i]) * lsb;
  }
  const Eigen::LLT<Matrix> llt(a);
  if (llt.info() != Eigen::Success) return false;
  const Vector x = llt.solve(g);
  for (int i = 0; i < n; ++i) {
    const double raw = std::ldexp(static_cast<double>(x(i)), angle[i] ? 28 : 16);
    if (!std::isfinite(raw) || std::fabs(raw) >= 2147483647.0) return false;
    step[i] = static_cast<int32_t>(std::lround(raw));
  }
  return true;
}

double diff_mm(const fh::Vec3P& a, const fh::Vec3P& b) {
  const double dx = (a.x.raw - b.x.raw) / 65536.0, dy = (a.y.raw - b.y.raw) / 65536.0,
               dz = (a.z.raw - b.z.raw) / 65536.0;
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

double diff_mm(const fh::Vec3P& a, const double* b) {
  const double dx = a.x.raw / 65536.0 - b[0], dy = a.y.raw / 65536.0 - b[1],
               dz = a.z.raw / 65536.0 - b[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

constexpr int kTips[5] = {4, 8, 12, 16, 20};

struct PolicyRun {
  double worst_vs_fixed = 0.0;
  double worst_vs_reference = 0.0;
};

TEST(IkPolicy, FixedDoubleAndFloatSolvesAgree) {
  const std::vector<uint8_t> blob = fh::test::read_golden("ik.bin");
  const fh::test::IkGoldenFile file = fh::test::parse_ik_golden(blob);
  ASSERT_GT(file.records, 0);
  const uint8_t* p = file.first;
  const int records = file.records;
  const fh::test::IkHeader& h = file.header;
  static fh::IkModel model;
  fh::make_ik_model(h.shape, h.placement, &model);
  static fh::IkWorkspace ws;
  static fh::Vec3P storage[5][fh::kIkMaxFiberPoints];
  static fh::HandPoseQ pose_fixed, pose_other;
  PolicyRun as_double, as_float;
  for (int r = 0; r < records; ++r) {
    const fh::test::IkRecord rec = fh::test::get_ik_record(p, h.n_points, storage);
    const int32_t* prev = rec.has_previous ? rec.previous : nullptr;
    fh::IkResult fixed{}, other{};
    fh::solve_ik(model, rec.fibers, rec.initial, prev, &ws, &fixed);
    fh::forward(model.shape, fixed.theta, &pose_fixed);
    for (auto [run, fn] : {std::pair<PolicyRun*, fh::DampedStepFn>{&as_double, float_damped_step<double>},
                           std::pair<PolicyRun*, fh::DampedStepFn>{&as_float, float_damped_step<float>}}) {
      fh::solve_ik(model, rec.fibers, rec.initial, prev, &ws, &other, fn);
      fh::forward(model.shape, other.theta, &pose_other);
      for (int t : kTips) {
        run->worst_vs_fixed = std::fmax(run->worst_vs_fixed,
                                        diff_mm(pose_other.landmarks[t], pose_fixed.landmarks[t]));
        run->worst_vs_reference = std::fmax(run->worst_vs_reference,
                                            diff_mm(pose_other.landmarks[t], rec.landmarks[t]));
      }
    }
  }
  RecordProperty("double_vs_fixed_mm", std::to_string(as_double.worst_vs_fixed));
  RecordProperty("double_vs_reference_mm", std::to_string(as_double.worst_vs_reference));
  RecordProperty("float_vs_fixed_mm", std::to_string(as_float.worst_vs_fixed));
  RecordProperty("float_vs_reference_mm", std::to_string(as_float.worst_vs_reference));
  std::printf("IK policy, fingertips over %d frames: double solve vs fixed %.2e mm, vs reference "
              "%.2e mm; float solve vs fixed %.2e mm, vs reference %.2e mm\n",
              records, as_double.worst_vs_fixed, as_double.worst_vs_reference,
              as_float.worst_vs_fixed, as_float.worst_vs_reference);
  // Measured: all three solves land within 1e-4 mm of each other. Gauss-Newton
  // corrects a step's error at the next iteration, so even a float solve of
  // normal equations with condition numbers near 1e6 is no worse; what
  // separates the firmware from the reference (~5e-5 mm) is the fixed-point
  // FK and residual rows, not the linear algebra.
  EXPECT_LE(as_double.worst_vs_fixed, 1e-3);
  EXPECT_LE(as_float.worst_vs_fixed, 1e-3);
  EXPECT_LE(as_double.worst_vs_reference, 1e-3);
}

}  // namespace

namespace {

double theta_value(int p, int32_t raw) { return std::ldexp(raw, (p >= 3 && p <= 5) ? -16 : -28); }

TEST(IkPolicy, TheWholeIkInDoubleIsTheReferencesAndFixedPointCostsMicrometres) {
  using D = fh::test::FloatIk<double>;
  const std::vector<uint8_t> blob = fh::test::read_golden("ik.bin");
  const fh::test::IkGoldenFile file = fh::test::parse_ik_golden(blob);
  ASSERT_GT(file.records, 0);
  const uint8_t* p = file.first;
  const int records = file.records;
  const fh::test::IkHeader& h = file.header;
  static fh::IkModel model;
  fh::make_ik_model(h.shape, h.placement, &model);
  static D::Model dmodel;
  dmodel.shape = fh::test::to_float<double>(h.shape);
  double r[3][3], t[3];
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) r[i][j] = std::ldexp(h.placement.r[i][j].raw, -30);
    t[i] = std::ldexp(h.placement.t[i].raw, -16);
  }
  const double dorsum[3] = {dmodel.shape.dorsum.x, dmodel.shape.dorsum.y, dmodel.shape.dorsum.z};
  double target[3] = {0.0, 0.0, 0.0};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      dmodel.dorsum_r[i][j] = r[j][i];  // R^T
      target[i] += r[j][i] * (dorsum[j] - t[j]);
    }
  }
  dmodel.dorsum_p = {target[0], target[1], target[2]};
  static fh::IkWorkspace ws;
  static D::Workspace dws;
  static fh::Vec3P storage[5][fh::kIkMaxFiberPoints];
  static D::Vec dfibers[5][fh::kIkMaxFiberPoints];
  static fh::HandPoseQ pose_fixed;
  static D::Pose pose_double;
  double double_vs_reference = 0.0, fixed_vs_double = 0.0;
  int same_iterations = 0;
  for (int k = 0; k < records; ++k) {
    const fh::test::IkRecord rec = fh::test::get_ik_record(p, h.n_points, storage);
    D::Fibers df;
    df.n = rec.fibers.n;
    for (int d = 0; d < 5; ++d) {
      if (rec.fibers.points[d] == nullptr) continue;
      for (int i = 0; i < df.n; ++i) {
        const fh::Vec3P& q = rec.fibers.points[d][i];
        dfibers[d][i] = {std::ldexp(q.x.raw, -16), std::ldexp(q.y.raw, -16),
                         std::ldexp(q.z.raw, -16)};
      }
      df.points[d] = dfibers[d];
    }
    double initial[fh::kParameters], previous[fh::kParameters];
    for (int q = 0; q < fh::kParameters; ++q) {
      initial[q] = theta_value(q, rec.initial[q]);
      previous[q] = theta_value(q, rec.previous[q]);
    }
    D::Result dout{};
    fh::solve_ik_t(D{}, dmodel, df, initial, rec.has_previous ? previous : nullptr, &dws, &dout,
                   D::damped_step);
    fh::IkResult fout{};
    fh::solve_ik(model, rec.fibers, rec.initial, rec.has_previous ? rec.previous : nullptr, &ws,
                 &fout);
    ASSERT_TRUE(dout.solved);
    fh::forward_t<D::K>(dmodel.shape, dout.theta, &pose_double);
    fh::forward(model.shape, fout.theta, &pose_fixed);
    same_iterations += dout.iterations == rec.iterations ? 1 : 0;
    for (int tip : kTips) {
      const D::Vec& a = pose_double.landmarks[tip];
      const double ad[3] = {a.x, a.y, a.z};
      double_vs_reference = std::fmax(
          double_vs_reference, std::hypot(a.x - rec.landmarks[tip][0], a.y - rec.landmarks[tip][1],
                                          a.z - rec.landmarks[tip][2]));
      fixed_vs_double = std::fmax(fixed_vs_double, diff_mm(pose_fixed.landmarks[tip], ad));
    }
  }
  RecordProperty("double_ik_vs_reference_mm", std::to_string(double_vs_reference));
  RecordProperty("fixed_vs_double_ik_mm", std::to_string(fixed_vs_double));
  std::printf("IK over policies, %d frames: double vs reference %.1e mm (same iterations on %d), "
              "fixed vs double %.1e mm\n",
              records, double_vs_reference, same_iterations, fixed_vs_double);
  EXPECT_LE(double_vs_reference, 1e-6);  // the algorithm is the reference's
  EXPECT_LE(fixed_vs_double, 1e-3);      // what fixed point costs
}

}  // namespace
