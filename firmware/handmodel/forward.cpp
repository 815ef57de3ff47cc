#include "handmodel/forward.hpp"

#include "numerics/fixed_math.hpp"

namespace fh {
namespace {

using Mat = int64_t[3][3];  // Q1.30 entries

void rot_axis(int axis, int32_t angle_raw, Mat& r) {
  const SinCos sc = sincos(Angle{angle_raw});
  const int64_t c = sc.cos.raw;
  const int64_t s = sc.sin.raw;
  const int64_t one = int64_t{1} << 30;
  for (auto& row : r) {
    for (int64_t& e : row) e = 0;
  }
  if (axis == 0) {  // x
    r[0][0] = one; r[1][1] = c; r[1][2] = -s; r[2][1] = s; r[2][2] = c;
  } else if (axis == 1) {  // y
    r[0][0] = c; r[0][2] = s; r[1][1] = one; r[2][0] = -s; r[2][2] = c;
  } else {  // z
    r[0][0] = c; r[0][1] = -s; r[1][0] = s; r[1][1] = c; r[2][2] = one;
  }
}

void mul(const Mat& a, const Mat& b, Mat& out) {
  Mat t;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      int64_t s = 0;
      for (int k = 0; k < 3; ++k) s += a[i][k] * b[k][j];
      t[i][j] = shift_round(s, 30);
    }
  }
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out[i][j] = t[i][j];
  }
}

void then_rot(Mat& m, int axis, int32_t angle_raw) {  // m <- m R_axis(angle)
  Mat r;
  rot_axis(axis, angle_raw, r);
  mul(m, r, m);
}

// p + R v (v in Q15.16 raw, R Q1.30): int64 raw mm * 2^16.
void add_rotated(const Mat& r, const int64_t v[3], int64_t p[3]) {
  for (int i = 0; i < 3; ++i) {
    p[i] += shift_round(r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2], 30);
  }
}

Vec3P to_vec(const int64_t p[3]) {
  return {Pos{saturate32(p[0])}, Pos{saturate32(p[1])}, Pos{saturate32(p[2])}};
}

void store(const Mat& m, Unit (&out)[3][3]) {
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out[i][j] = Unit{saturate32(m[i][j])};
  }
}

// Locators: (digit, segment) in the model's LOCATORS order.
constexpr int kLocatorDigit[kLocators] = {0, 1, 2, 3, 4, 0, 1, 2, 3, 4, 1, 2, 3, 4};
constexpr int kLocatorSegment[kLocators] = {2, 2, 2, 2, 2, 1, 1, 1, 1, 1, 0, 0, 0, 0};

}  // namespace

void set_axis(HandPoseQ* out, int param, const Mat& r, int column, const Vec3P& origin) {
  for (int a = 0; a < 3; ++a) out->joint_axis[param][a] = Unit{saturate32(r[a][column])};
  out->joint_origin[param] = origin;
}

void forward(const HandShapeQ& shape, const int32_t (&theta)[kParameters], HandPoseQ* out) {
  const int64_t t[3] = {theta[3], theta[4], theta[5]};
  const Vec3P root = to_vec(t);
  const int64_t one = int64_t{1} << 30;
  Mat palm = {{one, 0, 0}, {0, one, 0}, {0, 0, one}};
  set_axis(out, 0, palm, 0, root);  // rx about the world x axis
  then_rot(palm, 0, theta[0]);
  set_axis(out, 1, palm, 1, root);
  then_rot(palm, 1, theta[1]);
  set_axis(out, 2, palm, 2, root);
  then_rot(palm, 2, theta[2]);
  set_axis(out, kWristFlex, palm, 1, root);
  then_rot(palm, 1, theta[kWristFlex]);
  set_axis(out, kWristDev, palm, 2, root);
  then_rot(palm, 2, theta[kWristDev]);
  const Mat identity = {{one, 0, 0}, {0, one, 0}, {0, 0, one}};
  for (int a = 0; a < 3; ++a) set_axis(out, 3 + a, identity, a, Vec3P{});
  store(palm, out->palm);
  int64_t chain[5][4][3];
  for (int d = 0; d < 5; ++d) {
    Mat r;
    if (d == 0) {
      Mat rest;
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) rest[i][j] = shape.thumb_rest[i][j].raw;
      }
      mul(palm, rest, r);
    } else {
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) r[i][j] = palm[i][j];
      }
    }
    const int32_t* q = &theta[kDigitParameterStart + 4 * d];
    int64_t o[3] = {t[0], t[1], t[2]};
    const int64_t base[3] = {shape.base[d].x.raw, shape.base[d].y.raw, shape.base[d].z.raw};
    add_rotated(palm, base, o);
    for (int a = 0; a < 3; ++a) chain[d][0][a] = o[a];
    const int first = kDigitParameterStart + 4 * d;
    set_axis(out, first, r, 1, to_vec(o));
    then_rot(r, 1, q[0]);  // flexion
    set_axis(out, first + 1, r, 2, to_vec(o));
    then_rot(r, 2, q[1]);  // abduction
    for (int k = 0; k < 3; ++k) {
      if (k > 0) {
        set_axis(out, first + 1 + k, r, 1, to_vec(o));
        then_rot(r, 1, q[k + 1]);
      }
      store(r, out->segment_rotation[d][k]);
      out->segment_origin[d][k] = to_vec(o);
      const int64_t along[3] = {shape.bone[d][k].raw, 0, 0};
      add_rotated(r, along, o);
      for (int a = 0; a < 3; ++a) chain[d][k + 1][a] = o[a];
    }
    out->tips[d] = to_vec(o);
  }
  out->landmarks[0] = to_vec(t);
  int64_t pc[3] = {t[0], t[1], t[2]};
  const int64_t centre[3] = {shape.palm_centre.x.raw, shape.palm_centre.y.raw,
                             shape.palm_centre.z.raw};
  add_rotated(palm, centre, pc);
  out->landmarks[1] = to_vec(pc);
  for (int k = 0; k < 3; ++k) out->landmarks[2 + k] = to_vec(chain[0][k + 1]);  // thumb
  for (int d = 1; d < 5; ++d) {
    for (int k = 0; k < 4; ++k) out->landmarks[5 + 4 * (d - 1) + k] = to_vec(chain[d][k]);
  }
  for (int l = 0; l < kLocators; ++l) {
    const int d = kLocatorDigit[l];
    const int s = kLocatorSegment[l];
    const Vec3P& org = out->segment_origin[d][s];
    int64_t p[3] = {org.x.raw, org.y.raw, org.z.raw};
    Mat r;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) r[i][j] = out->segment_rotation[d][s][i][j].raw;
    }
    const int64_t local[3] = {
        shift_round(int64_t{shape.locator_fraction[l].raw} * shape.bone[d][s].raw, 30), 0,
        shape.locator_height[l].raw};
    add_rotated(r, local, p);
    out->locators[l] = to_vec(p);
  }
}

}  // namespace fh
