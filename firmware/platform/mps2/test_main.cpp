// fh_mps2_tests: firmware checks run on the emulated Cortex-M4, so the MCU's
// compiler, libgcc and newlib build and run the same library code the x86
// GoogleTest suite checks. It closes with "N passed, N failed" and exits
// non-zero when a check failed; the harness (hil_tests/mps2/test_runner.py)
// also fails on a missing closing line, a crash (fault: exit 4) or a hang.
//
// Arguments (semihosting): --golden DIR [--sha256 NAME HEX]... : the goldens
// directory (firmware/tests/golden) and the digests goldens.json records,
// which this image's SHA-256 must reproduce.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <initializer_list>

#include <pb_decode.h>
#include <pb_encode.h>

#include "common/crc32.hpp"
#include "device/device.hpp"
#include "link/frame.hpp"
#include "numerics/fixed_math.hpp"
#include "platform/mps2/board.hpp"
#include "store/store.hpp"
#include "tests/le_fields.hpp"
#include "tests/test_identity.hpp"

namespace {

using fh::test::get;
using fh::mps2::print;
using fh::mps2::print_uint;

int g_check_failures = 0;

void check(bool ok, const char* what, int line) {
  if (ok) return;
  ++g_check_failures;
  print("  FAILED line ");
  print_uint(static_cast<uint64_t>(line));
  print(": ");
  print(what);
  print("\n");
}
#define CHECK(cond) check((cond), #cond, __LINE__)

const char* g_golden_dir = nullptr;
uint8_t g_file[64 * 1024];  // the largest golden read here (link.bin: 43 KB)
char g_path[256];

// A golden file into g_file; its size, or 0 when missing or too large.
size_t read_golden(const char* name) {
  size_t n = 0;
  for (const char* s : {g_golden_dir, "/", name}) {
    for (size_t i = 0; s[i] != '\0' && n + 1 < sizeof g_path; ++i) g_path[n++] = s[i];
  }
  g_path[n] = '\0';
  const int h = fh::mps2::sh_open(g_path, fh::mps2::kReadBinary);
  if (h < 0) return 0;
  const long len = fh::mps2::sh_length(h);
  const bool ok = len > 0 && static_cast<size_t>(len) <= sizeof g_file &&
                  fh::mps2::sh_read(h, g_file, static_cast<size_t>(len));
  fh::mps2::sh_close(h);
  return ok ? static_cast<size_t>(len) : 0;
}

bool hex_equal(const uint8_t* bytes, size_t n, const char* hex) {
  static const char kDigits[] = "0123456789abcdef";
  for (size_t i = 0; i < n; ++i) {
    if (hex[2 * i] != kDigits[bytes[i] >> 4] || hex[2 * i + 1] != kDigits[bytes[i] & 15]) return false;
  }
  return hex[2 * n] == '\0';
}

// --- golden digests: this image's SHA-256 against Python's hashlib (goldens.json).
const char* g_digest_names[8];
const char* g_digest_hex[8];
int g_digests = 0;

void test_golden_digests() {
  CHECK(g_digests > 0);
  for (int i = 0; i < g_digests; ++i) {
    const size_t n = read_golden(g_digest_names[i]);
    CHECK(n > 0);
    fh::Sha256 sha;
    sha.update(g_file, n);
    uint8_t digest[fh::kDigestBytes];
    sha.finish(digest);
    CHECK(hex_equal(digest, sizeof digest, g_digest_hex[i]));
  }
}

// --- HMAC-SHA256, RFC 4231 test cases 1 and 2.
void test_hmac_rfc4231() {
  uint8_t key[20];
  std::memset(key, 0x0b, sizeof key);
  uint8_t out[fh::kDigestBytes];
  const char hi[] = "Hi There";
  fh::hmac_sha256(key, sizeof key, reinterpret_cast<const uint8_t*>(hi), sizeof hi - 1, out);
  CHECK(hex_equal(out, sizeof out, "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"));
  const char jefe[] = "Jefe";
  const char what[] = "what do ya want for nothing?";
  fh::hmac_sha256(reinterpret_cast<const uint8_t*>(jefe), sizeof jefe - 1,
                  reinterpret_cast<const uint8_t*>(what), sizeof what - 1, out);
  CHECK(hex_equal(out, sizeof out, "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"));
}

// --- link.bin: the host's framing (Python's cobs package, zlib's CRC), both ways.
uint8_t g_wire[fh::kLinkMaxEncoded];
fh::FrameReader g_reader;

void test_link_golden() {
  const size_t size = read_golden("link.bin");
  CHECK(size >= 8 && std::memcmp(g_file, "FHGL", 4) == 0);
  if (size < 8) return;
  const uint8_t* p = g_file + 4;
  CHECK(get<uint16_t>(p) == 1);
  const int records = get<uint16_t>(p);
  CHECK(records > 0);
  for (int r = 0; r < records && p < g_file + size; ++r) {
    const uint16_t seq = get<uint16_t>(p);
    const uint8_t type = get<uint8_t>(p);
    const uint16_t n = get<uint16_t>(p);
    const uint8_t* payload = p;
    p += n;
    const uint16_t wire_n = get<uint16_t>(p);
    const uint8_t* wire = p;
    p += wire_n;
    const size_t mine = fh::encode_frame(seq, type, payload, n, g_wire, sizeof g_wire);
    CHECK(mine == wire_n && std::memcmp(g_wire, wire, wire_n) == 0);
    bool done = false;
    for (size_t i = 0; i < wire_n; ++i) done = g_reader.push(wire[i]);
    CHECK(done && g_reader.frame().sequence == seq && g_reader.frame().type == type &&
          g_reader.frame().length == n && std::memcmp(g_reader.frame().payload, payload, n) == 0);
  }
  CHECK(p == g_file + size);
}

// --- the store: a power cut at every byte operation of a write keeps old or new.
constexpr size_t kSmallSector = 256;
using SmallFlash = fh::RamFlash<2 * 2 * kSmallSector, kSmallSector>;
SmallFlash g_small;
SmallFlash g_small_image;

void test_store_power_cut_at_every_byte() {
  const uint8_t glove[fh::kGloveIdBytes] = {'F', 'H', '-', 'T'};
  uint8_t old_rec[150];
  uint8_t new_rec[170];
  for (size_t i = 0; i < sizeof old_rec; ++i) old_rec[i] = static_cast<uint8_t>(i * 13 + 1);
  for (size_t i = 0; i < sizeof new_rec; ++i) new_rec[i] = static_cast<uint8_t>(i * 7 + 5);
  g_small_image = SmallFlash{};
  {
    fh::CalibrationStore setup(&g_small_image, 2 * kSmallSector, glove);
    CHECK(setup.mount() == fh::StoreStatus::kEmpty);
    CHECK(setup.write(old_rec, sizeof old_rec) == fh::StoreStatus::kOk);
  }
  // The uncut write's byte operations, then a cut at each of them.
  g_small = g_small_image;
  size_t total = 0;
  {
    fh::CalibrationStore s(&g_small, 2 * kSmallSector, glove);
    CHECK(s.mount() == fh::StoreStatus::kOk);
    const size_t before = g_small.operations();
    CHECK(s.write(new_rec, sizeof new_rec) == fh::StoreStatus::kOk);
    total = g_small.operations() - before;
  }
  CHECK(total > 2 * kSmallSector);
  int olds = 0;
  int news = 0;
  uint8_t back[200];
  for (size_t cut = 0; cut <= total; ++cut) {
    g_small = g_small_image;
    {
      fh::CalibrationStore s(&g_small, 2 * kSmallSector, glove);
      CHECK(s.mount() == fh::StoreStatus::kOk);
      g_small.cut_power_after(cut);
      (void)s.write(new_rec, sizeof new_rec);
    }
    g_small.restore_power();
    fh::CalibrationStore after(&g_small, 2 * kSmallSector, glove);
    CHECK(after.mount() == fh::StoreStatus::kOk);
    size_t n = 0;
    CHECK(after.read(back, sizeof back, &n) == fh::StoreStatus::kOk);
    const bool is_old = n == sizeof old_rec && std::memcmp(back, old_rec, n) == 0;
    const bool is_new = n == sizeof new_rec && std::memcmp(back, new_rec, n) == 0;
    CHECK(is_old || is_new);
    CHECK(is_old || cut == total);  // only the whole write commits
    olds += is_old ? 1 : 0;
    news += is_new ? 1 : 0;
  }
  CHECK(news == 1 && olds == static_cast<int>(total));
}

// --- the device: calibration.bin written chunk by chunk with the factory
// unlock, committed, and found again by a rebooted device on the same flash.
constexpr size_t kSector = 4096;
constexpr size_t kSlot = 6 * kSector;
using DeviceFlash = fh::RamFlash<2 * kSlot + 4 * kSector, kSector>;  // slots, then the event log
DeviceFlash g_flash;
constexpr uint8_t kSecret[fh::kUnlockSecretBytes] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11};

fh::DeviceIdentity identity() {
  return fh::test::golden_glove_identity("mps2 test", "test", kSecret, fh::test::counter_random);
}

uint8_t g_command[fh::kLinkMaxPayload];
uint8_t g_out[fh::kLinkMaxPayload];
fiberhand_v1_Reply g_reply;
fiberhand_v1_Command g_cmd;
size_t g_stack_handle = 0;  // the deepest Device::handle seen (bytes below its caller)

const fiberhand_v1_Reply& send(fh::Device* device, const fiberhand_v1_Command& c) {
  pb_ostream_t o = pb_ostream_from_buffer(g_command, sizeof g_command);
  CHECK(pb_encode(&o, fiberhand_v1_Command_fields, &c));
  fh::mps2::stack_repaint();
  const size_t depth = fh::mps2::stack_depth();
  const size_t n = device->handle(g_command, o.bytes_written, g_out, sizeof g_out);
  const size_t used = fh::mps2::stack_high_water() - depth;
  if (used > g_stack_handle) g_stack_handle = used;
  CHECK(n > 0);
  std::memset(&g_reply, 0, sizeof g_reply);  // init_zero, without a stack temporary
  pb_istream_t in = pb_istream_from_buffer(g_out, n);
  CHECK(pb_decode(&in, fiberhand_v1_Reply_fields, &g_reply));
  CHECK(g_reply.id == c.id);
  return g_reply;
}

fiberhand_v1_Command& command(uint32_t id, pb_size_t which) {
  std::memset(&g_cmd, 0, sizeof g_cmd);
  g_cmd.id = id;
  g_cmd.which_kind = which;
  return g_cmd;
}

// The record as written (the golden's, sealed).
uint8_t g_record[fh::kMaxRecordBytes];

// Static, constructed at start-up: a device with its pipeline is ~170 KB.
fh::Device g_first(&g_flash, kSlot, identity());
fh::Device g_rebooted(&g_flash, kSlot, identity());

void test_device_calibration_write_and_reboot() {
  const size_t size = read_golden("calibration.bin");
  CHECK(size > 12);
  if (size <= 12) return;
  const uint8_t* p = g_file + 8;
  const uint32_t body_n = get<uint32_t>(p);
  CHECK(12 + body_n <= size && body_n + fh::kRecordTrailerBytes <= sizeof g_record);
  if (12 + body_n > size || body_n + fh::kRecordTrailerBytes > sizeof g_record) return;
  // The golden predates the record's digest: sealed here as the host seals
  // every record it writes (tests/sealed_record.hpp).
  std::memcpy(g_record, p, body_n);
  uint8_t trailer[fh::kRecordTrailerBytes];
  fh::make_record_trailer(g_record, body_n, trailer);
  std::memcpy(g_record + body_n, trailer, sizeof trailer);
  const uint32_t n = body_n + static_cast<uint32_t>(fh::kRecordTrailerBytes);
  const uint8_t* rec = g_record;
  const fh::DeviceIdentity id = identity();
  {
    fh::Device& device = g_first;
    CHECK(device.boot() == fh::StoreStatus::kEmpty);
    CHECK(!device.calibrated());
    // The factory unlock: the challenge's answer from the device's own HMAC
    // (held to RFC 4231 above).
    const fiberhand_v1_Reply& ch = send(&device, command(1, fiberhand_v1_Command_get_challenge_tag));
    CHECK(ch.error == fiberhand_v1_ErrorCode_ERROR_NONE && ch.kind.challenge.nonce.size == fh::kChallengeBytes);
    uint8_t nonce[fh::kChallengeBytes];
    std::memcpy(nonce, ch.kind.challenge.nonce.bytes, sizeof nonce);
    fiberhand_v1_Command& u = command(2, fiberhand_v1_Command_unlock_tag);
    u.kind.unlock.response.size = fh::kDigestBytes;
    uint8_t response[fh::kDigestBytes];
    fh::unlock_response(kSecret, id.glove_id, nonce, response);
    std::memcpy(u.kind.unlock.response.bytes, response, sizeof response);
    CHECK(send(&device, u).error == fiberhand_v1_ErrorCode_ERROR_NONE);
    fiberhand_v1_Command& c = command(3, fiberhand_v1_Command_write_calibration_tag);
    c.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_begin_tag;
    c.kind.write_calibration.step.begin.length = n;
    c.kind.write_calibration.step.begin.crc32 = fh::crc32(rec, n);
    CHECK(send(&device, c).error == fiberhand_v1_ErrorCode_ERROR_NONE);
    uint32_t cid = 4;
    for (size_t at = 0; at < n; at += fh::kMaxChunkBytes) {
      const size_t k = n - at < fh::kMaxChunkBytes ? n - at : fh::kMaxChunkBytes;
      fiberhand_v1_Command& chunk = command(cid++, fiberhand_v1_Command_write_calibration_tag);
      chunk.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_chunk_tag;
      chunk.kind.write_calibration.step.chunk.offset = static_cast<uint32_t>(at);
      chunk.kind.write_calibration.step.chunk.data.size = static_cast<pb_size_t>(k);
      std::memcpy(chunk.kind.write_calibration.step.chunk.data.bytes, rec + at, k);
      CHECK(send(&device, chunk).error == fiberhand_v1_ErrorCode_ERROR_NONE);
    }
    fiberhand_v1_Command& commit = command(cid++, fiberhand_v1_Command_write_calibration_tag);
    commit.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_commit_tag;
    CHECK(send(&device, commit).error == fiberhand_v1_ErrorCode_ERROR_NONE);
    CHECK(device.calibrated());
  }
  // A second device on the same flash: the reboot.
  fh::Device& rebooted = g_rebooted;
  CHECK(rebooted.boot() == fh::StoreStatus::kOk);
  CHECK(rebooted.calibrated());
  const fiberhand_v1_Reply& info = send(&rebooted, command(50, fiberhand_v1_Command_get_info_tag));
  CHECK(info.error == fiberhand_v1_ErrorCode_ERROR_NONE);
  // The calibration's state and digest (this image's mbedtls, held to hashlib above).
  fh::Sha256 sha;
  sha.update(rec, n);
  uint8_t digest[fh::kDigestBytes];
  sha.finish(digest);
  const fiberhand_v1_DeviceInfo& i = info.kind.info;
  CHECK(i.calibration_state == fiberhand_v1_CalibrationState_CALIBRATION_STATE_LOADED);
  CHECK(i.calibration_sequence == 1 && i.calibration_bytes == n && i.boot == 2);
  CHECK(i.calibration_sha256.size == fh::kDigestBytes &&
        std::memcmp(i.calibration_sha256.bytes, digest, sizeof digest) == 0);
  // The event log across the reboot: boot, unlock, the write, the second boot.
  const fiberhand_v1_Reply& log = send(&rebooted, command(51, fiberhand_v1_Command_get_log_tag));
  CHECK(log.error == fiberhand_v1_ErrorCode_ERROR_NONE && log.which_kind == fiberhand_v1_Reply_log_tag);
  const fiberhand_v1_EventLog& l = log.kind.log;
  CHECK(l.persistent && l.events_count == 4 && l.next_sequence == 5);
  if (l.events_count != 4) return;
  const fiberhand_v1_EventKind want[4] = {
      fiberhand_v1_EventKind_EVENT_BOOT, fiberhand_v1_EventKind_EVENT_UNLOCKED,
      fiberhand_v1_EventKind_EVENT_CALIBRATION_WRITTEN, fiberhand_v1_EventKind_EVENT_BOOT};
  for (int k = 0; k < 4; ++k) {
    CHECK(l.events[k].kind == want[k] && l.events[k].sequence == static_cast<uint32_t>(k + 1));
  }
  CHECK(l.events[2].calibration_sequence == 1 &&
        std::memcmp(l.events[2].calibration_sha256_prefix.bytes, digest, 16) == 0);
  CHECK(l.events[3].boot == 2 &&
        l.events[3].calibration_state == fiberhand_v1_CalibrationState_CALIBRATION_STATE_LOADED);
}

// --- fixed-point square root against exact integers (r*r <= v < (r+1)^2).
void test_isqrt64_exact() {
  uint64_t v = 1;
  for (int i = 0; i < 4000; ++i) {
    v = v * 6364136223846793005ULL + 1442695040888963407ULL;
    const uint64_t x = v >> (i % 64);
    const uint64_t r = fh::isqrt64(x);
    CHECK(r <= 0xFFFFFFFFULL && r * r <= x && (r + 1 == 0x100000000ULL || (r + 1) * (r + 1) > x));
  }
}

struct Test {
  const char* name;
  void (*run)();
};
constexpr Test kTests[] = {
    {"golden digests (SHA-256)", test_golden_digests},
    {"HMAC-SHA256 RFC 4231", test_hmac_rfc4231},
    {"link.bin framing", test_link_golden},
    {"store power cut at every byte", test_store_power_cut_at_every_byte},
    {"device calibration write, reboot, info and log", test_device_calibration_write_and_reboot},
    {"isqrt64 exact", test_isqrt64_exact},
};

char g_args[1024];

}  // namespace

int fh::mps2::app_main() {
  const char* argv[24] = {};
  const int argc = sh_arguments(g_args, sizeof g_args, argv, 24);
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--golden") == 0 && i + 1 < argc) {
      g_golden_dir = argv[++i];
    } else if (std::strcmp(argv[i], "--sha256") == 0 && i + 2 < argc && g_digests < 8) {
      g_digest_names[g_digests] = argv[++i];
      g_digest_hex[g_digests++] = argv[++i];
    } else {
      print("usage: fh_mps2_tests --golden DIR [--sha256 NAME HEX]...\n");
      return 2;
    }
  }
  if (g_golden_dir == nullptr) {
    print("fh_mps2_tests: --golden DIR is required\n");
    return 2;
  }
  int passed = 0;
  int failed = 0;
  for (const Test& t : kTests) {
    const int before = g_check_failures;
    t.run();
    const bool ok = g_check_failures == before;
    print(ok ? "[ PASS ] " : "[ FAIL ] ");
    print(t.name);
    print("\n");
    (ok ? passed : failed) += 1;
  }
  print("stack Device::handle ");
  print_uint(g_stack_handle);
  print(" bytes\n");
  print_uint(static_cast<uint64_t>(passed));
  print(" passed, ");
  print_uint(static_cast<uint64_t>(failed));
  print(" failed\n");
  return failed == 0 ? 0 : 1;
}
