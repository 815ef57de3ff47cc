#include "shape/grating_curvature.hpp"

#include "numerics/fixed.hpp"

namespace fh {

void grating_curvature(const int32_t (&wavelengths)[gen::kCores][gen::kGratings],
                       const bool (&valid)[gen::kCores][gen::kGratings], GratingCurvature* out) {
  constexpr int kShift = gen::kWavelengthFracBits + gen::kSolveFracBits - 30;
  for (int k = 0; k < gen::kGratings; ++k) {
    int64_t shift[gen::kCores];
    bool missing = false;
    for (int c = 0; c < gen::kCores; ++c) {
      shift[c] = int64_t{wavelengths[c][k]} - gen::kNominal[k];
      if (!valid[c][k] || shift[c] > kMaxShiftQ8 || shift[c] < -kMaxShiftQ8) missing = true;
    }
    out->missing[k] = missing;
    int32_t* rows[3] = {out->common, out->k1, out->k2};
    for (int r = 0; r < 3; ++r) {
      if (missing) {
        rows[r][k] = 0;
        continue;
      }
      int64_t sum = 0;  // |shift| < 2^24, |solve| < 2^31: each product < 2^55
      for (int c = 0; c < gen::kCores; ++c) sum += int64_t{gen::kSolve[k][r][c]} * shift[c];
      rows[r][k] = saturate32(shift_round(sum, kShift));
    }
  }
}

}  // namespace fh
