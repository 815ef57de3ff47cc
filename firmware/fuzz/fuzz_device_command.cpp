// libFuzzer target: the device's command handler (device/device.hpp) on a
// sequence of arbitrary Command bytes (layout: fuzz/device_input.hpp), on a
// RamFlash that is empty or holds the golden calibration record
// (tests/golden/calibration.bin), so writes, reads and injected frames reach
// the pipeline. Every reply is checked against what the harness decodes on
// its own (nanopb, the same messages):
//
//  - a reply always comes back, fits a link frame, and decodes as a Reply;
//  - it carries the command's id, or ERROR_MALFORMED when the command does
//    not decode; a refusal has a message; each call counts one command and at
//    most one refusal;
//  - a calibrated device stays calibrated (a bad write never replaces the
//    active record), and an accepted commit leaves it calibrated;
//  - a chunk read while no commit was tried is the golden record's bytes, and
//    an uncalibrated device returns no chunk;
//  - every command appends at most one event to the log, an accepted commit
//    exactly one; a GetLog page holds at most 8 events, ascending, from the
//    sequence asked and below next_sequence;
//  - DeviceInfo's calibration state is loaded exactly when the device is
//    calibrated, with the record's sequence, size and a 32-byte digest.
#include <pb_decode.h>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <memory>
#include <vector>

#include "device/device.hpp"
#include "fiberhand/v1/device.pb.h"
#include "fuzz/check.hpp"
#include "fuzz/device_input.hpp"
#include "store/flash.hpp"
#include "store/store.hpp"

namespace {

constexpr size_t kSector = 4096;
constexpr size_t kSlot = 6 * kSector;  // as tests/test_device.cpp: a record of ~18 KB fits
constexpr size_t kLogSectors = 4;      // the event log after the slots, as on the devices
using FuzzFlash = fh::RamFlash<2 * kSlot + kLogSectors * kSector, kSector>;

std::vector<uint8_t>* g_record;   // the golden record
FuzzFlash* g_calibrated_flash;  // a store holding it
FuzzFlash* g_empty_flash;
FuzzFlash* g_flash;             // the one the device under test uses

struct Shadow {
  bool started_calibrated = false;
  bool commit_tried = false;
};

void check_reply(const fh::Device& device, const fh::DeviceStats& before, bool was_calibrated,
                 uint32_t events_before, const std::vector<uint8_t>& command, const uint8_t* out,
                 size_t m, Shadow* shadow) {
  FH_FUZZ_CHECK(m > 0 && m <= fh::kLinkMaxPayload);
  static fiberhand_v1_Command c;
  c = fiberhand_v1_Command{};
  pb_istream_t cin = pb_istream_from_buffer(command.data(), command.size());
  const bool decoded = pb_decode(&cin, fiberhand_v1_Command_fields, &c);
  static fiberhand_v1_Reply r;
  r = fiberhand_v1_Reply{};
  pb_istream_t rin = pb_istream_from_buffer(out, m);
  FH_FUZZ_CHECK(pb_decode(&rin, fiberhand_v1_Reply_fields, &r));

  FH_FUZZ_CHECK(decoded ? r.id == c.id : r.error == fiberhand_v1_ErrorCode_ERROR_MALFORMED);
  if (r.error != fiberhand_v1_ErrorCode_ERROR_NONE) FH_FUZZ_CHECK(r.message[0] != '\0');
  const fh::DeviceStats& after = device.stats();
  FH_FUZZ_CHECK(after.commands == before.commands + 1);
  FH_FUZZ_CHECK(after.commands_refused >= before.commands_refused &&
                after.commands_refused - before.commands_refused <= 1);
  if (after.commands_refused > before.commands_refused) {
    FH_FUZZ_CHECK(r.error != fiberhand_v1_ErrorCode_ERROR_NONE);
  }
  if (was_calibrated) FH_FUZZ_CHECK(device.calibrated());

  const bool write = decoded && c.which_kind == fiberhand_v1_Command_write_calibration_tag;
  const bool commit =
      write && c.kind.write_calibration.which_step == fiberhand_v1_WriteCalibration_commit_tag;
  const uint32_t events = device.log().next_sequence() - events_before;
  FH_FUZZ_CHECK(events <= 1);
  if (commit) {
    shadow->commit_tried = true;
    if (r.error == fiberhand_v1_ErrorCode_ERROR_NONE) {
      FH_FUZZ_CHECK(device.calibrated());
      FH_FUZZ_CHECK(events == 1);
    }
  }
  if (r.error == fiberhand_v1_ErrorCode_ERROR_NONE && r.which_kind == fiberhand_v1_Reply_log_tag) {
    FH_FUZZ_CHECK(decoded && c.which_kind == fiberhand_v1_Command_get_log_tag);
    const fiberhand_v1_EventLog& log = r.kind.log;
    FH_FUZZ_CHECK(log.events_count <= fh::kLogPage);
    FH_FUZZ_CHECK(log.first_sequence <= log.next_sequence);
    FH_FUZZ_CHECK(log.next_sequence == device.log().next_sequence());
    for (pb_size_t i = 0; i < log.events_count; ++i) {
      const fiberhand_v1_DeviceEvent& e = log.events[i];
      FH_FUZZ_CHECK(e.sequence >= c.kind.get_log.from_sequence && e.sequence >= log.first_sequence);
      FH_FUZZ_CHECK(e.sequence < log.next_sequence);
      FH_FUZZ_CHECK(i == 0 || e.sequence > log.events[i - 1].sequence);
      FH_FUZZ_CHECK(e.message[0] != '\0');
    }
  }
  if (r.error == fiberhand_v1_ErrorCode_ERROR_NONE && r.which_kind == fiberhand_v1_Reply_info_tag) {
    const fiberhand_v1_DeviceInfo& info = r.kind.info;
    FH_FUZZ_CHECK((info.calibration_state ==
                   fiberhand_v1_CalibrationState_CALIBRATION_STATE_LOADED) == device.calibrated());
    if (device.calibrated()) {
      FH_FUZZ_CHECK(info.calibration_sha256.size == 32 && info.factory_sha256.size == 32);
      FH_FUZZ_CHECK(info.calibration_sequence >= 1 && info.calibration_bytes > 0);
    }
  }
  if (r.error == fiberhand_v1_ErrorCode_ERROR_NONE && r.which_kind == fiberhand_v1_Reply_calibration_tag) {
    FH_FUZZ_CHECK(was_calibrated);
    const fiberhand_v1_CalibrationChunk& ch = r.kind.calibration;
    FH_FUZZ_CHECK(ch.offset <= ch.total && ch.data.size <= ch.total - ch.offset);
    FH_FUZZ_CHECK(ch.data.size <= fh::kMaxChunkBytes);
    if (shadow->started_calibrated && !shadow->commit_tried) {
      const std::vector<uint8_t>& rec = *g_record;
      FH_FUZZ_CHECK(ch.total == rec.size());
      FH_FUZZ_CHECK(ch.data.size == 0 ||
                    std::memcmp(ch.data.bytes, rec.data() + ch.offset, ch.data.size) == 0);
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
  g_record = new std::vector<uint8_t>(fh::fuzz::golden_calibration_record(FH_GOLDEN_DIR));
  FH_FUZZ_CHECK(!g_record->empty());
  g_calibrated_flash = new FuzzFlash;
  g_empty_flash = new FuzzFlash;
  g_flash = new FuzzFlash;
  const fh::DeviceIdentity id = fh::fuzz::fuzz_identity();
  fh::CalibrationStore store(g_calibrated_flash, kSlot, id.glove_id);
  FH_FUZZ_CHECK(store.mount() == fh::StoreStatus::kEmpty);
  FH_FUZZ_CHECK(store.write(g_record->data(), g_record->size()) == fh::StoreStatus::kOk);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t n) {
  if (n == 0) return 0;
  Shadow shadow;
  shadow.started_calibrated = (data[0] & fh::fuzz::kStartCalibrated) != 0;
  *g_flash = shadow.started_calibrated ? *g_calibrated_flash : *g_empty_flash;
  auto device = std::make_unique<fh::Device>(g_flash, kSlot, fh::fuzz::fuzz_identity());
  const fh::StoreStatus boot = device->boot();
  FH_FUZZ_CHECK(boot == (shadow.started_calibrated ? fh::StoreStatus::kOk : fh::StoreStatus::kEmpty));
  FH_FUZZ_CHECK(device->calibrated() == shadow.started_calibrated);

  std::vector<uint8_t> out(fh::kLinkMaxPayload);  // exactly the link's bound
  size_t at = 1;
  for (size_t k = 0; k < fh::fuzz::kMaxCommands && at + 2 <= n; ++k) {
    const size_t want = fh::fuzz::le16(data + at);
    at += 2;
    const size_t len = want < n - at ? want : n - at;
    const std::vector<uint8_t> command(data + at, data + at + len);  // exactly sized for ASan
    at += len;
    const fh::DeviceStats before = device->stats();
    const bool was_calibrated = device->calibrated();
    const uint32_t events_before = device->log().next_sequence();
    const size_t m = device->handle(command.data(), command.size(), out.data(), out.size());
    check_reply(*device, before, was_calibrated, events_before, command, out.data(), m, &shadow);
  }
  return 0;
}
