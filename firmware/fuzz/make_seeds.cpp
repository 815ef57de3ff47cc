// fh_fuzz_seeds GOLDEN_DIR OUT_DIR: the fuzz targets' seed inputs, made from
// the checked-in goldens (link.bin, calibration.bin, proto.bin) at run time,
// one folder per target under OUT_DIR, so no corpus is kept in the repository.
#include <pb_encode.h>

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "common/crc32.hpp"
#include "fiberhand/v1/device.pb.h"
#include "device/unlock.hpp"
#include "fuzz/device_input.hpp"
#include "link/frame.hpp"
#include "tests/golden_io.hpp"

namespace {

using Bytes = std::vector<uint8_t>;
using fh::test::get;

bool g_ok = true;

void write_seed(const std::string& dir, const std::string& name, const Bytes& data) {
  std::ofstream f(dir + "/" + name, std::ios::binary);
  f.write(reinterpret_cast<const char*>(data.data()), static_cast<std::streamsize>(data.size()));
  if (!f) {
    std::fprintf(stderr, "fh_fuzz_seeds: cannot write %s/%s\n", dir.c_str(), name.c_str());
    g_ok = false;
  }
}

// A golden file's records after its magic, version 1 and count; empty when it is not one.
const uint8_t* golden_records(const Bytes& blob, const char* magic, int* count) {
  *count = 0;
  if (blob.size() < 8 || std::memcmp(blob.data(), magic, 4) != 0) return nullptr;
  const uint8_t* p = blob.data() + 4;
  if (get<uint16_t>(p) != 1) return nullptr;
  *count = get<uint16_t>(p);
  return p;
}

// link.bin: each frame alone, all of them as one stream, and round trips of their payloads.
void frame_seeds(const std::string& golden, const std::string& dir) {
  const Bytes blob = fh::test::read_file(golden + "/link.bin");
  int records = 0;
  const uint8_t* p = golden_records(blob, "FHGL", &records);
  if (p == nullptr) g_ok = false;
  Bytes all{0x00};
  for (int r = 0; r < records; ++r) {
    const uint16_t seq = get<uint16_t>(p);
    const uint8_t type = get<uint8_t>(p);
    const uint16_t n = get<uint16_t>(p);
    const Bytes payload(p, p + n);
    p += n;
    const uint16_t wire_n = get<uint16_t>(p);
    const Bytes wire(p, p + wire_n);
    p += wire_n;
    Bytes one{0x00};
    one.insert(one.end(), wire.begin(), wire.end());
    write_seed(dir, "stream-" + std::to_string(r), one);
    all.insert(all.end(), wire.begin(), wire.end());
    Bytes trip{0x01, static_cast<uint8_t>(seq), static_cast<uint8_t>(seq >> 8), type, 0, 0};
    trip.insert(trip.end(), payload.begin(), payload.end());
    write_seed(dir, "roundtrip-" + std::to_string(r), trip);
  }
  write_seed(dir, "stream-all", all);
}

// calibration.bin's record (sealed) in every mode of fuzz_calibration (table
// CRCs and digest recomputed or not, a write's rule or the store's), and as
// the golden holds it, without its digest, under the store's rule.
void calibration_seeds(const Bytes& record, const std::string& dir) {
  for (uint8_t mode = 0; mode < 8; ++mode) {
    Bytes seed{mode};
    seed.insert(seed.end(), record.begin(), record.end());
    write_seed(dir, "record-" + std::to_string(mode), seed);
  }
  Bytes old{4};
  old.insert(old.end(), record.begin(), record.end() - fh::kRecordTrailerBytes);
  write_seed(dir, "record-no-digest", old);
}

Bytes encode(const fiberhand_v1_Command& c) {
  static uint8_t buf[fh::kLinkMaxPayload];
  pb_ostream_t o = pb_ostream_from_buffer(buf, sizeof buf);
  if (!pb_encode(&o, fiberhand_v1_Command_fields, &c)) g_ok = false;
  return Bytes(buf, buf + o.bytes_written);
}

fiberhand_v1_Command command(uint32_t id, pb_size_t which) {
  fiberhand_v1_Command c = fiberhand_v1_Command_init_zero;
  c.id = id;
  c.which_kind = which;
  return c;
}

// An inject command around a DeviceWavelengthFrame the host serialized
// (proto.bin kind 2), wrapped on the wire so its fields need not be known here.
Bytes inject_command(uint32_t id, const Bytes& frame) {
  static uint8_t buf[fh::kLinkMaxPayload];
  pb_ostream_t o = pb_ostream_from_buffer(buf, sizeof buf);
  const bool ok = pb_encode_tag(&o, PB_WT_VARINT, 1) && pb_encode_varint(&o, id) &&
                  pb_encode_tag(&o, PB_WT_STRING, fiberhand_v1_Command_inject_tag) &&
                  pb_encode_string(&o, frame.data(), frame.size());
  if (!ok) g_ok = false;
  return Bytes(buf, buf + o.bytes_written);
}

// A calibration write: begin, 1 KiB chunks, commit; ids from first_id.
void append_write(Bytes* input, uint32_t first_id, const Bytes& record) {
  fiberhand_v1_Command c = command(first_id, fiberhand_v1_Command_write_calibration_tag);
  c.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_begin_tag;
  c.kind.write_calibration.step.begin.length = static_cast<uint32_t>(record.size());
  c.kind.write_calibration.step.begin.crc32 = fh::crc32(record.data(), record.size());
  fh::fuzz::append_command(input, encode(c));
  for (size_t at = 0; at < record.size(); at += fh::kMaxChunkBytes) {
    const size_t k = record.size() - at < fh::kMaxChunkBytes ? record.size() - at : fh::kMaxChunkBytes;
    ++c.id;
    c.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_chunk_tag;
    c.kind.write_calibration.step.chunk.offset = static_cast<uint32_t>(at);
    c.kind.write_calibration.step.chunk.data.size = static_cast<pb_size_t>(k);
    std::memcpy(c.kind.write_calibration.step.chunk.data.bytes, record.data() + at, k);
    fh::fuzz::append_command(input, encode(c));
  }
  ++c.id;
  c.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_commit_tag;
  fh::fuzz::append_command(input, encode(c));
}

void device_seeds(const std::string& golden, const Bytes& record, const std::string& dir) {
  const Bytes blob = fh::test::read_file(golden + "/proto.bin");
  int records = 0;
  const uint8_t* p = golden_records(blob, "FHGP", &records);
  Bytes frame;
  for (int r = 0; r < records; ++r) {
    const uint8_t kind = get<uint8_t>(p);
    const uint16_t n = get<uint16_t>(p);
    if (kind == 2) frame.assign(p, p + n);
    p += n;
  }
  if (frame.empty()) g_ok = false;

  using fh::fuzz::append_command;
  // A calibrated device: info, counters, reads, replayed frames, reset, the log.
  Bytes s{fh::fuzz::kStartCalibrated};
  append_command(&s, encode(command(1, fiberhand_v1_Command_get_info_tag)));
  fiberhand_v1_Command rc = command(2, fiberhand_v1_Command_read_calibration_tag);
  rc.kind.read_calibration.length = 1024;
  append_command(&s, encode(rc));
  rc.id = 3;
  rc.kind.read_calibration.offset = static_cast<uint32_t>(record.size() - 100);
  append_command(&s, encode(rc));
  append_command(&s, inject_command(4, frame));
  append_command(&s, inject_command(5, frame));
  append_command(&s, encode(command(6, fiberhand_v1_Command_reset_tag)));
  append_command(&s, encode(command(7, fiberhand_v1_Command_get_counters_tag)));
  append_command(&s, encode(command(8, fiberhand_v1_Command_get_log_tag)));
  fiberhand_v1_Command gl = command(9, fiberhand_v1_Command_get_log_tag);
  gl.kind.get_log.from_sequence = 2;
  append_command(&s, encode(gl));
  write_seed(dir, "calibrated-session", s);

  // An empty device: refusals and a write refused while locked; then one
  // unlocked (the challenge and its answer) taking the factory write; a
  // calibrated device rewriting its record (the factory part unchanged: no
  // unlock needed).
  Bytes locked{0x00};
  append_command(&locked, inject_command(1, frame));
  append_command(&locked, encode(command(2, fiberhand_v1_Command_read_calibration_tag)));
  append_write(&locked, 3, record);
  write_seed(dir, "locked-write-record", locked);

  Bytes unlocked{0x00};
  append_command(&unlocked, encode(command(1, fiberhand_v1_Command_get_challenge_tag)));
  fiberhand_v1_Command u = command(2, fiberhand_v1_Command_unlock_tag);
  uint8_t challenge[fh::kChallengeBytes];
  fh::fuzz::fuzz_random(challenge, sizeof challenge);
  const fh::DeviceIdentity id = fh::fuzz::fuzz_identity();
  uint8_t response[fh::kDigestBytes];
  fh::unlock_response(fh::fuzz::kFuzzSecret, id.glove_id, challenge, response);
  u.kind.unlock.response.size = sizeof response;
  std::memcpy(u.kind.unlock.response.bytes, response, sizeof response);
  append_command(&unlocked, encode(u));
  append_write(&unlocked, 3, record);
  append_command(&unlocked, inject_command(30, frame));
  append_command(&unlocked, encode(command(31, fiberhand_v1_Command_get_info_tag)));
  append_command(&unlocked, encode(command(32, fiberhand_v1_Command_get_log_tag)));
  write_seed(dir, "unlock-write-record", unlocked);

  Bytes again{fh::fuzz::kStartCalibrated};
  append_write(&again, 1, record);
  append_command(&again, inject_command(40, frame));
  write_seed(dir, "rewrite-record", again);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: fh_fuzz_seeds GOLDEN_DIR OUT_DIR (OUT_DIR/<target>/ must exist)\n");
    return 2;
  }
  const std::string golden = argv[1];
  const std::string out = argv[2];
  const Bytes record = fh::fuzz::golden_calibration_record(golden);
  if (record.empty()) {
    std::fprintf(stderr, "fh_fuzz_seeds: no calibration record in %s/calibration.bin\n", golden.c_str());
    return 1;
  }
  frame_seeds(golden, out + "/fuzz_frame");
  calibration_seeds(record, out + "/fuzz_calibration");
  device_seeds(golden, record, out + "/fuzz_device_command");
  return g_ok ? 0 : 1;
}
