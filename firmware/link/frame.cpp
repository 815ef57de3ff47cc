#include "link/frame.hpp"

#include "common/crc32.hpp"

namespace fh {
namespace {

void put16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v & 0xFFU);
  p[1] = static_cast<uint8_t>(v >> 8);
}

uint16_t get16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }

uint32_t get32(const uint8_t* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) |
         (static_cast<uint32_t>(p[2]) << 16) | (static_cast<uint32_t>(p[3]) << 24);
}

}  // namespace

size_t cobs_encode(const uint8_t* in, size_t n, uint8_t* out) {
  if (n > kLinkMaxFrame) return 0;
  size_t code_at = 0;  // where the current block's code byte goes
  size_t o = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < kLinkMaxFrame; ++i) {
    if (i >= n) break;
    if (in[i] == 0) {
      out[code_at] = code;
      code_at = o++;
      code = 1;
      continue;
    }
    out[o++] = in[i];
    if (++code == 0xFF) {  // a full block of 254 non-zero bytes
      out[code_at] = code;
      if (i + 1 == n) return o;  // it ends the data: no empty block after it
      code_at = o++;
      code = 1;
    }
  }
  out[code_at] = code;
  return o;
}

bool cobs_decode(const uint8_t* in, size_t n, uint8_t* out, size_t cap, size_t* out_n) {
  size_t o = 0;
  size_t i = 0;
  for (size_t guard = 0; guard < kLinkMaxEncoded && i < n; ++guard) {
    const uint8_t code = in[i++];
    if (code == 0) return false;
    for (uint8_t k = 1; k < code; ++k) {
      if (i >= n || in[i] == 0 || o >= cap) return false;
      out[o++] = in[i++];
    }
    // A code below 0xFF stands for a zero, except at the very end.
    if (code != 0xFF && i < n) {
      if (o >= cap) return false;
      out[o++] = 0;
    }
  }
  if (i < n) return false;
  *out_n = o;
  return true;
}

size_t encode_frame(uint16_t sequence, uint8_t type, const uint8_t* payload, size_t length,
                    uint8_t* out, size_t cap) {
  if (length > kLinkMaxPayload || cap < kLinkMaxEncoded) return 0;
  uint8_t raw[kLinkMaxFrame];
  put16(raw, sequence);
  raw[2] = type;
  put16(raw + 3, static_cast<uint16_t>(length));
  for (size_t i = 0; i < kLinkMaxPayload; ++i) {
    if (i >= length) break;
    raw[kLinkHeaderBytes + i] = payload[i];
  }
  const size_t body = kLinkHeaderBytes + length;
  const uint32_t crc = crc32(raw, body);
  for (int b = 0; b < 4; ++b) raw[body + static_cast<size_t>(b)] = static_cast<uint8_t>(crc >> (8 * b));
  const size_t n = cobs_encode(raw, body + kLinkCrcBytes, out);
  out[n] = 0;
  return n + 1;
}

bool FrameReader::push(uint8_t byte) {
  if (byte != 0) {
    if (n_ < kLinkMaxEncoded) {
      encoded_[n_++] = byte;
    } else {
      overflow_ = true;  // keep dropping until the delimiter
    }
    return false;
  }
  const size_t n = n_;
  const bool overflow = overflow_;
  n_ = 0;
  overflow_ = false;
  if (overflow) {
    ++counters_.oversized;
    return false;
  }
  if (n == 0) return false;  // back-to-back delimiters: an idle line
  size_t size = 0;
  if (!cobs_decode(encoded_, n, decoded_, kLinkMaxFrame, &size)) {
    ++counters_.cobs_errors;
    return false;
  }
  if (size < kLinkHeaderBytes + kLinkCrcBytes ||
      size != kLinkHeaderBytes + get16(decoded_ + 3) + kLinkCrcBytes) {
    ++counters_.length_errors;
    return false;
  }
  const size_t body = size - kLinkCrcBytes;
  if (crc32(decoded_, body) != get32(decoded_ + body)) {
    ++counters_.crc_errors;
    return false;
  }
  frame_.sequence = get16(decoded_);
  frame_.type = decoded_[2];
  frame_.length = get16(decoded_ + 3);
  frame_.payload = decoded_ + kLinkHeaderBytes;
  if (have_sequence_) {
    // Forward jumps of less than half the range are lost frames; anything
    // else (a repeat, the peer restarting its count) resets the reference.
    const uint16_t gap = static_cast<uint16_t>(frame_.sequence - last_sequence_ - 1U);
    if (gap < 0x8000U) {
      counters_.lost += gap;
    } else {
      ++counters_.sequence_resets;
    }
  }
  have_sequence_ = true;
  last_sequence_ = frame_.sequence;
  ++counters_.frames;
  return true;
}

}  // namespace fh
