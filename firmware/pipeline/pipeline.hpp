// One glove frame in, one hand pose out: the reference's session stages
// (host/fiberhand/reference/session.py) per frame, free of I/O.
//
// Per digit: shape from the wavelengths, registration by the digit's tracker
// (window, reset after a 0.5 s gap, time going backwards or a failure); then
// the IK over the registered fibers, warm-started from the previous solution
// and tied to it when it is at most 0.1 s old. Every frame ends in bounded
// work with a pose (the previous one, or the cold start, when no fiber
// registered) and a status per digit.
#pragma once

#include <cstdint>

#include "generated/fiber_constants.hpp"
#include "ik/ik.hpp"
#include "registration/tracker.hpp"
#include "shape/reconstruct.hpp"

namespace fh {

constexpr int64_t kPreviousMaxGapNs = 100'000'000;  // reference PREVIOUS_MAX_GAP_S

enum class DigitStatus : uint8_t {
  kOk,
  kFiberMissing,        // not in the frame, or no grating valid and plausible
  kShapeFailed,         // reconstruction refused the gratings (ShapeStatus)
  kRegistrationFailed,  // no placement in the tunnel (RegisterStatus)
  kNotConverged,        // registered, but the IK met its iteration bound
};

const char* to_string(DigitStatus s);

struct WavelengthFrame {
  int64_t t_ns = 0;
  uint8_t present = 0;  // bit d: digit d is in the frame
  int32_t wavelengths[kDigits][gen::kCores][gen::kGratings] = {};  // pm x 2^8
  bool valid[kDigits][gen::kCores][gen::kGratings] = {};
};

struct PoseFrame {
  int64_t t_ns = 0;
  bool solved = false;  // the IK ran (at least one digit registered)
  int32_t theta[kParameters] = {};
  Vec3P landmarks[kLandmarks] = {};  // hub frame
  DigitStatus status[kDigits] = {};
  uint8_t detail[kDigits] = {};  // ShapeStatus or RegisterStatus behind a failure
  int16_t start_index[kDigits] = {};  // upsampled registration start, -1 if none
  Pos digit_rms[kDigits] = {};
  uint8_t iterations = 0;
  bool converged = false;
};

struct PipelineCounters {
  uint32_t frames = 0;
  uint32_t solved = 0;
  uint32_t not_converged = 0;
  uint32_t digits_missing = 0;
  uint32_t shape_failures = 0;
  uint32_t registration_failures = 0;
  uint32_t time_backwards = 0;
};

class Pipeline {
 public:
  // tables: one per digit (index = digit); they and model must outlive the pipeline.
  Pipeline(const TunnelTableView (&tables)[kDigits], const IkModel& model);

  void process(const WavelengthFrame& in, PoseFrame* out);
  // Forget the previous frame (trackers and IK): the next frame starts cold.
  void reset();
  const PipelineCounters& counters() const { return counters_; }
  const FiberTracker& tracker(int digit) const { return trackers_[digit]; }
  // The last frame's registered fiber of a digit (hub frame), or nullptr.
  const Vec3P* fiber(int digit) const { return registered_[digit] ? fibers_[digit] : nullptr; }

 private:
  FiberTracker trackers_[kDigits];
  const IkModel& model_;
  ShapeWorkspace shape_ws_;
  // Registration runs for every digit before the IK, so their workspaces
  // share one block (45 KB instead of 60 KB); process() begins each one's
  // lifetime with a placement new as its stage starts.
  union Scratch {
    Scratch() : reg() {}
    RegisterWorkspace reg;
    IkWorkspace ik;
  } scratch_;
  // Per digit: the shape's fiber-local Q8.23 points (registration's input),
  // then, once registered, the same fiber in the hub frame in Q15.16.
  Vec3P fibers_[kDigits][gen::kShapePoints];
  bool registered_[kDigits] = {};
  int32_t previous_[kParameters];
  bool has_previous_ = false;
  int64_t previous_t_ns_ = 0;
  PipelineCounters counters_;
};

}  // namespace fh
