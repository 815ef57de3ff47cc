// Per-frame time of the firmware stages implemented so far (shape for five
// fibers, registration for five fibers, x3, full range) on the golden inputs.
// Prints one JSON object; tools/bench/bench.py times the reference beside it.
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "registration/register.hpp"
#include "shape/reconstruct.hpp"
#include "tests/golden_io.hpp"

namespace {

using fh::test::get;

struct ShapeInput {
  int32_t wl[fh::gen::kCores][fh::gen::kGratings];
  bool valid[fh::gen::kCores][fh::gen::kGratings];
};

struct FiberInput {
  int digit;
  int ref_start;
  std::vector<fh::Vec3P> points;
};

}  // namespace

int main(int argc, char** argv) {
  const std::string dir = argc > 1 ? argv[1] : "firmware/tests/golden";
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 20;
  const std::vector<uint8_t> shape_blob = fh::test::read_file(dir + "/shape.bin");
  const std::vector<uint8_t> reg_blob = fh::test::read_file(dir + "/registration.bin");
  if (shape_blob.size() < 8 || reg_blob.size() < 8) {
    std::fprintf(stderr, "bench: golden files missing in %s\n", dir.c_str());
    return 2;
  }
  std::vector<ShapeInput> shapes;
  const uint8_t* p = shape_blob.data() + 6;
  const int n_shape = get<uint16_t>(p);
  for (int r = 0; r < n_shape; ++r) {
    ShapeInput in{};
    (void)get<uint8_t>(p);
    for (auto& core : in.wl) {
      for (int32_t& v : core) v = get<int32_t>(p);
    }
    for (auto& core : in.valid) {
      for (bool& v : core) v = get<uint8_t>(p) != 0;
    }
    p += 3 * fh::gen::kGratings * 8 + fh::gen::kGratings;
    shapes.push_back(in);
  }
  std::vector<FiberInput> fibers;
  p = reg_blob.data() + 6;
  const int n_reg = get<uint16_t>(p);
  for (int r = 0; r < n_reg; ++r) {
    FiberInput in;
    in.digit = get<uint8_t>(p);
    (void)get<uint8_t>(p);
    const int n = get<uint16_t>(p);
    in.ref_start = get<int32_t>(p);
    p += 13 * 8;
    in.points.resize(static_cast<size_t>(n));
    for (auto& q : in.points) {
      q.x.raw = get<int32_t>(p);
      q.y.raw = get<int32_t>(p);
      q.z.raw = get<int32_t>(p);
    }
    fibers.push_back(std::move(in));
  }
  const char* names[] = {"thumb", "index", "middle", "ring", "pinky"};
  std::vector<uint8_t> table_bytes[5];
  fh::TunnelTableView tables[5];
  for (int d = 0; d < 5; ++d) {
    table_bytes[d] = fh::test::read_file(dir + "/tables/" + names[d] + ".fhtt");
    if (fh::parse_tunnel_table(table_bytes[d].data(), table_bytes[d].size(), &tables[d]) !=
        fh::TableStatus::kOk) {
      std::fprintf(stderr, "bench: bad table %s\n", names[d]);
      return 2;
    }
  }
  auto sws = std::make_unique<fh::ShapeWorkspace>();
  auto rws = std::make_unique<fh::RegisterWorkspace>();
  std::vector<fh::Vec3P> out(fh::gen::kShapePoints);
  int64_t sink = 0;
  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  for (int k = 0; k < repeats; ++k) {
    for (const ShapeInput& in : shapes) {
      sink += static_cast<int>(fh::reconstruct_shape(in.wl, in.valid, out.data(), sws.get()));
      sink += out[250].x.raw;
    }
  }
  const auto t1 = clock::now();
  for (int k = 0; k < repeats; ++k) {
    for (const FiberInput& in : fibers) {
      const fh::Registration r = fh::register_fiber(in.points.data(),
                                                    static_cast<int>(in.points.size()),
                                                    tables[in.digit], -1, -1, rws.get());
      sink += r.start_index;
    }
  }
  const auto t2 = clock::now();
  // Tracking: the window of +-24 upsampled samples around the previous answer.
  for (int k = 0; k < repeats; ++k) {
    for (const FiberInput& in : fibers) {
      const fh::Registration r = fh::register_fiber(
          in.points.data(), static_cast<int>(in.points.size()), tables[in.digit],
          in.ref_start - 24, in.ref_start + 24, rws.get());
      sink += r.start_index;
    }
  }
  const auto t3 = clock::now();
  const double shape_us = std::chrono::duration<double, std::micro>(t1 - t0).count() /
                          (repeats * static_cast<double>(shapes.size()));
  const double reg_us = std::chrono::duration<double, std::micro>(t2 - t1).count() /
                        (repeats * static_cast<double>(fibers.size()));
  const double win_us = std::chrono::duration<double, std::micro>(t3 - t2).count() /
                        (repeats * static_cast<double>(fibers.size()));
  std::printf("{\"shape_us_per_fiber\": %.3f, \"registration_us_per_fiber\": %.3f, "
              "\"registration_windowed_us_per_fiber\": %.3f, "
              "\"fibers_shape\": %zu, \"fibers_registration\": %zu, \"repeats\": %d, "
              "\"checksum\": %lld}\n",
              shape_us, reg_us, win_us, shapes.size(), fibers.size(), repeats,
              static_cast<long long>(sink));
  return 0;
}
