// Per-digit temporal tracking of the registration (the reference's
// registration.tracker.FiberRegistrar): after a good frame the next one
// searches a window around the previous start index, unless more than
// kResetGapNs passed, time went backwards, or the previous frame failed.
#pragma once

#include <cstdint>

#include "registration/register.hpp"

namespace fh {

constexpr int64_t kResetGapNs = 500'000'000;  // paper: reset after a gap > 0.5 s
constexpr int kMaxSlideMmPerFrame = 8;          // window half width ceil(8 mm x m)

struct TrackerCounters {
  uint32_t frames = 0;
  uint32_t full_searches = 0;
  uint32_t windowed_searches = 0;
  uint32_t failures = 0;
  uint32_t resets_gap = 0;
  uint32_t resets_time_backwards = 0;
};

class FiberTracker {
 public:
  explicit FiberTracker(const TunnelTableView& table)
      : table_(table), half_width_(kMaxSlideMmPerFrame * table.multiplier) {}

  // Register the frame taken at t_ns (any epoch). ws: caller-owned scratch;
  // frac_bits: the points' format (register_fiber).
  [[nodiscard]] Registration update(const Vec3P* points, int n, int64_t t_ns,
                                    RegisterWorkspace* ws, int frac_bits = 16);
  void reset() { has_previous_ = false; }
  const TrackerCounters& counters() const { return counters_; }
  int half_width() const { return half_width_; }

 private:
  TunnelTableView table_;
  int half_width_;
  bool has_previous_ = false;
  int previous_index_ = 0;
  int64_t previous_t_ns_ = 0;
  TrackerCounters counters_;
};

}  // namespace fh
