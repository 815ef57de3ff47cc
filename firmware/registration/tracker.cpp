#include "registration/tracker.hpp"

namespace fh {

Registration FiberTracker::update(const Vec3P* points, int n, int64_t t_ns,
                                  RegisterWorkspace* ws, int frac_bits) {
  ++counters_.frames;
  if (has_previous_) {
    if (t_ns < previous_t_ns_) {
      ++counters_.resets_time_backwards;
      reset();
    } else if (t_ns - previous_t_ns_ > kResetGapNs) {
      ++counters_.resets_gap;
      reset();
    }
  }
  int lo = -1;
  int hi = -1;
  if (has_previous_) {
    lo = previous_index_ - half_width_ > table_.search_lo ? previous_index_ - half_width_
                                                          : table_.search_lo;
    hi = previous_index_ + half_width_ < table_.search_hi ? previous_index_ + half_width_
                                                          : table_.search_hi;
    ++counters_.windowed_searches;
  } else {
    ++counters_.full_searches;
  }
  const Registration r = register_fiber(points, n, table_, lo, hi, ws, frac_bits);
  if (r.status == RegisterStatus::kOk) {
    has_previous_ = true;
    previous_index_ = r.start_index;
    previous_t_ns_ = t_ns;
  } else {
    ++counters_.failures;
    reset();
  }
  return r;
}

}  // namespace fh
