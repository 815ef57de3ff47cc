// Forward kinematics of the scaled hand model in fixed point (the reference's
// handmodel.kinematics.forward): root X-Y-Z Euler rotation and translation,
// wrist flexion (y) and deviation (z), per digit a flexion (y) and abduction
// (z) at the base joint and flexions (y) at the next two; landmarks and the
// fiber locators. Rotations Q1.30 (from fh::sincos), positions Q15.16.
#pragma once

#include <cstdint>

#include "numerics/fixed.hpp"
#include "numerics/kabsch.hpp"

namespace fh {

constexpr int kParameters = 28;
constexpr int kLandmarks = 21;
constexpr int kLocators = 14;
constexpr int kDigitParameterStart = 6;
constexpr int kWristFlex = 26;
constexpr int kWristDev = 27;

// The hand the glove believes in (scaled model): Q15.16 mm, Q1.30.
struct HandShapeQ {
  Vec3P base[5];             // each digit's first joint, palm frame
  Pos bone[5][3];            // segment lengths
  Unit thumb_rest[3][3];     // thumb base frame in the palm frame
  Vec3P palm_centre;
  Vec3P dorsum;
  Unit locator_fraction[kLocators];  // along the locator's bone
  Pos locator_height[kLocators];     // dorsal offset
};

// theta: angles Q3.28 rad, except theta[3..5] = root translation (Q15.16 mm raw).
struct HandPoseQ {
  Vec3P landmarks[kLandmarks];
  Vec3P locators[kLocators];
  Unit palm[3][3];
  Unit segment_rotation[5][3][3][3];
  Vec3P segment_origin[5][3];
  Vec3P tips[5];
  // Per parameter the world axis and a point on it (translations: unit axes,
  // origin 0): column i of a point Jacobian is axis_i x (p - origin_i).
  Unit joint_axis[kParameters][3];
  Vec3P joint_origin[kParameters];
};

void forward(const HandShapeQ& shape, const int32_t (&theta)[kParameters], HandPoseQ* out);

}  // namespace fh
