// Forward kinematics of the scaled hand model, written once over a numeric
// policy K (the reference's handmodel.kinematics.forward): root X-Y-Z Euler
// rotation and translation, wrist flexion (y) and deviation (z), per digit a
// flexion (y) and abduction (z) at the base joint and flexions (y) at the
// next two; landmarks, fiber locators, segment frames and every parameter's
// joint axis and origin (for the IK's Jacobians).
//
// K supplies the types and the few operations that differ between fixed and
// floating point:
//   Vec, Len, Rot, Param  stored point, length, rotation entry, theta entry
//   R                     working scalar (rotation entries and positions)
//   one()                 the rotation identity entry
//   sincos(a, &s, &c)     of an angle entry of theta
//   dot(a0,b0,a1,b1,a2,b2) a 3-term product sum in rotation scale (R x R / one)
//   scale(frac, len)      a Rot-scaled fraction of a length
//   r(Len|Rot|Param), len(R), rot(R), vec(x, y, z), get(Vec, axis)
// FixedKinematics (forward.hpp) is the firmware's; tests instantiate a
// floating-point policy beside it.
#pragma once

#include <cstdint>

namespace fh {

constexpr int kParameters = 28;
constexpr int kLandmarks = 21;
constexpr int kLocators = 14;
constexpr int kDigitParameterStart = 6;
constexpr int kWristFlex = 26;
constexpr int kWristDev = 27;

// The hand the glove believes in (scaled model).
template <class K>
struct HandShapeT {
  typename K::Vec base[5];          // each digit's first joint, palm frame
  typename K::Len bone[5][3];       // segment lengths
  typename K::Rot thumb_rest[3][3]; // thumb base frame in the palm frame
  typename K::Vec palm_centre;
  typename K::Vec dorsum;
  typename K::Rot locator_fraction[kLocators];  // along the locator's bone
  typename K::Len locator_height[kLocators];    // dorsal offset
};

template <class K>
struct HandPoseT {
  typename K::Vec landmarks[kLandmarks];
  typename K::Vec locators[kLocators];
  typename K::Rot palm[3][3];
  typename K::Rot segment_rotation[5][3][3][3];
  typename K::Vec segment_origin[5][3];
  typename K::Vec tips[5];
  // Per parameter the world axis and a point on it (translations: unit axes,
  // origin 0): column i of a point Jacobian is axis_i x (p - origin_i).
  typename K::Rot joint_axis[kParameters][3];
  typename K::Vec joint_origin[kParameters];
};

namespace kinematics_detail {

// Locators: (digit, segment) in the model's LOCATORS order.
constexpr int kLocatorDigit[kLocators] = {0, 1, 2, 3, 4, 0, 1, 2, 3, 4, 1, 2, 3, 4};
constexpr int kLocatorSegment[kLocators] = {2, 2, 2, 2, 2, 1, 1, 1, 1, 1, 0, 0, 0, 0};

template <class K>
struct Ops {
  using R = typename K::R;
  using Mat = R[3][3];

  static void identity(Mat& m) {
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) m[i][j] = i == j ? K::one() : R{};
    }
  }

  static void rot_axis(int axis, typename K::Param angle, Mat& r) {
    R s{}, c{};
    K::sincos(angle, &s, &c);
    identity(r);
    if (axis == 0) {  // x
      r[1][1] = c; r[1][2] = -s; r[2][1] = s; r[2][2] = c;
    } else if (axis == 1) {  // y
      r[0][0] = c; r[0][2] = s; r[2][0] = -s; r[2][2] = c;
    } else {  // z
      r[0][0] = c; r[0][1] = -s; r[1][0] = s; r[1][1] = c;
    }
  }

  static void mul(const Mat& a, const Mat& b, Mat& out) {
    Mat t;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) {
        t[i][j] = K::dot(a[i][0], b[0][j], a[i][1], b[1][j], a[i][2], b[2][j]);
      }
    }
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) out[i][j] = t[i][j];
    }
  }

  static void then_rot(Mat& m, int axis, typename K::Param angle) {  // m <- m R_axis(angle)
    Mat r;
    rot_axis(axis, angle, r);
    mul(m, r, m);
  }

  static void add_rotated(const Mat& r, const R (&v)[3], R (&p)[3]) {  // p += R v
    for (int i = 0; i < 3; ++i) p[i] += K::dot(r[i][0], v[0], r[i][1], v[1], r[i][2], v[2]);
  }

  static typename K::Vec to_vec(const R (&p)[3]) { return K::vec(p[0], p[1], p[2]); }

  static void store(const Mat& m, typename K::Rot (&out)[3][3]) {
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) out[i][j] = K::rot(m[i][j]);
    }
  }

  static void set_axis(HandPoseT<K>* out, int param, const Mat& r, int column,
                       const typename K::Vec& origin) {
    for (int a = 0; a < 3; ++a) out->joint_axis[param][a] = K::rot(r[a][column]);
    out->joint_origin[param] = origin;
  }

  static void load_vec(const typename K::Vec& v, R (&out)[3]) {
    for (int a = 0; a < 3; ++a) out[a] = K::get(v, a);
  }
};

}  // namespace kinematics_detail

// theta: K::Param per parameter (angles, and theta[3..5] the root translation).
template <class K>
void forward_t(const HandShapeT<K>& shape, const typename K::Param (&theta)[kParameters],
               HandPoseT<K>* out) {
  using O = kinematics_detail::Ops<K>;
  using R = typename K::R;
  using Mat = typename O::Mat;
  using kinematics_detail::kLocatorDigit;
  using kinematics_detail::kLocatorSegment;
  const R t[3] = {K::r(theta[3]), K::r(theta[4]), K::r(theta[5])};
  const typename K::Vec root = O::to_vec(t);
  Mat palm;
  O::identity(palm);
  O::set_axis(out, 0, palm, 0, root);  // rx about the world x axis
  O::then_rot(palm, 0, theta[0]);
  O::set_axis(out, 1, palm, 1, root);
  O::then_rot(palm, 1, theta[1]);
  O::set_axis(out, 2, palm, 2, root);
  O::then_rot(palm, 2, theta[2]);
  O::set_axis(out, kWristFlex, palm, 1, root);
  O::then_rot(palm, 1, theta[kWristFlex]);
  O::set_axis(out, kWristDev, palm, 2, root);
  O::then_rot(palm, 2, theta[kWristDev]);
  Mat identity;
  O::identity(identity);
  const R zero[3] = {R{}, R{}, R{}};
  for (int a = 0; a < 3; ++a) O::set_axis(out, 3 + a, identity, a, O::to_vec(zero));
  O::store(palm, out->palm);
  R chain[5][4][3];
  for (int d = 0; d < 5; ++d) {
    Mat r;
    if (d == 0) {
      Mat rest;
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) rest[i][j] = K::r(shape.thumb_rest[i][j]);
      }
      O::mul(palm, rest, r);
    } else {
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) r[i][j] = palm[i][j];
      }
    }
    const int first = kDigitParameterStart + 4 * d;
    R o[3] = {t[0], t[1], t[2]};
    R base[3];
    O::load_vec(shape.base[d], base);
    O::add_rotated(palm, base, o);
    for (int a = 0; a < 3; ++a) chain[d][0][a] = o[a];
    O::set_axis(out, first, r, 1, O::to_vec(o));
    O::then_rot(r, 1, theta[first]);  // flexion
    O::set_axis(out, first + 1, r, 2, O::to_vec(o));
    O::then_rot(r, 2, theta[first + 1]);  // abduction
    for (int k = 0; k < 3; ++k) {
      if (k > 0) {
        O::set_axis(out, first + 1 + k, r, 1, O::to_vec(o));
        O::then_rot(r, 1, theta[first + 1 + k]);
      }
      O::store(r, out->segment_rotation[d][k]);
      out->segment_origin[d][k] = O::to_vec(o);
      const R along[3] = {K::r(shape.bone[d][k]), R{}, R{}};
      O::add_rotated(r, along, o);
      for (int a = 0; a < 3; ++a) chain[d][k + 1][a] = o[a];
    }
    out->tips[d] = O::to_vec(o);
  }
  out->landmarks[0] = O::to_vec(t);
  R pc[3] = {t[0], t[1], t[2]};
  R centre[3];
  O::load_vec(shape.palm_centre, centre);
  O::add_rotated(palm, centre, pc);
  out->landmarks[1] = O::to_vec(pc);
  for (int k = 0; k < 3; ++k) out->landmarks[2 + k] = O::to_vec(chain[0][k + 1]);  // thumb
  for (int d = 1; d < 5; ++d) {
    for (int k = 0; k < 4; ++k) out->landmarks[5 + 4 * (d - 1) + k] = O::to_vec(chain[d][k]);
  }
  for (int l = 0; l < kLocators; ++l) {
    const int d = kLocatorDigit[l];
    const int s = kLocatorSegment[l];
    R p[3];
    O::load_vec(out->segment_origin[d][s], p);
    Mat r;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) r[i][j] = K::r(out->segment_rotation[d][s][i][j]);
    }
    const R local[3] = {K::scale(K::r(shape.locator_fraction[l]), K::r(shape.bone[d][s])), R{},
                        K::r(shape.locator_height[l])};
    O::add_rotated(r, local, p);
    out->locators[l] = O::to_vec(p);
  }
}

}  // namespace fh
