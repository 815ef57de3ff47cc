// Fixed-point forward kinematics against the float reference on the same
// (rounded) shape and poses: golden vectors from tools/goldens/make_goldens.py.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "handmodel/forward.hpp"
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
  EXPECT_LE(worst_landmark, 1e-3);
  EXPECT_LE(worst_locator, 1e-3);
  EXPECT_LE(worst_axis, 1e-7);
  EXPECT_LE(worst_origin, 1e-3);
}

}  // namespace
