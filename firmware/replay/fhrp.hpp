// The FHRP stream's layout (host/fiberhand/firmware/replay.py encode_stream),
// shared by fh_replay on x86 and the board's bench image: what differs is
// only where the bytes come from (`read` copies n bytes, false at the end).
#pragma once

#include <cstddef>
#include <cstdint>

#include "handmodel/forward.hpp"
#include "registration/tunnel_table.hpp"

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

}  // namespace fh::fhrp
