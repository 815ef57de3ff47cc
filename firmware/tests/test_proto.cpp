// The device messages in nanopb against Google protobuf: proto.bin holds
// messages the host serialized (tools/goldens/make_goldens.py); nanopb
// decodes each and encodes it again to the same bytes.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <vector>

#include <pb_decode.h>
#include <pb_encode.h>

#include "fiberhand/v1/device.pb.h"
#include "tests/golden_io.hpp"

namespace {

using fh::test::get;

template <typename Msg>
std::vector<uint8_t> round_trip(const pb_msgdesc_t* fields, const uint8_t* data, size_t n,
                                Msg* msg) {
  pb_istream_t in = pb_istream_from_buffer(data, n);
  EXPECT_TRUE(pb_decode(&in, fields, msg)) << PB_GET_ERROR(&in);
  static uint8_t buf[4096];
  pb_ostream_t out = pb_ostream_from_buffer(buf, sizeof buf);
  EXPECT_TRUE(pb_encode(&out, fields, msg)) << PB_GET_ERROR(&out);
  return std::vector<uint8_t>(buf, buf + out.bytes_written);
}

TEST(DeviceProto, NanopbReencodesProtobufsBytesExactly) {
  const std::vector<uint8_t> blob = fh::test::read_golden("proto.bin");
  ASSERT_GE(blob.size(), 8U);
  ASSERT_EQ(std::memcmp(blob.data(), "FHGP", 4), 0);
  const uint8_t* p = blob.data() + 4;
  ASSERT_EQ(get<uint16_t>(p), 1);
  const int records = get<uint16_t>(p);
  ASSERT_EQ(records, 4);
  for (int r = 0; r < records; ++r) {
    const int kind = get<uint8_t>(p);
    const uint16_t n = get<uint16_t>(p);
    const std::vector<uint8_t> want(p, p + n);
    p += n;
    std::vector<uint8_t> got;
    if (kind == 1) {
      fiberhand_v1_DeviceInfo m = fiberhand_v1_DeviceInfo_init_zero;
      got = round_trip(fiberhand_v1_DeviceInfo_fields, want.data(), n, &m);
      EXPECT_STREQ(m.build_id, "0123456789abcdef0123456789abcdef01234567");
      EXPECT_EQ(m.glove_id.size, 16U);
      EXPECT_EQ(m.glove_id.bytes[15], 15);
      EXPECT_EQ(m.handedness, fiberhand_v1_Handedness_HANDEDNESS_RIGHT);
    } else if (kind == 2) {
      static fiberhand_v1_DeviceWavelengthFrame m;
      m = fiberhand_v1_DeviceWavelengthFrame{};
      got = round_trip(fiberhand_v1_DeviceWavelengthFrame_fields, want.data(), n, &m);
      EXPECT_EQ(m.t_ns, -123456789012LL);
      EXPECT_EQ(m.shift_q8_count, 390);
      EXPECT_EQ(m.valid_bits.size, 49U);
    } else if (kind == 3) {
      fiberhand_v1_PoseFrame m = fiberhand_v1_PoseFrame_init_zero;
      got = round_trip(fiberhand_v1_PoseFrame_fields, want.data(), n, &m);
      EXPECT_EQ(m.theta_count, 28);
      EXPECT_EQ(m.landmarks_q16_count, 63);
      EXPECT_EQ(m.start_index[1], -1);
      EXPECT_EQ(m.iterations, 10U);
    } else {
      fiberhand_v1_DeviceCounters m = fiberhand_v1_DeviceCounters_init_zero;
      got = round_trip(fiberhand_v1_DeviceCounters_fields, want.data(), n, &m);
      EXPECT_EQ(m.frames_received, 10886U);
      EXPECT_EQ(m.registration_failures, 0U);
    }
    EXPECT_EQ(got, want) << "message kind " << kind;
  }
}

TEST(DeviceProto, OversizedRepeatedFieldsAreRefusedNotOverrun) {
  // A PoseFrame claiming 29 theta values: nanopb's bound (device.options) holds.
  uint8_t buf[256];
  pb_ostream_t out = pb_ostream_from_buffer(buf, sizeof buf);
  const uint8_t tag = (9 << 3) | 2;  // theta, packed
  ASSERT_TRUE(pb_write(&out, &tag, 1));
  const uint8_t len = 29;  // 29 one-byte zigzag varints
  ASSERT_TRUE(pb_write(&out, &len, 1));
  for (int i = 0; i < 29; ++i) {
    const uint8_t v = 2;
    ASSERT_TRUE(pb_write(&out, &v, 1));
  }
  fiberhand_v1_PoseFrame m = fiberhand_v1_PoseFrame_init_zero;
  pb_istream_t in = pb_istream_from_buffer(buf, out.bytes_written);
  EXPECT_FALSE(pb_decode(&in, fiberhand_v1_PoseFrame_fields, &m));
  EXPECT_LE(m.theta_count, 28);
}

}  // namespace
