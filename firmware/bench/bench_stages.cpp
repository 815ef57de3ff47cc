// Time of each firmware stage on the golden inputs: shape and registration (x3,
// full range and a tracking window) per fiber, the IK per frame (ik.bin's
// frames, each from its recorded start). Prints one JSON object;
// tools/bench/bench.py times the reference beside it.
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "common/build_info.hpp"
#include "ik/ik.hpp"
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
  if (argc > 1 && std::strcmp(argv[1], "--version") == 0) {
    std::printf("fh_bench %s (%s)\n", fh::kFirmwareVersion, fh::kBuildId);
    return 0;
  }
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
  // IK: every ik.bin frame from its recorded start (and previous-frame term).
  const std::vector<uint8_t> ik_blob = fh::test::read_file(dir + "/ik.bin");
  const fh::test::IkGoldenFile ik_file = fh::test::parse_ik_golden(ik_blob);
  if (ik_file.records == 0) {
    std::fprintf(stderr, "bench: ik.bin missing or not version 1 in %s\n", dir.c_str());
    return 2;
  }
  p = ik_file.first;
  const int n_ik = ik_file.records;
  const fh::test::IkHeader& ik_head = ik_file.header;
  auto model = std::make_unique<fh::IkModel>();
  fh::make_ik_model(ik_head.shape, ik_head.placement, model.get());
  struct Storage {
    fh::Vec3P points[5][fh::kIkMaxFiberPoints];
  };
  std::vector<std::unique_ptr<Storage>> storage;
  std::vector<fh::test::IkRecord> ik_records;
  for (int r = 0; r < n_ik; ++r) {
    storage.push_back(std::make_unique<Storage>());
    ik_records.push_back(fh::test::get_ik_record(p, ik_head.n_points, storage.back()->points));
  }
  auto iws = std::make_unique<fh::IkWorkspace>();
  fh::IkResult ik_out{};
  int ik_iterations = 0;
  const auto t4 = clock::now();
  for (int k = 0; k < repeats; ++k) {
    for (const fh::test::IkRecord& rec : ik_records) {
      fh::solve_ik(*model, rec.fibers, rec.initial, rec.has_previous ? rec.previous : nullptr,
                   iws.get(), &ik_out);
      sink += ik_out.theta[10];
      ik_iterations += ik_out.iterations;
    }
  }
  const auto t5 = clock::now();
  const double shape_us = std::chrono::duration<double, std::micro>(t1 - t0).count() /
                          (repeats * static_cast<double>(shapes.size()));
  const double reg_us = std::chrono::duration<double, std::micro>(t2 - t1).count() /
                        (repeats * static_cast<double>(fibers.size()));
  const double win_us = std::chrono::duration<double, std::micro>(t3 - t2).count() /
                        (repeats * static_cast<double>(fibers.size()));
  const double ik_us = std::chrono::duration<double, std::micro>(t5 - t4).count() /
                       (repeats * static_cast<double>(ik_records.size()));
  std::printf("{\"shape_us_per_fiber\": %.3f, \"registration_us_per_fiber\": %.3f, "
              "\"registration_windowed_us_per_fiber\": %.3f, \"ik_us_per_frame\": %.3f, "
              "\"ik_iterations_mean\": %.2f, "
              "\"fibers_shape\": %zu, \"fibers_registration\": %zu, \"ik_frames\": %zu, "
              "\"repeats\": %d, \"checksum\": %lld}\n",
              shape_us, reg_us, win_us, ik_us,
              ik_iterations / (repeats * static_cast<double>(ik_records.size())), shapes.size(),
              fibers.size(), ik_records.size(), repeats, static_cast<long long>(sink));
  return 0;
}
