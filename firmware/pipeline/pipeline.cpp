#include "pipeline/pipeline.hpp"

#include <new>

namespace fh {

const char* to_string(DigitStatus s) {
  switch (s) {
    case DigitStatus::kOk: return "ok";
    case DigitStatus::kFiberMissing: return "fiber missing";
    case DigitStatus::kShapeFailed: return "shape failed";
    case DigitStatus::kRegistrationFailed: return "registration failed";
    case DigitStatus::kNotConverged: return "not converged";
  }
  return "unknown";
}

Pipeline::Pipeline(const TunnelTableView (&tables)[kDigits], const IkModel& model)
    : trackers_{FiberTracker(tables[0]), FiberTracker(tables[1]), FiberTracker(tables[2]),
                FiberTracker(tables[3]), FiberTracker(tables[4])},
      model_(model),
      shape_ws_(),
      scratch_(),
      fibers_(),
      previous_() {}

void Pipeline::reset() {
  for (FiberTracker& t : trackers_) t.reset();
  has_previous_ = false;
}

namespace {

bool any_valid(const bool (&valid)[gen::kCores][gen::kGratings]) {
  for (const auto& core : valid) {
    for (bool v : core) {
      if (v) return true;
    }
  }
  return false;
}

}  // namespace

void Pipeline::process(const WavelengthFrame& in, PoseFrame* out) {
  ++counters_.frames;
  out->t_ns = in.t_ns;
  IkFibers fibers;
  fibers.n = gen::kShapePoints;
  RegisterWorkspace* reg_ws = new (&scratch_.reg) RegisterWorkspace;
  for (int d = 0; d < kDigits; ++d) {
    registered_[d] = false;
    out->start_index[d] = -1;
    out->detail[d] = 0;
    out->digit_rms[d] = Pos{};
    if ((in.present & (1U << d)) == 0U || !any_valid(in.valid[d])) {  // not in the frame
      out->status[d] = DigitStatus::kFiberMissing;
      ++counters_.digits_missing;
      trackers_[d].reset();
      continue;
    }
    const ShapeStatus shape =
        reconstruct_shape(in.wavelengths[d], in.valid[d], fibers_[d], &shape_ws_, kCurvatureFracBits);
    bool all_missing = true;  // e.g. an all-zero or disconnected fiber
    for (bool m : shape_ws_.gratings.missing) all_missing = all_missing && m;
    if (shape != ShapeStatus::kOk && all_missing) {
      out->status[d] = DigitStatus::kFiberMissing;
      out->detail[d] = static_cast<uint8_t>(shape);
      ++counters_.digits_missing;
      trackers_[d].reset();
      continue;
    }
    if (shape != ShapeStatus::kOk) {
      out->status[d] = DigitStatus::kShapeFailed;
      out->detail[d] = static_cast<uint8_t>(shape);
      ++counters_.shape_failures;
      trackers_[d].reset();
      continue;
    }
    const Registration reg =
        trackers_[d].update(fibers_[d], gen::kShapePoints, in.t_ns, reg_ws, kCurvatureFracBits);
    if (reg.status != RegisterStatus::kOk) {
      out->status[d] = DigitStatus::kRegistrationFailed;
      out->detail[d] = static_cast<uint8_t>(reg.status);
      ++counters_.registration_failures;
      continue;
    }
    // In place: Q8.23 fiber-local points to Q15.16, then to the hub frame.
    for (int i = 0; i < gen::kShapePoints; ++i) {
      for (int a = 0; a < 3; ++a) {
        set_component(&fibers_[d][i], a,
                      saturate32(shift_round(component(fibers_[d][i], a), kCurvatureFracBits - 16)));
      }
    }
    apply_transform(reg.transform, fibers_[d], gen::kShapePoints, fibers_[d]);
    fibers.points[d] = fibers_[d];
    registered_[d] = true;
    out->start_index[d] = static_cast<int16_t>(reg.start_index);
    out->status[d] = DigitStatus::kOk;
  }

  const int32_t(&start)[kParameters] = has_previous_ ? previous_ : model_.cold_start;
  const int64_t gap = in.t_ns - previous_t_ns_;
  if (has_previous_ && gap < 0) ++counters_.time_backwards;
  const bool tie = has_previous_ && gap >= 0 && gap <= kPreviousMaxGapNs;
  IkResult result;
  IkWorkspace* ik_ws = new (&scratch_.ik) IkWorkspace;
  solve_ik(model_, fibers, start, tie ? previous_ : nullptr, ik_ws, &result);
  for (int p = 0; p < kParameters; ++p) out->theta[p] = result.theta[p];
  out->solved = result.solved;
  out->iterations = static_cast<uint8_t>(result.iterations);
  out->converged = result.converged;
  if (result.solved) {
    ++counters_.solved;
    if (!result.converged) ++counters_.not_converged;
    for (int d = 0; d < kDigits; ++d) {
      if (fibers.points[d] == nullptr) continue;
      out->digit_rms[d] = result.digit_rms[d];
      if (!result.converged) out->status[d] = DigitStatus::kNotConverged;
    }
    for (int p = 0; p < kParameters; ++p) previous_[p] = result.theta[p];
    has_previous_ = true;
    previous_t_ns_ = in.t_ns;
    for (int l = 0; l < kLandmarks; ++l) out->landmarks[l] = ik_ws->pose.landmarks[l];
  } else {
    forward(model_.shape, out->theta, &ik_ws->pose);
    for (int l = 0; l < kLandmarks; ++l) out->landmarks[l] = ik_ws->pose.landmarks[l];
  }
}

}  // namespace fh
