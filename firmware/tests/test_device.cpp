// The device's command handler over the real messages: info, a chunked
// calibration write that survives a reboot, replayed frames answered with
// poses, and every refusal with its error code.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <memory>
#include <vector>

#include <pb_decode.h>
#include <pb_encode.h>

#include "common/crc32.hpp"
#include "device/device.hpp"
#include "generated/fiber_constants.hpp"
#include "tests/golden_io.hpp"
#include "tests/sealed_record.hpp"
#include "tests/test_identity.hpp"

namespace {

using fh::test::get;
using fh::test::read_golden;

constexpr size_t kSector = 4096;
constexpr size_t kSlot = 6 * kSector;  // 24 KiB: a record of ~18 KB
constexpr size_t kLogSectors = 4;      // the event log after the slots, as on the devices
using DeviceFlash = fh::RamFlash<2 * kSlot + kLogSectors * kSector, kSector>;

constexpr uint8_t kSecret[fh::kUnlockSecretBytes] = {
    0x5e, 0x11, 0xa3, 0x07, 0x9c, 0x42, 0xd8, 0x6b, 0x2f, 0x90, 0x14, 0xe7, 0x3a, 0xc5, 0x58, 0x01,
    0x7d, 0xb6, 0x29, 0xf4, 0x83, 0x0e, 0x61, 0x9a, 0xcc, 0x35, 0x72, 0x1b, 0xe0, 0x4f, 0x86, 0xd3};

fh::DeviceIdentity identity() {
  return fh::test::golden_glove_identity("FH-MCU rev A", "test", kSecret,
                                         fh::test::counter_random);
}

// golden/calibration.bin: a record as the host built it before records carried
// their own digest (the golden stays as it was; it is also the "old record").
std::vector<uint8_t> calibration_unsealed() {
  const std::vector<uint8_t> blob = read_golden("calibration.bin");
  const uint8_t* p = blob.data() + 8;
  const uint32_t n = get<uint32_t>(p);
  return std::vector<uint8_t>(p, p + n);
}

using fh::test::sealed;

std::vector<uint8_t> calibration_golden() { return sealed(calibration_unsealed()); }

// A sealed record with more fields after its others (protobuf keeps the last
// of a scalar field, so this changes just those), sealed again.
std::vector<uint8_t> appended(std::vector<uint8_t> rec, const std::vector<uint8_t>& bytes) {
  if (fh::record_trailer(rec.data(), rec.size()) == fh::RecordIntegrity::kVerified) {
    rec.resize(rec.size() - fh::kRecordTrailerBytes);
  }
  rec.insert(rec.end(), bytes.begin(), bytes.end());
  return sealed(rec);
}

// Send one command, decode the reply.
struct Link {
  fh::Device* device;
  uint8_t out[fh::kLinkMaxPayload];
  fiberhand_v1_Reply reply;

  const fiberhand_v1_Reply& send(const fiberhand_v1_Command& c) {
    static uint8_t buf[fh::kLinkMaxPayload];
    pb_ostream_t o = pb_ostream_from_buffer(buf, sizeof buf);
    EXPECT_TRUE(pb_encode(&o, fiberhand_v1_Command_fields, &c));
    const size_t n = device->handle(buf, o.bytes_written, out, sizeof out);
    EXPECT_GT(n, 0U);
    reply = fiberhand_v1_Reply{};
    pb_istream_t in = pb_istream_from_buffer(out, n);
    EXPECT_TRUE(pb_decode(&in, fiberhand_v1_Reply_fields, &reply));
    return reply;
  }
};

fiberhand_v1_Command command(uint32_t id, pb_size_t which) {
  fiberhand_v1_Command c = fiberhand_v1_Command_init_zero;
  c.id = id;
  c.which_kind = which;
  return c;
}

// The station's side of the unlock (the response from the device's own
// unlock_response: tests/test_unlock.cpp holds that to RFC 4231's vectors).
fiberhand_v1_ErrorCode unlock(Link* link, const uint8_t (&secret)[fh::kUnlockSecretBytes],
                              const fh::DeviceIdentity& id = identity()) {
  const fiberhand_v1_Reply& ch = link->send(command(20, fiberhand_v1_Command_get_challenge_tag));
  if (ch.error != fiberhand_v1_ErrorCode_ERROR_NONE) return ch.error;
  EXPECT_EQ(ch.kind.challenge.nonce.size, fh::kChallengeBytes);
  uint8_t nonce[fh::kChallengeBytes];
  std::memcpy(nonce, ch.kind.challenge.nonce.bytes, sizeof nonce);
  fiberhand_v1_Command u = command(21, fiberhand_v1_Command_unlock_tag);
  u.kind.unlock.response.size = fh::kDigestBytes;
  uint8_t response[fh::kDigestBytes];
  fh::unlock_response(secret, id.glove_id, nonce, response);
  std::memcpy(u.kind.unlock.response.bytes, response, sizeof response);
  return link->send(u).error;
}

// Write a record in 1 KiB chunks; returns the commit's reply error.
fiberhand_v1_ErrorCode write_record(Link* link, const std::vector<uint8_t>& rec, uint32_t crc) {
  fiberhand_v1_Command c = command(10, fiberhand_v1_Command_write_calibration_tag);
  c.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_begin_tag;
  c.kind.write_calibration.step.begin.length = static_cast<uint32_t>(rec.size());
  c.kind.write_calibration.step.begin.crc32 = crc;
  EXPECT_EQ(link->send(c).error, fiberhand_v1_ErrorCode_ERROR_NONE);
  for (size_t at = 0; at < rec.size(); at += fh::kMaxChunkBytes) {
    const size_t k = rec.size() - at < fh::kMaxChunkBytes ? rec.size() - at : fh::kMaxChunkBytes;
    c.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_chunk_tag;
    c.kind.write_calibration.step.chunk.offset = static_cast<uint32_t>(at);
    c.kind.write_calibration.step.chunk.data.size = static_cast<pb_size_t>(k);
    std::memcpy(c.kind.write_calibration.step.chunk.data.bytes, rec.data() + at, k);
    EXPECT_EQ(link->send(c).error, fiberhand_v1_ErrorCode_ERROR_NONE);
    EXPECT_EQ(link->reply.kind.write.received, at + k);
  }
  c.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_commit_tag;
  return link->send(c).error;
}

// One frame of shape.bin's wavelengths (five digit records) as the wire sends it.
void read_frame(const uint8_t** p, fiberhand_v1_DeviceWavelengthFrame* w) {
  w->present = 0x1F;
  w->shift_q8_count = 390;
  w->valid_bits.size = 49;
  for (int d = 0; d < fh::kDigits; ++d) {
    get<uint8_t>(*p);
    for (int i = 0; i < 78; ++i) w->shift_q8[78 * d + i] = get<int32_t>(*p) - fh::gen::kNominal[i % 26];
    for (int i = 0; i < 78; ++i) {
      const int at = 78 * d + i;
      if (get<uint8_t>(*p) != 0) w->valid_bits.bytes[at / 8] |= static_cast<uint8_t>(1U << (at % 8));
    }
    *p += 8 * 26 * 3 + 26;
  }
}

TEST(Device, InfoCalibrationWriteRebootAndReplay) {
  auto flash = std::make_unique<DeviceFlash>();
  auto device = std::make_unique<fh::Device>(flash.get(), kSlot, identity());
  EXPECT_EQ(device->boot(), fh::StoreStatus::kEmpty);
  auto link = std::make_unique<Link>();
  link->device = device.get();

  const fiberhand_v1_Reply& info = link->send(command(1, fiberhand_v1_Command_get_info_tag));
  EXPECT_EQ(info.id, 1U);
  EXPECT_EQ(info.which_kind, fiberhand_v1_Reply_info_tag);
  EXPECT_STREQ(info.kind.info.firmware_version, "test");  // the identity's, as given
  EXPECT_STREQ(info.kind.info.build_id, "test");
  EXPECT_EQ(info.kind.info.link_max_payload, fh::kLinkMaxPayload);

  fiberhand_v1_Command inject = command(2, fiberhand_v1_Command_inject_tag);
  EXPECT_EQ(link->send(inject).error, fiberhand_v1_ErrorCode_ERROR_NO_CALIBRATION);

  const std::vector<uint8_t> rec = calibration_golden();
  ASSERT_EQ(unlock(link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_NONE);
  EXPECT_EQ(write_record(link.get(), rec, fh::crc32(rec.data(), rec.size())),
            fiberhand_v1_ErrorCode_ERROR_NONE);
  EXPECT_EQ(link->reply.kind.write.sequence, 1U);
  EXPECT_TRUE(device->calibrated());

  // A reboot keeps it; read-back returns the same bytes.
  device = std::make_unique<fh::Device>(flash.get(), kSlot, identity());
  link->device = device.get();
  ASSERT_EQ(device->boot(), fh::StoreStatus::kOk);
  std::vector<uint8_t> back;
  fiberhand_v1_Command rc = command(3, fiberhand_v1_Command_read_calibration_tag);
  for (uint32_t at = 0; at < rec.size(); at += 1024) {
    rc.kind.read_calibration.offset = at;
    rc.kind.read_calibration.length = 1024;
    const fiberhand_v1_Reply& r = link->send(rc);
    ASSERT_EQ(r.error, fiberhand_v1_ErrorCode_ERROR_NONE);
    back.insert(back.end(), r.kind.calibration.data.bytes,
                r.kind.calibration.data.bytes + r.kind.calibration.data.size);
  }
  EXPECT_EQ(back, rec);

  // Replay real frames (shape.bin's wavelengths) and get solved poses back.
  const std::vector<uint8_t> blob = read_golden("shape.bin");
  const uint8_t* p = blob.data() + 6;
  const int records = get<uint16_t>(p);
  int solved = 0;
  for (int f = 0; f + fh::kDigits <= records && f < 100; f += fh::kDigits) {
    fiberhand_v1_DeviceWavelengthFrame& w = inject.kind.inject;
    w = fiberhand_v1_DeviceWavelengthFrame{};
    w.t_ns = static_cast<int64_t>(f / fh::kDigits) * 16'666'667;
    read_frame(&p, &w);
    const fiberhand_v1_Reply& r = link->send(inject);
    ASSERT_EQ(r.error, fiberhand_v1_ErrorCode_ERROR_NONE);
    ASSERT_EQ(r.which_kind, fiberhand_v1_Reply_pose_tag);
    EXPECT_EQ(r.kind.pose.theta_count, 28);
    solved += r.kind.pose.solved ? 1 : 0;
  }
  EXPECT_EQ(solved, 20);
  const fiberhand_v1_Reply& counters = link->send(command(4, fiberhand_v1_Command_get_counters_tag));
  EXPECT_EQ(counters.kind.counters.frames_solved, 20U);
}

TEST(Device, BadCommandsAndBadCalibrationsAreRefusedAndChangeNothing) {
  auto flash = std::make_unique<DeviceFlash>();
  auto device = std::make_unique<fh::Device>(flash.get(), kSlot, identity());
  device->boot();
  auto link = std::make_unique<Link>();
  link->device = device.get();
  const std::vector<uint8_t> rec = calibration_golden();
  ASSERT_EQ(unlock(link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_NONE);
  ASSERT_EQ(write_record(link.get(), rec, fh::crc32(rec.data(), rec.size())),
            fiberhand_v1_ErrorCode_ERROR_NONE);
  // Garbage bytes are not a command.
  uint8_t junk[64];
  for (size_t i = 0; i < sizeof junk; ++i) junk[i] = static_cast<uint8_t>(i * 37 + 11);
  const size_t n = device->handle(junk, sizeof junk, link->out, sizeof link->out);
  ASSERT_GT(n, 0U);
  fiberhand_v1_Reply r = fiberhand_v1_Reply_init_zero;
  pb_istream_t in = pb_istream_from_buffer(link->out, n);
  ASSERT_TRUE(pb_decode(&in, fiberhand_v1_Reply_fields, &r));
  EXPECT_EQ(r.error, fiberhand_v1_ErrorCode_ERROR_MALFORMED);
  EXPECT_EQ(link->send(command(5, 0)).error, fiberhand_v1_ErrorCode_ERROR_UNKNOWN_COMMAND);
  // Id 0 is reserved: its reply could be all defaults, zero bytes (found by fuzz_device_command).
  EXPECT_EQ(link->send(command(0, fiberhand_v1_Command_reset_tag)).error,
            fiberhand_v1_ErrorCode_ERROR_MALFORMED);
  EXPECT_STREQ(link->reply.message, "command id 0 is reserved");
  // A wrong CRC, a corrupted record, a corrupted table sealed again, a record
  // without its digest and another glove's record: refused, old record kept.
  EXPECT_EQ(write_record(link.get(), rec, 0x12345678U), fiberhand_v1_ErrorCode_ERROR_CALIBRATION_INVALID);
  std::vector<uint8_t> bad = rec;
  bad[bad.size() / 2] ^= 0x01;
  EXPECT_EQ(write_record(link.get(), bad, fh::crc32(bad.data(), bad.size())),
            fiberhand_v1_ErrorCode_ERROR_INTEGRITY);
  EXPECT_STREQ(link->reply.message, "record digest does not match its bytes");
  std::vector<uint8_t> bad_table = calibration_unsealed();
  bad_table[bad_table.size() / 2] ^= 0x01;
  bad_table = sealed(bad_table);
  EXPECT_EQ(write_record(link.get(), bad_table, fh::crc32(bad_table.data(), bad_table.size())),
            fiberhand_v1_ErrorCode_ERROR_CALIBRATION_INVALID);
  const std::vector<uint8_t> old = calibration_unsealed();
  EXPECT_EQ(write_record(link.get(), old, fh::crc32(old.data(), old.size())),
            fiberhand_v1_ErrorCode_ERROR_INTEGRITY);
  EXPECT_STREQ(link->reply.message, "calibration record has no digest");
  fh::DeviceIdentity other = identity();
  other.glove_id[9] = '7';
  auto device2 = std::make_unique<fh::Device>(flash.get(), kSlot, other);
  EXPECT_EQ(device2->boot(), fh::StoreStatus::kEmpty);  // the record is the other glove's
  link->device = device2.get();
  ASSERT_EQ(unlock(link.get(), kSecret, other), fiberhand_v1_ErrorCode_ERROR_NONE);
  EXPECT_EQ(write_record(link.get(), rec, fh::crc32(rec.data(), rec.size())),
            fiberhand_v1_ErrorCode_ERROR_FOREIGN_GLOVE);
  // The first device still boots with its record, sequence 1.
  auto device3 = std::make_unique<fh::Device>(flash.get(), kSlot, identity());
  ASSERT_EQ(device3->boot(), fh::StoreStatus::kOk);
  link->device = device3.get();
  fiberhand_v1_Command rc = command(6, fiberhand_v1_Command_read_calibration_tag);
  rc.kind.read_calibration.length = 16;
  EXPECT_EQ(link->send(rc).kind.calibration.sequence, 1U);
  // A chunk out of order.
  fiberhand_v1_Command c = command(7, fiberhand_v1_Command_write_calibration_tag);
  c.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_chunk_tag;
  c.kind.write_calibration.step.chunk.offset = 100;
  EXPECT_EQ(link->send(c).error, fiberhand_v1_ErrorCode_ERROR_CHUNK_OUT_OF_ORDER);
  EXPECT_GT(device3->stats().commands_refused, 0U);
}

}  // namespace

namespace {

// Protobuf keeps the last of a repeated scalar field, so appending a field
// to a record changes just that field (here: one varint or one message).
std::vector<uint8_t> with_field(const std::vector<uint8_t>& rec,
                                std::initializer_list<uint8_t> bytes) {
  return appended(rec, std::vector<uint8_t>(bytes));
}

std::vector<uint8_t> varint(uint64_t v) {
  std::vector<uint8_t> out;
  do {
    out.push_back(static_cast<uint8_t>((v & 0x7FU) | (v > 0x7FU ? 0x80U : 0U)));
    v >>= 7;
  } while (v != 0);
  return out;
}

struct Bench {
  std::unique_ptr<DeviceFlash> flash = std::make_unique<DeviceFlash>();
  std::unique_ptr<fh::Device> device;
  std::unique_ptr<Link> link = std::make_unique<Link>();
  explicit Bench(const fh::DeviceIdentity& id = identity()) {
    device = std::make_unique<fh::Device>(flash.get(), kSlot, id);
    device->boot();
    link->device = device.get();
  }
  uint32_t sequence() {
    fiberhand_v1_Command rc = command(next_id++, fiberhand_v1_Command_read_calibration_tag);
    rc.kind.read_calibration.length = 4;
    return link->send(rc).kind.calibration.sequence;
  }
  uint32_t next_id = 100;
};

fiberhand_v1_ErrorCode write(Bench* b, const std::vector<uint8_t>& rec) {
  return write_record(b->link.get(), rec, fh::crc32(rec.data(), rec.size()));
}

}  // namespace

TEST(DeviceUnlock, FactoryDataNeedsTheStationUserDataDoesNot) {
  Bench b;
  const std::vector<uint8_t> rec = calibration_golden();
  // A fresh device: the first calibration is factory data.
  EXPECT_EQ(write(&b, rec), fiberhand_v1_ErrorCode_ERROR_LOCKED);
  EXPECT_FALSE(b.device->calibrated());
  ASSERT_EQ(unlock(b.link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_NONE);
  ASSERT_EQ(write(&b, rec), fiberhand_v1_ErrorCode_ERROR_NONE);
  EXPECT_EQ(b.sequence(), 1U);

  // User level (a new hand length) without an unlock: accepted.
  std::vector<uint8_t> hand = varint(uint64_t{190} << 17);  // zigzag(190 mm Q15.16)
  hand.insert(hand.begin(), 0x38);  // field 7, varint
  const std::vector<uint8_t> user = appended(rec, hand);
  EXPECT_EQ(write(&b, user), fiberhand_v1_ErrorCode_ERROR_NONE);
  EXPECT_EQ(b.sequence(), 2U);

  // Factory level without an unlock: handedness, alignment provenance. Refused, record kept.
  const std::vector<uint8_t> left = with_field(rec, {0x18, 0x02});
  const std::vector<uint8_t> provenance = with_field(rec, {0x4A, 0x03, 0x2A, 0x01, 'x'});
  EXPECT_EQ(write(&b, left), fiberhand_v1_ErrorCode_ERROR_LOCKED);
  EXPECT_EQ(write(&b, provenance), fiberhand_v1_ErrorCode_ERROR_LOCKED);
  EXPECT_EQ(b.sequence(), 2U);
  // Unlocked, it goes through; the unlock is spent by that commit.
  ASSERT_EQ(unlock(b.link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_NONE);
  EXPECT_EQ(write(&b, provenance), fiberhand_v1_ErrorCode_ERROR_NONE);
  EXPECT_EQ(write(&b, left), fiberhand_v1_ErrorCode_ERROR_LOCKED);
  // A reset relocks too.
  ASSERT_EQ(unlock(b.link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_NONE);
  b.link->send(command(30, fiberhand_v1_Command_reset_tag));
  EXPECT_EQ(write(&b, left), fiberhand_v1_ErrorCode_ERROR_LOCKED);
  EXPECT_EQ(b.sequence(), 3U);
}

TEST(DeviceUnlock, WrongReplayedAndUnprovisionedUnlocksFail) {
  Bench b;
  uint8_t wrong[fh::kUnlockSecretBytes];
  std::memcpy(wrong, kSecret, sizeof wrong);
  wrong[31] ^= 0x80;
  EXPECT_EQ(unlock(b.link.get(), wrong), fiberhand_v1_ErrorCode_ERROR_UNLOCK_FAILED);
  // An answer without a challenge (a replay of an earlier exchange): refused.
  fiberhand_v1_Command u = command(40, fiberhand_v1_Command_unlock_tag);
  u.kind.unlock.response.size = fh::kDigestBytes;
  EXPECT_EQ(b.link->send(u).error, fiberhand_v1_ErrorCode_ERROR_UNLOCK_FAILED);
  EXPECT_NE(std::strstr(b.link->reply.message, "no challenge"), nullptr);
  // Each challenge is fresh, so a sniffed response is worthless.
  const fiberhand_v1_Reply& c1 = b.link->send(command(41, fiberhand_v1_Command_get_challenge_tag));
  std::vector<uint8_t> n1(c1.kind.challenge.nonce.bytes, c1.kind.challenge.nonce.bytes + 32);
  const fiberhand_v1_Reply& c2 = b.link->send(command(42, fiberhand_v1_Command_get_challenge_tag));
  std::vector<uint8_t> n2(c2.kind.challenge.nonce.bytes, c2.kind.challenge.nonce.bytes + 32);
  EXPECT_NE(n1, n2);
  uint8_t old_answer[fh::kDigestBytes];
  uint8_t nonce1[fh::kChallengeBytes];
  std::memcpy(nonce1, n1.data(), sizeof nonce1);
  fh::unlock_response(kSecret, identity().glove_id, nonce1, old_answer);
  std::memcpy(u.kind.unlock.response.bytes, old_answer, sizeof old_answer);
  u.id = 43;
  EXPECT_EQ(b.link->send(u).error, fiberhand_v1_ErrorCode_ERROR_UNLOCK_FAILED);
  // After kMaxUnlockFailures wrong answers, no more challenges until a restart.
  for (int i = 0; i < 3; ++i) unlock(b.link.get(), wrong);
  const fiberhand_v1_Reply& k = b.link->send(command(44, fiberhand_v1_Command_get_counters_tag));
  EXPECT_EQ(k.kind.counters.unlock_failures, fh::kMaxUnlockFailures);
  EXPECT_EQ(unlock(b.link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_LOCKED);
  // A device never provisioned with a secret cannot be unlocked at all.
  fh::DeviceIdentity bare = identity();
  bare.unlock_secret = nullptr;
  Bench nb(bare);
  EXPECT_EQ(unlock(nb.link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_UNLOCK_FAILED);
  EXPECT_NE(std::strstr(nb.link->reply.message, "no unlock secret"), nullptr);
}

TEST(Device, RetriesAreAnsweredOnceStreamingEqualsInjectAndBadFramesAreRefused) {
  Bench a;
  Bench s;
  const std::vector<uint8_t> rec = calibration_golden();
  for (Bench* b : {&a, &s}) {
    ASSERT_EQ(unlock(b->link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_NONE);
    ASSERT_EQ(write(b, rec), fiberhand_v1_ErrorCode_ERROR_NONE);
  }
  // A streamed frame before the stream is on: refused, no pose.
  const std::vector<uint8_t> blob = read_golden("shape.bin");
  const uint8_t* p = blob.data() + 6;
  get<uint16_t>(p);
  static fiberhand_v1_DeviceWavelengthFrame w;
  static uint8_t msg[fh::kLinkMaxPayload];
  static uint8_t pose[fh::kLinkMaxPayload];
  const auto encode = [](const fiberhand_v1_DeviceWavelengthFrame& f) {
    pb_ostream_t o = pb_ostream_from_buffer(msg, sizeof msg);
    EXPECT_TRUE(pb_encode(&o, fiberhand_v1_DeviceWavelengthFrame_fields, &f));
    return o.bytes_written;
  };
  w = fiberhand_v1_DeviceWavelengthFrame{};
  read_frame(&p, &w);
  EXPECT_EQ(s.device->stream_frame(msg, encode(w), pose, sizeof pose), 0U);
  fiberhand_v1_Command on = command(50, fiberhand_v1_Command_stream_tag);
  on.kind.stream.on = true;
  ASSERT_EQ(s.link->send(on).error, fiberhand_v1_ErrorCode_ERROR_NONE);
  EXPECT_TRUE(s.device->streaming());

  fiberhand_v1_Command inject = command(60, fiberhand_v1_Command_inject_tag);
  for (int f = 0; f < 4; ++f) {
    if (f > 0) {
      w = fiberhand_v1_DeviceWavelengthFrame{};
      read_frame(&p, &w);
    }
    w.t_ns = int64_t{f} * 16'666'667;
    inject.id = static_cast<uint32_t>(60 + f);
    inject.kind.inject = w;
    const fiberhand_v1_Reply r1 = a.link->send(inject);
    ASSERT_EQ(r1.error, fiberhand_v1_ErrorCode_ERROR_NONE);
    // The same command again (a lost reply's retry): the same answer, not a second solve.
    const fiberhand_v1_Reply r2 = a.link->send(inject);
    const size_t streamed = s.device->stream_frame(msg, encode(w), pose, sizeof pose);
    ASSERT_GT(streamed, 0U);
    fiberhand_v1_PoseFrame ps = fiberhand_v1_PoseFrame_init_zero;
    pb_istream_t in = pb_istream_from_buffer(pose, streamed);
    ASSERT_TRUE(pb_decode(&in, fiberhand_v1_PoseFrame_fields, &ps));
    for (int q = 0; q < 28; ++q) {
      EXPECT_EQ(r2.kind.pose.theta[q], r1.kind.pose.theta[q]);
      EXPECT_EQ(ps.theta[q], r1.kind.pose.theta[q]) << "frame " << f << " theta " << q;
    }
  }
  const fiberhand_v1_Reply& k = a.link->send(command(70, fiberhand_v1_Command_get_counters_tag));
  EXPECT_EQ(k.kind.counters.commands_repeated, 4U);
  EXPECT_EQ(k.kind.counters.frames_solved, 4U);
  EXPECT_EQ(s.device->stats().frames_streamed, 4U);

  // Out-of-range fields: too few peaks, a shift beyond the wire's bound.
  inject.id = 80;
  inject.kind.inject.shift_q8_count = 389;
  EXPECT_EQ(a.link->send(inject).error, fiberhand_v1_ErrorCode_ERROR_MALFORMED);
  inject.id = 81;
  inject.kind.inject.shift_q8_count = 390;
  inject.kind.inject.shift_q8[7] = (1 << 28) + 1;
  EXPECT_EQ(a.link->send(inject).error, fiberhand_v1_ErrorCode_ERROR_MALFORMED);
  inject.id = 82;
  inject.kind.inject.shift_q8[7] = 0;
  inject.kind.inject.valid_bits.size = 48;
  EXPECT_EQ(a.link->send(inject).error, fiberhand_v1_ErrorCode_ERROR_MALFORMED);
  const uint8_t junk[5] = {0xFF, 0xFF, 0xFF, 0xFF, 0xFF};
  EXPECT_EQ(s.device->stream_frame(junk, sizeof junk, pose, sizeof pose), 0U);
  EXPECT_EQ(s.device->stats().stream_frames_refused, 2U);
}

// --- identity, calibration state, the event log, counters since boot.
namespace {

std::vector<uint8_t> sha256_of(const std::vector<uint8_t>& data) {
  fh::Sha256 h;  // mbedtls; held to RFC 4231 and hashlib in test_unlock.cpp
  h.update(data.data(), data.size());
  uint8_t d[fh::kDigestBytes];
  h.finish(d);
  return std::vector<uint8_t>(d, d + sizeof d);
}

template <typename Bytes>  // a nanopb bytes field
std::vector<uint8_t> bytes_of(const Bytes& a) {
  return std::vector<uint8_t>(a.bytes, a.bytes + a.size);
}

fiberhand_v1_DeviceInfo info_of(Bench* b) {
  const fiberhand_v1_Reply& r = b->link->send(command(b->next_id++, fiberhand_v1_Command_get_info_tag));
  EXPECT_EQ(r.which_kind, fiberhand_v1_Reply_info_tag);
  return r.kind.info;
}

// The whole log, page by page as a host reads it; pages counts the replies.
std::vector<fiberhand_v1_DeviceEvent> read_log(Link* link, uint32_t* next_id, int* pages = nullptr,
                                               fiberhand_v1_EventLog* meta = nullptr) {
  std::vector<fiberhand_v1_DeviceEvent> out;
  uint32_t from = 0;
  for (int page = 0; page < 100; ++page) {
    fiberhand_v1_Command c = command((*next_id)++, fiberhand_v1_Command_get_log_tag);
    c.kind.get_log.from_sequence = from;
    const fiberhand_v1_Reply& r = link->send(c);
    EXPECT_EQ(r.error, fiberhand_v1_ErrorCode_ERROR_NONE);
    EXPECT_EQ(r.which_kind, fiberhand_v1_Reply_log_tag);
    const fiberhand_v1_EventLog& log = r.kind.log;
    if (meta != nullptr) *meta = log;
    if (pages != nullptr) *pages = page + 1;
    EXPECT_LE(log.events_count, fh::kLogPage);
    for (pb_size_t i = 0; i < log.events_count; ++i) {
      EXPECT_GE(log.events[i].sequence, from);
      if (!out.empty()) {
        EXPECT_EQ(log.events[i].sequence, out.back().sequence + 1);
      }
      out.push_back(log.events[i]);
    }
    if (log.events_count == 0) break;
    from = log.events[log.events_count - 1].sequence + 1;
    if (from >= log.next_sequence) break;
  }
  return out;
}

}  // namespace

TEST(DeviceIdentity, InfoSaysWhetherACalibrationIsLoadedItsSequenceSizeAndDigest) {
  Bench b;
  fiberhand_v1_DeviceInfo info = info_of(&b);
  EXPECT_EQ(info.calibration_state, fiberhand_v1_CalibrationState_CALIBRATION_STATE_EMPTY);
  EXPECT_EQ(info.calibration_sequence, 0U);
  EXPECT_EQ(info.calibration_bytes, 0U);
  EXPECT_EQ(info.calibration_sha256.size, 0U);
  EXPECT_EQ(info.factory_sha256.size, 0U);
  EXPECT_EQ(info.boot, 1U);

  const std::vector<uint8_t> rec = calibration_golden();
  ASSERT_EQ(unlock(b.link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_NONE);
  ASSERT_EQ(write(&b, rec), fiberhand_v1_ErrorCode_ERROR_NONE);
  info = info_of(&b);
  EXPECT_EQ(info.calibration_state, fiberhand_v1_CalibrationState_CALIBRATION_STATE_LOADED);
  EXPECT_EQ(info.calibration_sequence, 1U);
  EXPECT_EQ(info.calibration_bytes, rec.size());
  EXPECT_EQ(bytes_of(info.calibration_sha256),
            sha256_of(rec));
  // The factory digest is parse_calibration's.
  fh::Calibration cal{};
  fh::TableStatus ts = fh::TableStatus::kOk;
  ASSERT_EQ(fh::parse_calibration(rec.data(), rec.size(), identity().glove_id, &cal, &ts),
            fh::CalibrationStatus::kOk);
  ASSERT_EQ(info.factory_sha256.size, fh::kFactoryDigestBytes);
  EXPECT_EQ(std::memcmp(info.factory_sha256.bytes, cal.factory_digest, fh::kFactoryDigestBytes), 0);

  // A refused write changes none of it; a user-level rewrite moves sequence and digest.
  std::vector<uint8_t> bad = rec;
  bad[bad.size() / 3] ^= 0x40;
  EXPECT_NE(write(&b, bad), fiberhand_v1_ErrorCode_ERROR_NONE);
  EXPECT_EQ(info_of(&b).calibration_sequence, 1U);
  std::vector<uint8_t> hand{0x38};  // a new hand length: 190 mm (zigzag Q15.16)
  for (uint8_t v : varint(uint64_t{190} << 17)) hand.push_back(v);
  const std::vector<uint8_t> user = appended(rec, hand);
  ASSERT_EQ(write(&b, user), fiberhand_v1_ErrorCode_ERROR_NONE);
  info = info_of(&b);
  EXPECT_EQ(info.calibration_sequence, 2U);
  EXPECT_EQ(info.calibration_bytes, user.size());
  EXPECT_EQ(bytes_of(info.calibration_sha256),
            sha256_of(user));
  EXPECT_EQ(std::memcmp(info.factory_sha256.bytes, cal.factory_digest, fh::kFactoryDigestBytes), 0);

  // A reboot: the same record, the next boot.
  auto device = std::make_unique<fh::Device>(b.flash.get(), kSlot, identity());
  ASSERT_EQ(device->boot(), fh::StoreStatus::kOk);
  b.link->device = device.get();
  info = info_of(&b);
  EXPECT_EQ(info.calibration_state, fiberhand_v1_CalibrationState_CALIBRATION_STATE_LOADED);
  EXPECT_EQ(info.calibration_sequence, 2U);
  EXPECT_EQ(info.boot, 2U);
  b.link->device = b.device.get();
}

TEST(DeviceIdentity, AStoredRecordThisFirmwareRefusesIsUnusableAndSaysWhy) {
  auto flash = std::make_unique<DeviceFlash>();
  std::vector<uint8_t> rec = calibration_unsealed();
  rec[0] ^= 0xFF;  // no longer a CalibrationRecord; the store itself holds it intact
  rec = sealed(rec);  // (sealed: the decode, not the digest, refuses it)
  {
    fh::CalibrationStore store(flash.get(), kSlot, identity().glove_id);
    ASSERT_EQ(store.mount(), fh::StoreStatus::kEmpty);
    ASSERT_EQ(store.write(rec.data(), rec.size()), fh::StoreStatus::kOk);
  }
  auto device = std::make_unique<fh::Device>(flash.get(), kSlot, identity());
  EXPECT_EQ(device->boot(), fh::StoreStatus::kVerifyFailed);
  EXPECT_FALSE(device->calibrated());
  Link link{device.get(), {}, {}};
  const fiberhand_v1_Reply& r = link.send(command(1, fiberhand_v1_Command_get_info_tag));
  const fiberhand_v1_DeviceInfo& info = r.kind.info;
  EXPECT_EQ(info.calibration_state, fiberhand_v1_CalibrationState_CALIBRATION_STATE_UNUSABLE);
  EXPECT_EQ(info.calibration_sequence, 1U);
  EXPECT_EQ(info.calibration_bytes, rec.size());
  EXPECT_EQ(bytes_of(info.calibration_sha256),
            sha256_of(rec));
  EXPECT_EQ(info.factory_sha256.size, 0U);
  uint32_t id = 2;
  const std::vector<fiberhand_v1_DeviceEvent> events = read_log(&link, &id);
  ASSERT_EQ(events.size(), 1U);
  EXPECT_EQ(events[0].kind, fiberhand_v1_EventKind_EVENT_BOOT);
  EXPECT_EQ(events[0].calibration_state, fiberhand_v1_CalibrationState_CALIBRATION_STATE_UNUSABLE);
  EXPECT_STREQ(events[0].message, "stored calibration unusable: not a calibration record");
}

TEST(DeviceLog, BootWritesRefusalsUnlocksAndResetsAreLoggedInOrderAcrossReboots) {
  Bench b;
  fh::test::test_uptime() = 1234;
  const std::vector<uint8_t> rec = calibration_golden();
  EXPECT_EQ(write(&b, rec), fiberhand_v1_ErrorCode_ERROR_LOCKED);  // 2: refused, locked
  uint8_t wrong[fh::kUnlockSecretBytes];
  std::memcpy(wrong, kSecret, sizeof wrong);
  wrong[0] ^= 1;
  EXPECT_EQ(unlock(b.link.get(), wrong), fiberhand_v1_ErrorCode_ERROR_UNLOCK_FAILED);  // 3
  ASSERT_EQ(unlock(b.link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_NONE);  // 4
  fh::test::test_uptime() = (uint64_t{1} << 33) + 5;  // past 32 bits of milliseconds
  ASSERT_EQ(write(&b, rec), fiberhand_v1_ErrorCode_ERROR_NONE);  // 5: written
  EXPECT_EQ(write_record(b.link.get(), rec, 0x12345678U),
            fiberhand_v1_ErrorCode_ERROR_CALIBRATION_INVALID);  // 6: CRC refused
  b.link->send(command(b.next_id++, fiberhand_v1_Command_reset_tag));  // 7
  // Protocol slips that are not write attempts or unlock attempts: not logged.
  fiberhand_v1_Command u = command(b.next_id++, fiberhand_v1_Command_unlock_tag);
  EXPECT_EQ(b.link->send(u).error, fiberhand_v1_ErrorCode_ERROR_UNLOCK_FAILED);
  fiberhand_v1_Command chunk = command(b.next_id++, fiberhand_v1_Command_write_calibration_tag);
  chunk.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_chunk_tag;
  EXPECT_EQ(b.link->send(chunk).error, fiberhand_v1_ErrorCode_ERROR_CHUNK_OUT_OF_ORDER);
  // A begin with a size out of range is a refused write: 8.
  fiberhand_v1_Command begin = command(b.next_id++, fiberhand_v1_Command_write_calibration_tag);
  begin.kind.write_calibration.which_step = fiberhand_v1_WriteCalibration_begin_tag;
  begin.kind.write_calibration.step.begin.length = 1U << 20;
  EXPECT_EQ(b.link->send(begin).error, fiberhand_v1_ErrorCode_ERROR_MALFORMED);

  int pages = 0;
  fiberhand_v1_EventLog meta{};
  std::vector<fiberhand_v1_DeviceEvent> ev = read_log(b.link.get(), &b.next_id, &pages, &meta);
  ASSERT_EQ(ev.size(), 8U);
  EXPECT_EQ(pages, 1);
  EXPECT_TRUE(meta.persistent);
  EXPECT_EQ(meta.capacity, (kLogSectors - 1) * (kSector / fh::kLogRecordBytes));
  EXPECT_EQ(meta.first_sequence, 1U);
  EXPECT_EQ(meta.next_sequence, 9U);
  for (size_t i = 0; i < ev.size(); ++i) {
    EXPECT_EQ(ev[i].sequence, i + 1);
    EXPECT_EQ(ev[i].boot, 1U);
    EXPECT_NE(ev[i].message[0], '\0');
  }
  EXPECT_EQ(ev[0].kind, fiberhand_v1_EventKind_EVENT_BOOT);
  EXPECT_EQ(ev[0].calibration_state, fiberhand_v1_CalibrationState_CALIBRATION_STATE_EMPTY);
  EXPECT_EQ(ev[0].uptime_ms, 0U);
  EXPECT_EQ(ev[1].kind, fiberhand_v1_EventKind_EVENT_CALIBRATION_REFUSED);
  EXPECT_EQ(ev[1].error, fiberhand_v1_ErrorCode_ERROR_LOCKED);
  EXPECT_EQ(ev[1].uptime_ms, 1234U);
  EXPECT_STREQ(ev[1].message, "factory calibration is write-protected: unlock with the station key");
  EXPECT_EQ(ev[2].kind, fiberhand_v1_EventKind_EVENT_UNLOCK_FAILED);
  EXPECT_EQ(ev[2].unlock_failures, 1U);
  EXPECT_EQ(ev[3].kind, fiberhand_v1_EventKind_EVENT_UNLOCKED);
  EXPECT_EQ(ev[4].kind, fiberhand_v1_EventKind_EVENT_CALIBRATION_WRITTEN);
  EXPECT_EQ(ev[4].calibration_sequence, 1U);
  EXPECT_EQ(ev[4].calibration_bytes, rec.size());
  EXPECT_EQ(ev[4].uptime_ms, (uint64_t{1} << 33) + 5);
  const std::vector<uint8_t> digest = sha256_of(rec);
  EXPECT_EQ(bytes_of(ev[4].calibration_sha256_prefix),
            std::vector<uint8_t>(digest.begin(), digest.begin() + 16));
  EXPECT_EQ(ev[5].kind, fiberhand_v1_EventKind_EVENT_CALIBRATION_REFUSED);
  EXPECT_EQ(ev[5].error, fiberhand_v1_ErrorCode_ERROR_CALIBRATION_INVALID);
  EXPECT_STREQ(ev[5].message, "calibration CRC mismatch");
  EXPECT_EQ(bytes_of(ev[5].calibration_sha256_prefix),
            std::vector<uint8_t>(digest.begin(), digest.begin() + 16));
  EXPECT_EQ(ev[6].kind, fiberhand_v1_EventKind_EVENT_RESET);
  EXPECT_EQ(ev[7].kind, fiberhand_v1_EventKind_EVENT_CALIBRATION_REFUSED);
  EXPECT_EQ(ev[7].error, fiberhand_v1_ErrorCode_ERROR_MALFORMED);
  EXPECT_EQ(ev[7].calibration_bytes, 1U << 20);
  EXPECT_EQ(ev[7].calibration_sha256_prefix.size, 0U);

  // Reboots: each adds a boot event; the log pages over several replies.
  for (int k = 0; k < 12; ++k) {
    auto again = std::make_unique<fh::Device>(b.flash.get(), kSlot, identity());
    ASSERT_EQ(again->boot(), fh::StoreStatus::kOk);
    b.device = std::move(again);
    b.link->device = b.device.get();
  }
  ev = read_log(b.link.get(), &b.next_id, &pages, &meta);
  ASSERT_EQ(ev.size(), 20U);
  EXPECT_EQ(pages, 3);
  EXPECT_EQ(ev.back().kind, fiberhand_v1_EventKind_EVENT_BOOT);
  EXPECT_EQ(ev.back().boot, 13U);
  EXPECT_EQ(ev.back().calibration_state, fiberhand_v1_CalibrationState_CALIBRATION_STATE_LOADED);
  EXPECT_EQ(ev.back().calibration_sequence, 1U);
  EXPECT_STREQ(ev.back().message, "calibration loaded (digest verified)");
  EXPECT_EQ(info_of(&b).boot, 13U);
  fh::test::test_uptime() = 0;
}

TEST(DeviceCounters, CountersRunSinceBootAcrossCalibrationCommits) {
  Bench b;
  const std::vector<uint8_t> rec = calibration_golden();
  ASSERT_EQ(unlock(b.link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_NONE);
  ASSERT_EQ(write(&b, rec), fiberhand_v1_ErrorCode_ERROR_NONE);
  const std::vector<uint8_t> blob = read_golden("shape.bin");
  const uint8_t* p = blob.data() + 6;
  get<uint16_t>(p);
  fiberhand_v1_Command inject = command(0, fiberhand_v1_Command_inject_tag);
  auto frames = [&](int n, int64_t t0) {
    for (int f = 0; f < n; ++f) {
      inject.id = b.next_id++;
      inject.kind.inject = fiberhand_v1_DeviceWavelengthFrame{};
      read_frame(&p, &inject.kind.inject);
      inject.kind.inject.t_ns = (t0 + f) * 16'666'667;
      ASSERT_EQ(b.link->send(inject).error, fiberhand_v1_ErrorCode_ERROR_NONE);
    }
  };
  frames(3, 0);
  // A new wearer (user part only): the commit replaces the pipeline.
  std::vector<uint8_t> hand{0x38};
  for (uint8_t v : varint(uint64_t{190} << 17)) hand.push_back(v);
  const std::vector<uint8_t> user = appended(rec, hand);
  ASSERT_EQ(write(&b, user), fiberhand_v1_ErrorCode_ERROR_NONE);
  frames(2, 10);
  fh::test::test_uptime() = 4321;
  const fiberhand_v1_Reply& r = b.link->send(command(b.next_id++, fiberhand_v1_Command_get_counters_tag));
  EXPECT_EQ(r.kind.counters.frames_processed, 5U);
  EXPECT_EQ(r.kind.counters.frames_solved, 5U);
  EXPECT_EQ(r.kind.counters.uptime_ms, 4321U);
  EXPECT_GT(r.kind.counters.commands, 10U);
  EXPECT_EQ(r.kind.counters.log_write_failures, 0U);
  fh::test::test_uptime() = 0;
}

TEST(DeviceLog, AFlashWithoutRoomForTheLogSaysSo) {
  auto flash = std::make_unique<fh::RamFlash<2 * kSlot, kSector>>();
  auto device = std::make_unique<fh::Device>(flash.get(), kSlot, identity());
  EXPECT_EQ(device->boot(), fh::StoreStatus::kEmpty);
  Link link{device.get(), {}, {}};
  uint32_t id = 1;
  fiberhand_v1_EventLog meta{};
  EXPECT_TRUE(read_log(&link, &id, nullptr, &meta).empty());
  EXPECT_FALSE(meta.persistent);
  EXPECT_EQ(meta.capacity, 0U);
  const fiberhand_v1_Reply& r = link.send(command(id++, fiberhand_v1_Command_get_info_tag));
  EXPECT_EQ(r.kind.info.boot, 0U);
}

// --- the record's own digest (issue 20): every corruption refused, with its reason.
namespace {

// Where a value's varint (zigzag for sint32) sits in the record: the first
// match, or npos.
size_t find_bytes(const std::vector<uint8_t>& rec, const std::vector<uint8_t>& needle) {
  for (size_t i = 0; i + needle.size() <= rec.size(); ++i) {
    if (std::memcmp(&rec[i], needle.data(), needle.size()) == 0) return i;
  }
  return static_cast<size_t>(-1);
}

uint64_t zigzag(int32_t v) {
  return (static_cast<uint64_t>(static_cast<uint32_t>(v)) << 1) ^ (v < 0 ? ~uint64_t{0} : 0U);
}

}  // namespace

// The check Device::commit runs first (parse_calibration, DigestRule::kRequired)
// over every single-bit flip and every truncation of the record.
TEST(DeviceIntegrity, EveryBitFlipAndEveryTruncationIsRefusedByTheDigest) {
  std::vector<uint8_t> rec = calibration_golden();
  static fh::Calibration cal;
  fh::TableStatus ts = fh::TableStatus::kOk;
  ASSERT_EQ(fh::parse_calibration(rec.data(), rec.size(), identity().glove_id, &cal, &ts),
            fh::CalibrationStatus::kOk);
  EXPECT_EQ(cal.integrity, fh::RecordIntegrity::kVerified);
  size_t mismatch = 0;
  size_t no_digest = 0;
  for (size_t i = 0; i < rec.size(); ++i) {
    for (int bit = 0; bit < 8; ++bit) {
      rec[i] ^= static_cast<uint8_t>(1U << bit);
      const fh::CalibrationStatus s =
          fh::parse_calibration(rec.data(), rec.size(), identity().glove_id, &cal, &ts);
      rec[i] ^= static_cast<uint8_t>(1U << bit);
      // Only the trailer's tag and length make it "no digest"; every other flip a mismatch.
      const bool header = i + fh::kRecordTrailerBytes == rec.size() ||
                          i + fh::kRecordTrailerBytes == rec.size() + 1;
      ASSERT_EQ(s, header ? fh::CalibrationStatus::kNoDigest : fh::CalibrationStatus::kDigestMismatch)
          << "byte " << i << " bit " << bit;
      (header ? no_digest : mismatch) += 1;
    }
  }
  EXPECT_EQ(no_digest, 16U);
  EXPECT_EQ(mismatch, 8 * rec.size() - 16);
  for (size_t n = 0; n < rec.size(); ++n) {
    const fh::CalibrationStatus s =
        fh::parse_calibration(rec.data(), n, identity().glove_id, &cal, &ts);
    ASSERT_TRUE(s == fh::CalibrationStatus::kNoDigest || s == fh::CalibrationStatus::kDigestMismatch)
        << "truncated to " << n << ": " << fh::to_string(s);
  }
}

TEST(DeviceIntegrity, ACorruptedWriteIsRefusedWithTheReasonAndLogged) {
  Bench b;
  const std::vector<uint8_t> rec = calibration_golden();
  ASSERT_EQ(unlock(b.link.get(), kSecret), fiberhand_v1_ErrorCode_ERROR_NONE);
  ASSERT_EQ(write(&b, rec), fiberhand_v1_ErrorCode_ERROR_NONE);
  EXPECT_EQ(info_of(&b).calibration_integrity,
            fiberhand_v1_CalibrationIntegrity_CALIBRATION_INTEGRITY_VERIFIED);
  // The reproduction: one bit in the hand shape moves a bone 64 mm
  // (34.68 -> 98.68 mm); without the digest the record still parses.
  static fh::Calibration cal;
  fh::TableStatus ts = fh::TableStatus::kOk;
  ASSERT_EQ(fh::parse_calibration(rec.data(), rec.size(), identity().glove_id, &cal, &ts),
            fh::CalibrationStatus::kOk);
  const int32_t bone = cal.shape.bone[1][0].raw;
  ASSERT_EQ(zigzag(bone) >> 23 & 1U, 0U);
  ASSERT_GE(zigzag(bone), uint64_t{1} << 21);  // a 4-byte varint: byte 3 holds bit 23
  const size_t at = find_bytes(rec, varint(zigzag(bone)));
  ASSERT_NE(at, static_cast<size_t>(-1));
  std::vector<uint8_t> body = calibration_unsealed();
  body[at + 3] ^= 0x04;
  ASSERT_EQ(fh::parse_calibration(body.data(), body.size(), identity().glove_id, &cal, &ts,
                                  fh::DigestRule::kOptional),
            fh::CalibrationStatus::kOk);
  EXPECT_EQ(cal.shape.bone[1][0].raw, bone + (64 << 16));
  std::vector<uint8_t> flipped = rec;
  flipped[at + 3] ^= 0x04;
  uint32_t events = 0;
  const auto refused = [&](const std::vector<uint8_t>& bad, const char* words) {
    EXPECT_EQ(write(&b, bad), fiberhand_v1_ErrorCode_ERROR_INTEGRITY);
    EXPECT_STREQ(b.link->reply.message, words);
    const std::vector<fiberhand_v1_DeviceEvent> ev = read_log(b.link.get(), &b.next_id);
    ASSERT_FALSE(ev.empty());
    EXPECT_EQ(ev.back().kind, fiberhand_v1_EventKind_EVENT_CALIBRATION_REFUSED);
    EXPECT_EQ(ev.back().error, fiberhand_v1_ErrorCode_ERROR_INTEGRITY);
    EXPECT_STREQ(ev.back().message, words);
    EXPECT_EQ(ev.back().calibration_bytes, bad.size());
    const std::vector<uint8_t> digest = sha256_of(bad);
    EXPECT_EQ(bytes_of(ev.back().calibration_sha256_prefix),
              std::vector<uint8_t>(digest.begin(), digest.begin() + 16));
    ++events;
  };
  refused(flipped, "record digest does not match its bytes");
  // The trailer: its tag and length, and its digest's first and last bytes.
  for (size_t i : {rec.size() - 34, rec.size() - 33, rec.size() - 32, rec.size() - 1}) {
    std::vector<uint8_t> bad = rec;
    bad[i] ^= 0x01;
    refused(bad, i < rec.size() - 32 ? "calibration record has no digest"
                                     : "record digest does not match its bytes");
  }
  for (size_t n : {rec.size() - 1, rec.size() - 34, rec.size() / 2}) {
    refused(std::vector<uint8_t>(rec.begin(), rec.begin() + static_cast<std::ptrdiff_t>(n)),
            "calibration record has no digest");
  }
  refused(calibration_unsealed(), "calibration record has no digest");
  EXPECT_EQ(events, 9U);
  EXPECT_EQ(b.sequence(), 1U);  // the good record stays
  EXPECT_TRUE(b.device->calibrated());
}

TEST(DeviceIntegrity, AStoredRecordWithoutDigestLoadsFlaggedOneWithAWrongDigestDoesNot) {
  const auto boot_with = [](const std::vector<uint8_t>& stored, fh::StoreStatus want,
                            fiberhand_v1_CalibrationIntegrity integrity, const char* words) {
    auto flash = std::make_unique<DeviceFlash>();
    {
      fh::CalibrationStore store(flash.get(), kSlot, identity().glove_id);
      ASSERT_EQ(store.mount(), fh::StoreStatus::kEmpty);
      ASSERT_EQ(store.write(stored.data(), stored.size()), fh::StoreStatus::kOk);
    }
    auto device = std::make_unique<fh::Device>(flash.get(), kSlot, identity());
    EXPECT_EQ(device->boot(), want);
    Link link{device.get(), {}, {}};
    const fiberhand_v1_DeviceInfo info = link.send(command(1, fiberhand_v1_Command_get_info_tag)).kind.info;
    EXPECT_EQ(info.calibration_integrity, integrity);
    EXPECT_EQ(bytes_of(info.calibration_sha256), sha256_of(stored));
    uint32_t id = 2;
    const std::vector<fiberhand_v1_DeviceEvent> events = read_log(&link, &id);
    ASSERT_EQ(events.size(), 1U);
    EXPECT_STREQ(events[0].message, words);
  };
  // Written before records carried a digest: still loads, and says so.
  boot_with(calibration_unsealed(), fh::StoreStatus::kOk,
            fiberhand_v1_CalibrationIntegrity_CALIBRATION_INTEGRITY_NO_DIGEST,
            "calibration loaded (no digest)");
  // A digest that does not match (a bit the store's CRC did not see: the
  // record was corrupted before it was stored): unusable.
  std::vector<uint8_t> bad = calibration_golden();
  bad[bad.size() / 3] ^= 0x08;
  boot_with(bad, fh::StoreStatus::kVerifyFailed,
            fiberhand_v1_CalibrationIntegrity_CALIBRATION_INTEGRITY_MISMATCH,
            "stored calibration unusable: record digest does not match its bytes");
  boot_with(calibration_golden(), fh::StoreStatus::kOk,
            fiberhand_v1_CalibrationIntegrity_CALIBRATION_INTEGRITY_VERIFIED,
            "calibration loaded (digest verified)");
}
