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
#include "tests/golden_io.hpp"

namespace {

using fh::test::get;
using fh::test::read_golden;

constexpr size_t kSector = 4096;
constexpr size_t kSlot = 6 * kSector;  // 24 KiB: a record of ~18 KB
using DeviceFlash = fh::RamFlash<2 * kSlot, kSector>;

fh::DeviceIdentity identity() {
  fh::DeviceIdentity id{"FH-MCU rev A", "0.1.0", "test", {}, false};
  const char glove[] = "FH-L1-0042";
  std::memcpy(id.glove_id, glove, sizeof glove - 1);
  return id;
}

std::vector<uint8_t> calibration_golden() {
  const std::vector<uint8_t> blob = read_golden("calibration.bin");
  const uint8_t* p = blob.data() + 8;
  const uint32_t n = get<uint32_t>(p);
  return std::vector<uint8_t>(p, p + n);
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

TEST(Device, InfoCalibrationWriteRebootAndReplay) {
  auto flash = std::make_unique<DeviceFlash>();
  auto device = std::make_unique<fh::Device>(flash.get(), kSlot, identity());
  EXPECT_EQ(device->boot(), fh::StoreStatus::kEmpty);
  auto link = std::make_unique<Link>();
  link->device = device.get();

  const fiberhand_v1_Reply& info = link->send(command(1, fiberhand_v1_Command_get_info_tag));
  EXPECT_EQ(info.id, 1U);
  EXPECT_EQ(info.which_kind, fiberhand_v1_Reply_info_tag);
  EXPECT_STREQ(info.kind.info.firmware_version, "0.1.0");
  EXPECT_EQ(info.kind.info.link_max_payload, fh::kLinkMaxPayload);

  fiberhand_v1_Command inject = command(2, fiberhand_v1_Command_inject_tag);
  EXPECT_EQ(link->send(inject).error, fiberhand_v1_ErrorCode_ERROR_NO_CALIBRATION);

  const std::vector<uint8_t> rec = calibration_golden();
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
    w.present = 0x1F;
    w.wavelengths_q8_count = 390;
    w.valid.size = 390;
    for (int d = 0; d < fh::kDigits; ++d) {
      get<uint8_t>(p);
      for (int i = 0; i < 78; ++i) w.wavelengths_q8[78 * d + i] = get<int32_t>(p);
      for (int i = 0; i < 78; ++i) w.valid.bytes[78 * d + i] = get<uint8_t>(p);
      p += 8 * 26 * 3 + 26;
    }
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
  // A wrong CRC, a corrupted table and another glove's record: refused, old record kept.
  EXPECT_EQ(write_record(link.get(), rec, 0x12345678U), fiberhand_v1_ErrorCode_ERROR_CALIBRATION_INVALID);
  std::vector<uint8_t> bad = rec;
  bad[bad.size() / 2] ^= 0x01;
  EXPECT_EQ(write_record(link.get(), bad, fh::crc32(bad.data(), bad.size())),
            fiberhand_v1_ErrorCode_ERROR_CALIBRATION_INVALID);
  fh::DeviceIdentity other = identity();
  other.glove_id[9] = '7';
  auto device2 = std::make_unique<fh::Device>(flash.get(), kSlot, other);
  EXPECT_EQ(device2->boot(), fh::StoreStatus::kEmpty);  // the record is the other glove's
  link->device = device2.get();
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
