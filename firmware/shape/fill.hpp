// Missing-grating fill (the reference's reconstruct policy): the not-a-knot
// cubic spline through the valid gratings, evaluated at the missing ones.
//
// Knots are whole millimetres (gen::kGratingMm), so the spline is solved in
// integers: the not-a-knot rows are folded into the first and last interior
// rows, the remaining tridiagonal system is swept once (Q1.30 multipliers,
// denominators with 16 fraction bits, second derivatives with 8), and each missing value is
// one exact combination of its two neighbouring knots, rounded once.
#pragma once

#include <cstdint>

#include "generated/fiber_constants.hpp"

namespace fh {

// values: per grating (Q1.30), overwritten where missing. Needs at least 4
// valid gratings (the reconstruct policy guarantees 18); returns false if not.
bool fill_missing(const bool (&missing)[gen::kGratings], int32_t (&values)[gen::kGratings]);

}  // namespace fh
