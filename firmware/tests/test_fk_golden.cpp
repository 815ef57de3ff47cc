// Fixed-point forward kinematics against the float reference on the same
// (rounded) shape and poses: golden vectors from tools/goldens/make_goldens.py.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "handmodel/forward.hpp"
#include "tests/float_policies.hpp"
#include "tests/no_heap.hpp"
#include "tests/golden_io.hpp"

namespace {

using fh::test::get;
using fh::test::read_golden;

double diff_mm(const fh::Vec3P& a, const double* b) {
  const double dx = a.x.raw / 65536.0 - b[0], dy = a.y.raw / 65536.0 - b[1],
               dz = a.z.raw / 65536.0 - b[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

TEST(ForwardGolden, LandmarksAndLocatorsAgreeWithTheFloatReference) {
  const std::vector<uint8_t> blob = read_golden("fk.bin");
  ASSERT_GE(blob.size(), 8U);
  ASSERT_EQ(std::memcmp(blob.data(), "FHGK", 4), 0);
  const uint8_t* p = blob.data() + 4;
  ASSERT_EQ(get<uint16_t>(p), 1);
  const int n = get<uint16_t>(p);
  const fh::HandShapeQ shape = fh::test::get_shape(p);
  double worst_landmark = 0.0, worst_locator = 0.0, worst_axis = 0.0, worst_origin = 0.0;
  // The same kinematics source over floating-point policies: double against the
  // reference is the algorithm's error, fixed against double the fixed point's.
  using D = fh::test::FloatKinematics<double>;
  using F = fh::test::FloatKinematics<float>;
  const fh::HandShapeT<D> shape_d = fh::test::to_float<double>(shape);
  const fh::HandShapeT<F> shape_f = fh::test::to_float<float>(shape);
  static fh::HandPoseT<D> pose_d;
  static fh::HandPoseT<F> pose_f;
  double double_vs_reference = 0.0, fixed_vs_double = 0.0, float_vs_reference = 0.0;
  fh::HandPoseQ pose{};
  for (int r = 0; r < n; ++r) {
    int32_t theta[fh::kParameters];
    for (int32_t& v : theta) v = get<int32_t>(p);
    double lm[fh::kLandmarks][3], loc[fh::kLocators][3];
    for (auto& row : lm) {
      for (double& v : row) v = get<double>(p);
    }
    for (auto& row : loc) {
      for (double& v : row) v = get<double>(p);
    }
    double axes[fh::kParameters][3], origins[fh::kParameters][3];
    for (auto& row : axes) {
      for (double& v : row) v = get<double>(p);
    }
    for (auto& row : origins) {
      for (double& v : row) v = get<double>(p);
    }
    const unsigned long before = fh::test::g_allocations;
    fh::forward(shape, theta, &pose);
    ASSERT_EQ(fh::test::g_allocations, before);
    for (int i = 0; i < fh::kLandmarks; ++i) {
      worst_landmark = std::fmax(worst_landmark, diff_mm(pose.landmarks[i], lm[i]));
    }
    double theta_d[fh::kParameters];
    float theta_f[fh::kParameters];
    for (int q = 0; q < fh::kParameters; ++q) {
      theta_d[q] = std::ldexp(theta[q], (q >= 3 && q <= 5) ? -16 : -28);
      theta_f[q] = static_cast<float>(theta_d[q]);
    }
    fh::forward_t<D>(shape_d, theta_d, &pose_d);
    fh::forward_t<F>(shape_f, theta_f, &pose_f);
    for (int i = 0; i < fh::kLandmarks; ++i) {
      const D::Vec& a = pose_d.landmarks[i];
      const F::Vec& b = pose_f.landmarks[i];
      const double ad[3] = {a.x, a.y, a.z};
      // Landmark 1 (palm centre) is off by the palm centre's Q15.16 rounding,
      // which the golden's reference shape does not share.
      const double dvr = std::hypot(a.x - lm[i][0], a.y - lm[i][1], a.z - lm[i][2]);
      if (i == 1) {
        EXPECT_LE(dvr, 1.4e-5);
      } else {
        double_vs_reference = std::fmax(double_vs_reference, dvr);
      }
      fixed_vs_double = std::fmax(fixed_vs_double, diff_mm(pose.landmarks[i], ad));
      const double bd[3] = {static_cast<double>(b.x), static_cast<double>(b.y),
                            static_cast<double>(b.z)};
      float_vs_reference = std::fmax(
          float_vs_reference, std::hypot(bd[0] - lm[i][0], bd[1] - lm[i][1], bd[2] - lm[i][2]));
    }
    for (int i = 0; i < fh::kLocators; ++i) {
      worst_locator = std::fmax(worst_locator, diff_mm(pose.locators[i], loc[i]));
    }
    for (int i = 0; i < fh::kParameters; ++i) {
      worst_origin = std::fmax(worst_origin, diff_mm(pose.joint_origin[i], origins[i]));
      for (int a = 0; a < 3; ++a) {
        worst_axis = std::fmax(worst_axis, std::fabs(pose.joint_axis[i][a].raw / 1073741824.0 -
                                                     axes[i][a]));
      }
    }
  }
  ASSERT_EQ(static_cast<size_t>(p - blob.data()), blob.size());
  RecordProperty("poses", n);
  RecordProperty("landmark_max_diff_mm", std::to_string(worst_landmark * 1e6) + "e-6");
  RecordProperty("locator_max_diff_mm", std::to_string(worst_locator * 1e6) + "e-6");
  RecordProperty("joint_axis_max_diff", std::to_string(worst_axis * 1e9) + "e-9");
  RecordProperty("joint_origin_max_diff_mm", std::to_string(worst_origin * 1e6) + "e-6");
  RecordProperty("double_policy_vs_reference_mm", std::to_string(double_vs_reference));
  RecordProperty("fixed_vs_double_policy_mm", std::to_string(fixed_vs_double));
  RecordProperty("float_policy_vs_reference_mm", std::to_string(float_vs_reference));
  std::printf("FK policies over %d poses: double vs reference %.1e mm, fixed vs double %.1e mm, "
              "float vs reference %.1e mm\n",
              n, double_vs_reference, fixed_vs_double, float_vs_reference);
  // The algorithm is the reference's: what is left is the thumb rest rotation's
  // Q1.30 rounding (1e-9 over a 70 mm lever), which the golden's shape lacks.
  EXPECT_LE(double_vs_reference, 2e-7);
  EXPECT_LE(fixed_vs_double, 1e-3);      // what fixed point costs
  EXPECT_LE(float_vs_reference, 1e-2);
  EXPECT_LE(worst_landmark, 1e-3);
  EXPECT_LE(worst_locator, 1e-3);
  EXPECT_LE(worst_axis, 1e-7);
  EXPECT_LE(worst_origin, 1e-3);
}

}  // namespace
