// libFuzzer target: the link's frame decoder (link/frame.hpp) against an
// oracle written apart from it: COBS decoding as Cheshire and Baker define
// it, zlib's crc32 and the frame layout of frame.hpp. The first input byte
// picks the mode:
//
//  - even: the rest is a byte stream pushed through one FrameReader. At each
//    delimiter the oracle classifies the bytes since the previous one; the
//    reader must deliver exactly the frames the oracle finds valid (sequence,
//    type, length, payload) and otherwise count exactly one error of the
//    oracle's kind. Other bytes deliver and count nothing; no counter ever
//    decreases; lost frames are counted by the sequence numbers.
//  - odd: round trips. Bytes 1-2 are a sequence number, 3 a frame type, 4-5
//    how many of the following bytes are line noise; the rest is a payload.
//    cobs_encode / cobs_decode of the payload give it back (the decoder with
//    exactly its size as capacity, and refusing one byte less); the noise, a
//    delimiter and encode_frame's frame go through the reader, which must
//    deliver that frame, identical, at its last byte.
#include <zlib.h>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <memory>
#include <vector>

#include "fuzz/check.hpp"
#include "link/frame.hpp"

namespace {

using Bytes = std::vector<uint8_t>;
using fh::fuzz::le16;
using fh::fuzz::le32;

// COBS decoding: each code byte c is followed by c - 1 data bytes and stands
// for a zero after them, unless c is 0xFF or its block ends the input.
bool cobs_reference(const uint8_t* in, size_t n, Bytes* out) {
  out->clear();
  size_t i = 0;
  while (i < n) {
    const size_t code = in[i];
    if (code == 0 || i + code > n) return false;
    for (size_t k = i + 1; k < i + code; ++k) {
      if (in[k] == 0) return false;
      out->push_back(in[k]);
    }
    i += code;
    if (code != 0xFF && i < n) out->push_back(0);
  }
  return true;
}

enum class Verdict { kNothing, kFrame, kOversized, kCobs, kLength, kCrc };

struct Expected {
  Verdict verdict = Verdict::kNothing;
  uint16_t sequence = 0;
  uint8_t type = 0;
  Bytes payload;
};

// What the bytes between two delimiters are.
Expected classify(const Bytes& run) {
  Expected e;
  if (run.empty()) return e;
  if (run.size() > fh::kLinkMaxEncoded) {
    e.verdict = Verdict::kOversized;
    return e;
  }
  Bytes raw;
  if (!cobs_reference(run.data(), run.size(), &raw) || raw.size() > fh::kLinkMaxFrame) {
    e.verdict = Verdict::kCobs;
    return e;
  }
  constexpr size_t kOverhead = fh::kLinkHeaderBytes + fh::kLinkCrcBytes;
  if (raw.size() < kOverhead || raw.size() != kOverhead + le16(&raw[3])) {
    e.verdict = Verdict::kLength;
    return e;
  }
  const size_t body = raw.size() - fh::kLinkCrcBytes;
  if (::crc32(0L, raw.data(), static_cast<uInt>(body)) != le32(&raw[body])) {
    e.verdict = Verdict::kCrc;
    return e;
  }
  e.verdict = Verdict::kFrame;
  e.sequence = le16(&raw[0]);
  e.type = raw[2];
  e.payload.assign(raw.begin() + fh::kLinkHeaderBytes, raw.begin() + static_cast<long>(body));
  return e;
}

// A FrameReader whose every push is checked against the oracle.
class CheckedReader {
 public:
  // Push one byte; true when the reader delivered a frame (already checked).
  bool push(uint8_t byte) {
    const fh::LinkCounters before = reader_.counters();
    const bool got = reader_.push(byte);
    const fh::LinkCounters& after = reader_.counters();
    Expected want;
    if (byte != 0) {
      run_.push_back(byte);
    } else {
      want = classify(run_);
      run_.clear();
    }
    FH_FUZZ_CHECK(got == (want.verdict == Verdict::kFrame));
    // Exactly the counter of the verdict moves, by one.
    const auto moved = [&want](uint32_t a, uint32_t b, Verdict v) {
      FH_FUZZ_CHECK(b >= a);
      FH_FUZZ_CHECK(b - a == (want.verdict == v ? 1U : 0U));
    };
    moved(before.frames, after.frames, Verdict::kFrame);
    moved(before.oversized, after.oversized, Verdict::kOversized);
    moved(before.cobs_errors, after.cobs_errors, Verdict::kCobs);
    moved(before.length_errors, after.length_errors, Verdict::kLength);
    moved(before.crc_errors, after.crc_errors, Verdict::kCrc);
    uint32_t lost = 0;
    uint32_t resets = 0;
    if (got) {
      const fh::Frame& f = reader_.frame();
      FH_FUZZ_CHECK(f.sequence == want.sequence);
      FH_FUZZ_CHECK(f.type == want.type);
      FH_FUZZ_CHECK(f.length <= fh::kLinkMaxPayload);
      FH_FUZZ_CHECK(f.length == want.payload.size());
      FH_FUZZ_CHECK(f.length == 0 || std::memcmp(f.payload, want.payload.data(), f.length) == 0);
      // Frame.hpp's rule: a forward jump under half the sequence range is that
      // many lost frames, any other step restarts the count.
      if (have_sequence_) {
        const uint32_t gap = (uint32_t{want.sequence} + 0x10000U - last_sequence_ - 1U) & 0xFFFFU;
        if (gap < 0x8000U) {
          lost = gap;
        } else {
          resets = 1;
        }
      }
      have_sequence_ = true;
      last_sequence_ = want.sequence;
    }
    FH_FUZZ_CHECK(after.lost >= before.lost && after.lost - before.lost == lost);
    FH_FUZZ_CHECK(after.sequence_resets >= before.sequence_resets &&
                  after.sequence_resets - before.sequence_resets == resets);
    return got;
  }

  const fh::Frame& frame() const { return reader_.frame(); }

 private:
  fh::FrameReader reader_;
  Bytes run_;
  bool have_sequence_ = false;
  uint16_t last_sequence_ = 0;
};

void stream(const uint8_t* data, size_t n) {
  auto reader = std::make_unique<CheckedReader>();
  for (size_t i = 0; i < n; ++i) reader->push(data[i]);
}

void cobs_round_trip(const uint8_t* plain, size_t n) {
  Bytes coded(n + n / 254 + 1);  // the documented bound, exactly (ASan sees a byte past it)
  const size_t m = fh::cobs_encode(plain, n, coded.data());
  if (n > fh::kLinkMaxFrame) {
    FH_FUZZ_CHECK(m == 0);
    return;
  }
  FH_FUZZ_CHECK(m >= 1 && m <= coded.size());
  FH_FUZZ_CHECK(std::memchr(coded.data(), 0, m) == nullptr);
  Bytes ref;
  FH_FUZZ_CHECK(cobs_reference(coded.data(), m, &ref));
  FH_FUZZ_CHECK(ref == Bytes(plain, plain + n));
  Bytes back(n);
  size_t got = 0;
  FH_FUZZ_CHECK(fh::cobs_decode(coded.data(), m, back.data(), n, &got));
  FH_FUZZ_CHECK(got == n && back == ref);
  if (n > 0) FH_FUZZ_CHECK(!fh::cobs_decode(coded.data(), m, back.data(), n - 1, &got));
}

void frame_round_trip(const uint8_t* data, size_t n) {
  if (n < 6) return;
  const uint16_t sequence = le16(data + 1);
  const uint8_t type = data[3];
  const size_t noise = le16(data + 4) < n - 6 ? le16(data + 4) : n - 6;
  const uint8_t* payload = data + 6 + noise;
  size_t length = n - 6 - noise;
  cobs_round_trip(payload, length);

  static uint8_t wire[fh::kLinkMaxEncoded];
  size_t m = fh::encode_frame(sequence, type, payload, length, wire, sizeof wire);
  if (length > fh::kLinkMaxPayload) {
    FH_FUZZ_CHECK(m == 0);
    length = fh::kLinkMaxPayload;
    m = fh::encode_frame(sequence, type, payload, length, wire, sizeof wire);
  }
  FH_FUZZ_CHECK(m >= 2 && m <= fh::kLinkMaxEncoded);
  FH_FUZZ_CHECK(wire[m - 1] == 0 && std::memchr(wire, 0, m - 1) == nullptr);

  auto reader = std::make_unique<CheckedReader>();
  for (size_t i = 0; i < noise; ++i) reader->push(data[6 + i]);
  reader->push(0);
  for (size_t i = 0; i < m; ++i) FH_FUZZ_CHECK(reader->push(wire[i]) == (i + 1 == m));
  const fh::Frame& f = reader->frame();
  FH_FUZZ_CHECK(f.sequence == sequence && f.type == type && f.length == length);
  FH_FUZZ_CHECK(length == 0 || std::memcmp(f.payload, payload, length) == 0);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t n) {
  if (n == 0) return 0;
  if ((data[0] & 1U) == 0) {
    stream(data + 1, n - 1);
  } else {
    frame_round_trip(data, n);
  }
  return 0;
}
