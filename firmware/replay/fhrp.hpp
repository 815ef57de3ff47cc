// The FHRP stream's layout (host/fiberhand/firmware/replay.py encode_stream)
// and the FHPO pose record (decode_poses), shared by fh_replay on x86 and the
// board's bench image: what differs is only where the bytes come from and go
// (`read(dst, n)` copies n bytes, false at the end; `put(src, n)` appends).
#pragma once

#include <cstddef>
#include <cstdint>

#include <cstring>

#include "pipeline/pipeline.hpp"

namespace fh::fhrp {

constexpr uint16_t kVersion = 1;
constexpr size_t kMaxTableBytes = 96 + 16 * kMaxTemplatePoints + 4;

template <class Read, class T>
bool read_value(Read& read, T* v) {
  return read(v, sizeof *v);
}

template <class Read>
bool read_vec(Read& read, Vec3P* v) {
  return read_value(read, &v->x.raw) && read_value(read, &v->y.raw) &&
         read_value(read, &v->z.raw);
}

// The header's hand shape, in HandShapeQ field order.
template <class Read>
bool read_shape(Read& read, HandShapeQ* s) {
  bool ok = true;
  for (auto& b : s->base) ok = ok && read_vec(read, &b);
  for (auto& d : s->bone) {
    for (Pos& b : d) ok = ok && read_value(read, &b.raw);
  }
  for (auto& row : s->thumb_rest) {
    for (Unit& e : row) ok = ok && read_value(read, &e.raw);
  }
  ok = ok && read_vec(read, &s->palm_centre) && read_vec(read, &s->dorsum);
  for (Unit& e : s->locator_fraction) ok = ok && read_value(read, &e.raw);
  for (Pos& e : s->locator_height) ok = ok && read_value(read, &e.raw);
  return ok;
}

// What read_header found wrong: null `what` when the header is whole and valid;
// for a refused table, `digit` and its `table` status.
struct HeaderError {
  const char* what = nullptr;
  int digit = -1;
  TableStatus table = TableStatus::kOk;
};

// The whole header: magic, version, hand shape, hub placement and the five
// tunnel tables, each parsed in place in `storage[d]` into `tables[d]`.
template <class Read>
HeaderError read_header(Read& read, HandShapeQ* shape, HubPlacementQ* placement,
                        uint8_t (*storage)[kMaxTableBytes], TunnelTableView* tables) {
  char magic[4];
  uint16_t version = 0;
  if (!read(magic, 4) || std::memcmp(magic, "FHRP", 4) != 0) {
    return {"input is not an FHRP stream"};
  }
  if (!read_value(read, &version) || version != kVersion) return {"unsupported FHRP version"};
  bool ok = read_shape(read, shape);
  for (auto& row : placement->r) {
    for (Unit& e : row) ok = ok && read_value(read, &e.raw);
  }
  for (Pos& e : placement->t) ok = ok && read_value(read, &e.raw);
  if (!ok) return {"truncated header (shape or placement)"};
  for (int d = 0; d < kDigits; ++d) {
    uint32_t n = 0;
    if (!read_value(read, &n) || n > kMaxTableBytes || !read(storage[d], n)) {
      return {"truncated or oversized tunnel table", d};
    }
    const TableStatus st = parse_tunnel_table(storage[d], n, &tables[d]);
    if (st != TableStatus::kOk) return {to_string(st), d, st};
    if (tables[d].digit != d) return {"tunnel tables out of digit order", d};
  }
  return {};
}

// The FHPO header: magic, version, flags (bit 0: each pose is followed by its fibers).
template <class Put>
void write_pose_header(Put& put, bool with_fibers) {
  const uint8_t head[7] = {'F', 'H', 'P', 'O', kVersion & 0xFF, kVersion >> 8,
                           static_cast<uint8_t>(with_fibers ? 1 : 0)};
  put(head, sizeof head);
}

// One frame record: i64 t_ns, u8 present, i32 wavelengths (5, 3, 26), u8 valid (5, 3, 26).
constexpr size_t kFrameBytes = 8 + 1 + (sizeof(int32_t) + 1) * kDigits * gen::kCores * gen::kGratings;

inline void decode_frame(const uint8_t* p, WavelengthFrame* f) {
  std::memcpy(&f->t_ns, p, sizeof f->t_ns);
  f->present = p[8];
  std::memcpy(f->wavelengths, p + 9, sizeof f->wavelengths);
  const uint8_t* valid = p + 9 + sizeof f->wavelengths;
  size_t i = 0;
  for (auto& core : f->valid) {
    for (auto& g : core) {
      for (bool& v : g) v = valid[i++] != 0;
    }
  }
}

// One pose record, little-endian, field by field.
template <class Put>
void write_pose(Put& put, const PoseFrame& p) {
  const auto value = [&put](const auto& v) { put(&v, sizeof v); };
  value(p.t_ns);
  value(static_cast<uint8_t>(p.solved));
  value(static_cast<uint8_t>(p.converged));
  value(p.iterations);
  for (DigitStatus s : p.status) value(static_cast<uint8_t>(s));
  for (uint8_t d : p.detail) value(d);
  for (int16_t s : p.start_index) value(s);
  for (Pos r : p.digit_rms) value(r.raw);
  for (int32_t t : p.theta) value(t);
  for (const Vec3P& l : p.landmarks) {
    value(l.x.raw);
    value(l.y.raw);
    value(l.z.raw);
  }
}

}  // namespace fh::fhrp
