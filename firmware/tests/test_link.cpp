// The link's framing: COBS against the published examples, frames round-trip,
// and every way a byte stream goes wrong is detected, counted and
// resynchronised, never delivered as data.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <random>
#include <vector>

#include "common/crc32.hpp"
#include "link/frame.hpp"
#include "tests/golden_io.hpp"
#include "tests/no_heap.hpp"

namespace {

using Bytes = std::vector<uint8_t>;

Bytes encode(const Bytes& in) {
  Bytes out(in.size() + in.size() / 254 + 2);
  out.resize(fh::cobs_encode(in.data(), in.size(), out.data()));
  return out;
}

TEST(Cobs, PublishedExamples) {
  // The examples of Cheshire and Baker's COBS paper as usually tabulated.
  Bytes b254, e254;
  for (int i = 1; i < 255; ++i) b254.push_back(static_cast<uint8_t>(i));
  e254.push_back(0xFF);
  e254.insert(e254.end(), b254.begin(), b254.end());
  const std::vector<std::pair<Bytes, Bytes>> cases = {
      {{}, {0x01}},
      {{0x00}, {0x01, 0x01}},
      {{0x00, 0x00}, {0x01, 0x01, 0x01}},
      {{0x00, 0x11, 0x00}, {0x01, 0x02, 0x11, 0x01}},
      {{0x11, 0x22, 0x00, 0x33}, {0x03, 0x11, 0x22, 0x02, 0x33}},
      {{0x11, 0x22, 0x33, 0x44}, {0x05, 0x11, 0x22, 0x33, 0x44}},
      {{0x11, 0x00, 0x00, 0x00}, {0x02, 0x11, 0x01, 0x01, 0x01}},
      {b254, e254},
  };
  for (const auto& [plain, coded] : cases) {
    EXPECT_EQ(encode(plain), coded);
    Bytes back(plain.size() + 1);
    size_t n = 0;
    ASSERT_TRUE(fh::cobs_decode(coded.data(), coded.size(), back.data(), back.size(), &n));
    back.resize(n);
    EXPECT_EQ(back, plain);
  }
}

TEST(Cobs, RoundTripsAndRefusesMalformedInput) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 2000; ++trial) {
    Bytes plain(static_cast<size_t>(rng() % 1100));
    for (uint8_t& b : plain) b = static_cast<uint8_t>(rng() % 4 == 0 ? 0 : rng());
    const Bytes coded = encode(plain);
    for (uint8_t b : coded) ASSERT_NE(b, 0);
    Bytes back(plain.size() + 8);
    size_t n = 0;
    ASSERT_TRUE(fh::cobs_decode(coded.data(), coded.size(), back.data(), back.size(), &n));
    back.resize(n);
    ASSERT_EQ(back, plain);
  }
  uint8_t out[16];
  size_t n = 0;
  const uint8_t with_zero[] = {0x03, 0x11, 0x00};
  EXPECT_FALSE(fh::cobs_decode(with_zero, sizeof with_zero, out, sizeof out, &n));
  const uint8_t overrun[] = {0x05, 0x11, 0x22};  // the code promises 4 bytes
  EXPECT_FALSE(fh::cobs_decode(overrun, sizeof overrun, out, sizeof out, &n));
  const uint8_t big[] = {0x05, 0x11, 0x22, 0x33, 0x44};
  EXPECT_FALSE(fh::cobs_decode(big, sizeof big, out, 2, &n));  // output capacity
}

struct Sent {
  uint16_t sequence;
  uint8_t type;
  Bytes payload;
};

Bytes frame_bytes(const Sent& s) {
  static uint8_t buf[fh::kLinkMaxEncoded];
  const size_t n =
      fh::encode_frame(s.sequence, s.type, s.payload.data(), s.payload.size(), buf, sizeof buf);
  return Bytes(buf, buf + n);
}

TEST(FrameReader, DeliversFramesExactlyAndCountsGaps) {
  static fh::FrameReader reader;
  reader = fh::FrameReader{};
  std::mt19937 rng(11);
  unsigned long pushes_allocated = 0;
  int delivered = 0;
  for (uint16_t seq = 0; seq < 300; ++seq) {
    if (seq % 50 == 7) continue;  // never sent: lost
    Sent s{seq, static_cast<uint8_t>(seq % 7), Bytes(rng() % 300)};
    for (uint8_t& b : s.payload) b = static_cast<uint8_t>(rng());
    const Bytes wire = frame_bytes(s);
    for (size_t i = 0; i < wire.size(); ++i) {
      const unsigned long before = fh::test::g_allocations;
      const bool done = reader.push(wire[i]);
      pushes_allocated += fh::test::g_allocations - before;
      ASSERT_EQ(done, i + 1 == wire.size());
    }
    const fh::Frame& f = reader.frame();
    ASSERT_EQ(f.sequence, seq);
    ASSERT_EQ(f.type, s.type);
    ASSERT_EQ(Bytes(f.payload, f.payload + f.length), s.payload);
    ++delivered;
  }
  EXPECT_EQ(pushes_allocated, 0U);
  EXPECT_EQ(reader.counters().frames, static_cast<uint32_t>(delivered));
  EXPECT_EQ(reader.counters().lost, 6U);
}

TEST(FrameReader, CorruptTruncatedOversizedAndNoisyStreamsNeverDeliverBadData) {
  static fh::FrameReader reader;
  reader = fh::FrameReader{};
  std::mt19937 rng(5);
  // A noisy line: every byte dropped or flipped with probability 1e-3 each.
  // Every frame delivered must be one that was sent, byte for byte.
  std::vector<Sent> sent;
  int delivered = 0, exact = 0, first = -1, last = -1;
  for (uint16_t seq = 0; seq < 3000; ++seq) {
    Sent s{seq, 1, Bytes(40 + rng() % 200)};
    for (uint8_t& b : s.payload) b = static_cast<uint8_t>(rng());
    for (uint8_t b : frame_bytes(s)) {
      const auto roll = rng() % 1000;
      if (roll == 0) continue;  // dropped
      const uint8_t got = roll == 1 ? static_cast<uint8_t>(b ^ (1U << (rng() % 8))) : b;
      if (reader.push(got)) {
        ++delivered;
        const fh::Frame& f = reader.frame();
        ASSERT_LT(f.sequence, 3000);
        const Sent& want = f.sequence == seq ? s : sent[f.sequence];
        exact += Bytes(f.payload, f.payload + f.length) == want.payload && f.type == want.type;
        if (first < 0) first = f.sequence;
        last = f.sequence;
      }
    }
    sent.push_back(s);
  }
  const fh::LinkCounters& c = reader.counters();
  RecordProperty("frames_sent", 3000);
  RecordProperty("frames_delivered", delivered);
  RecordProperty("frames_lost_counted", static_cast<int>(c.lost));
  EXPECT_EQ(exact, delivered);  // no corrupted frame accepted
  EXPECT_GT(delivered, 2000);
  // Every frame between the first and last delivered is delivered or counted lost.
  EXPECT_EQ(static_cast<uint32_t>(delivered) + c.lost, static_cast<uint32_t>(last - first + 1));
  EXPECT_GT(c.crc_errors + c.cobs_errors + c.length_errors, 0U);

  // Truncated: a valid frame cut short then a delimiter; oversized: no delimiter.
  reader = fh::FrameReader{};
  Bytes wire = frame_bytes({1, 2, Bytes(100, 0x5A)});
  wire.erase(wire.end() - 10, wire.end() - 1);
  for (uint8_t b : wire) EXPECT_FALSE(reader.push(b));
  for (size_t i = 0; i < fh::kLinkMaxEncoded + 10; ++i) EXPECT_FALSE(reader.push(0x42));
  EXPECT_FALSE(reader.push(0));
  EXPECT_EQ(reader.counters().oversized, 1U);
  EXPECT_EQ(reader.counters().frames, 0U);
  EXPECT_EQ(reader.counters().crc_errors + reader.counters().length_errors +
                reader.counters().cobs_errors,
            1U);
  // ...and the next good frame still arrives.
  bool got = false;
  for (uint8_t b : frame_bytes({2, 3, Bytes{1, 2, 3}})) got = reader.push(b);
  EXPECT_TRUE(got);
  // Random bytes: nothing decoded as data unless its CRC holds (~2^-32).
  reader = fh::FrameReader{};
  for (int i = 0; i < 200000; ++i) reader.push(static_cast<uint8_t>(rng() % 64 == 0 ? 0 : rng()));
  EXPECT_EQ(reader.counters().frames, 0U);
}

TEST(FrameWriter, RefusesTooLongPayloads) {
  static uint8_t buf[fh::kLinkMaxEncoded];
  static uint8_t payload[fh::kLinkMaxPayload + 1];
  EXPECT_EQ(fh::encode_frame(0, 0, payload, fh::kLinkMaxPayload + 1, buf, sizeof buf), 0U);
  EXPECT_GT(fh::encode_frame(0, 0, payload, fh::kLinkMaxPayload, buf, sizeof buf), 0U);
  EXPECT_EQ(fh::encode_frame(0, 0, payload, 10, buf, 100), 0U);  // buffer below the bound
}

}  // namespace

namespace {

TEST(LinkGolden, FramesMatchTheHostByteForByte) {
  // link.bin: the host's fiberhand.device.framing (the cobs package, zlib's CRC).
  const std::vector<uint8_t> blob = fh::test::read_golden("link.bin");
  ASSERT_GE(blob.size(), 8U);
  ASSERT_EQ(std::memcmp(blob.data(), "FHGL", 4), 0);
  const uint8_t* p = blob.data() + 4;
  ASSERT_EQ(fh::test::get<uint16_t>(p), 1);
  const int records = fh::test::get<uint16_t>(p);
  static uint8_t buf[fh::kLinkMaxEncoded];
  static fh::FrameReader reader;
  reader = fh::FrameReader{};
  for (int r = 0; r < records; ++r) {
    const uint16_t seq = fh::test::get<uint16_t>(p);
    const uint8_t type = fh::test::get<uint8_t>(p);
    const uint16_t n = fh::test::get<uint16_t>(p);
    const Bytes payload(p, p + n);
    p += n;
    const uint16_t wire_n = fh::test::get<uint16_t>(p);
    const Bytes wire(p, p + wire_n);
    p += wire_n;
    const size_t mine = fh::encode_frame(seq, type, payload.data(), n, buf, sizeof buf);
    ASSERT_EQ(Bytes(buf, buf + mine), wire) << "record " << r << ", " << n << " bytes";
    bool done = false;
    for (uint8_t b : wire) done = reader.push(b);
    ASSERT_TRUE(done) << "record " << r;
    EXPECT_EQ(reader.frame().sequence, seq);
    EXPECT_EQ(reader.frame().type, type);
    EXPECT_EQ(Bytes(reader.frame().payload, reader.frame().payload + reader.frame().length),
              payload);
  }
  ASSERT_EQ(static_cast<size_t>(p - blob.data()), blob.size());
  RecordProperty("frames", records);
}

}  // namespace
