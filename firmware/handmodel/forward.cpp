#include "handmodel/forward.hpp"

#include "numerics/fixed_math.hpp"

namespace fh {

void FixedKinematics::sincos(int32_t angle, R* s, R* c) {
  const SinCos sc = fh::sincos(Angle{angle});
  *s = sc.sin.raw;
  *c = sc.cos.raw;
}

void forward(const HandShapeQ& shape, const int32_t (&theta)[kParameters], HandPoseQ* out) {
  forward_t<FixedKinematics>(shape, theta, out);
}

}  // namespace fh
