// Reading the golden files (tools/goldens/make_goldens.py, fiberhand tables):
// whole files as bytes, and little-endian fields in order.
#pragma once

#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "handmodel/forward.hpp"
#include "ik/ik.hpp"
#include "tests/le_fields.hpp"

namespace fh::test {

inline std::vector<uint8_t> read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

#ifdef FH_GOLDEN_DIR
// A file under firmware/tests/golden, e.g. "shape.bin" or "tables/ring.fhtt".
inline std::vector<uint8_t> read_golden(const std::string& name) {
  return read_file(std::string(FH_GOLDEN_DIR) + "/" + name);
}
#endif

// The hand shape block of fk.bin / ik.bin (HandShapeQ field order).
inline HandShapeQ get_shape(const uint8_t*& p) {
  HandShapeQ shape{};
  const auto vec = [&p] { return Vec3P{Pos{get<int32_t>(p)}, Pos{get<int32_t>(p)}, Pos{get<int32_t>(p)}}; };
  for (auto& b : shape.base) b = vec();
  for (auto& d : shape.bone) {
    for (Pos& b : d) b.raw = get<int32_t>(p);
  }
  for (auto& row : shape.thumb_rest) {
    for (Unit& e : row) e.raw = get<int32_t>(p);
  }
  shape.palm_centre = vec();
  shape.dorsum = vec();
  for (Unit& e : shape.locator_fraction) e.raw = get<int32_t>(p);
  for (Pos& e : shape.locator_height) e.raw = get<int32_t>(p);
  return shape;
}

// ik.bin's fixed part after magic, version and count: the hand, the
// placement, the fiber length and the reference's cold-start theta.
struct IkHeader {
  HandShapeQ shape;
  HubPlacementQ placement;
  int n_points;
  double cold[kParameters];
};

struct IkGoldenFile {
  int records = 0;       // 0 when the file is not ik.bin version 1
  IkHeader header;
  const uint8_t* first;  // the first record
};

// ik.bin (tools/goldens/make_goldens.py ik_records) read up to its records.
inline IkHeader get_ik_header(const uint8_t*& p);
inline IkGoldenFile parse_ik_golden(const std::vector<uint8_t>& blob) {
  IkGoldenFile f{};
  if (blob.size() < 8 || std::memcmp(blob.data(), "FHGI", 4) != 0) return f;
  const uint8_t* p = blob.data() + 4;
  if (get<uint16_t>(p) != 1) return f;
  f.records = get<uint16_t>(p);
  f.header = get_ik_header(p);
  f.first = p;
  return f;
}

inline IkHeader get_ik_header(const uint8_t*& p) {
  IkHeader h{};
  h.shape = get_shape(p);
  for (auto& row : h.placement.r) {
    for (Unit& e : row) e.raw = get<int32_t>(p);
  }
  for (Pos& e : h.placement.t) e.raw = get<int32_t>(p);
  h.n_points = get<uint16_t>(p);
  for (double& v : h.cold) v = get<double>(p);
  return h;
}

struct IkRecord {
  uint8_t mask;
  bool has_previous;
  int32_t initial[kParameters];
  int32_t previous[kParameters];
  IkFibers fibers;
  double theta[kParameters];
  double landmarks[kLandmarks][3];
  double cost;
  int iterations;
  bool converged;
};

// The next ik.bin record; its fibers go to storage.
inline IkRecord get_ik_record(const uint8_t*& p, int n_points, Vec3P (&storage)[5][kIkMaxFiberPoints]) {
  IkRecord r{};
  r.mask = get<uint8_t>(p);
  r.has_previous = get<uint8_t>(p) != 0;
  for (int32_t& v : r.initial) v = get<int32_t>(p);
  for (int32_t& v : r.previous) v = get<int32_t>(p);
  r.fibers.n = n_points;
  for (int d = 0; d < 5; ++d) {
    if ((r.mask & (1U << d)) == 0U) continue;
    for (int i = 0; i < n_points; ++i) {
      storage[d][i] = {Pos{get<int32_t>(p)}, Pos{get<int32_t>(p)}, Pos{get<int32_t>(p)}};
    }
    r.fibers.points[d] = storage[d];
  }
  for (double& v : r.theta) v = get<double>(p);
  for (auto& row : r.landmarks) {
    for (double& v : row) v = get<double>(p);
  }
  r.cost = get<double>(p);
  r.iterations = get<uint8_t>(p);
  r.converged = get<uint8_t>(p) != 0;
  return r;
}

}  // namespace fh::test
