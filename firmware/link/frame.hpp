// Frames on the device link's byte stream (UART, USB bulk, TCP): each frame
// is COBS-encoded and ends with a 0x00 delimiter, so a receiver joining
// mid-stream or after a lost byte resynchronises at the next 0x00. A
// decoded frame, little-endian:
//
//   u16 sequence | u8 type | u16 length | payload[length] | u32 crc32
//
// with the CRC (zlib's CRC-32) over everything before it. A frame that is
// oversized, fails COBS, has a length that disagrees with its size or a
// wrong CRC is counted and dropped, never delivered; a jump in sequence
// numbers counts the frames lost in between. No heap, bounded loops.
#pragma once

#include <cstddef>
#include <cstdint>

namespace fh {

constexpr size_t kLinkMaxPayload = 4096;  // a Command with a whole wavelength frame: ~1.2 KB
constexpr size_t kLinkHeaderBytes = 5;  // sequence, type, length
constexpr size_t kLinkCrcBytes = 4;
constexpr size_t kLinkMaxFrame = kLinkHeaderBytes + kLinkMaxPayload + kLinkCrcBytes;
// COBS adds one byte per 254 and one leading code byte; plus the delimiter.
constexpr size_t kLinkMaxEncoded = kLinkMaxFrame + kLinkMaxFrame / 254 + 2;

// COBS: out must hold n + n / 254 + 1 bytes; returns the encoded size (no
// delimiter). Inputs above kLinkMaxFrame bytes are refused (returns 0).
size_t cobs_encode(const uint8_t* in, size_t n, uint8_t* out);

// Inverse of cobs_encode (the bytes between two delimiters). False when the
// input holds a 0x00, a code runs past its end, or the output exceeds cap.
bool cobs_decode(const uint8_t* in, size_t n, uint8_t* out, size_t cap, size_t* out_n);

// A whole frame ready to send, delimiter included; returns its size, or 0
// when the payload is too long or out is smaller than kLinkMaxEncoded.
size_t encode_frame(uint16_t sequence, uint8_t type, const uint8_t* payload, size_t length,
                    uint8_t* out, size_t cap);

struct LinkCounters {
  uint32_t frames = 0;         // delivered
  uint32_t oversized = 0;      // longer than kLinkMaxEncoded before a delimiter
  uint32_t cobs_errors = 0;
  uint32_t length_errors = 0;  // truncated or padded: length field disagrees
  uint32_t crc_errors = 0;
  uint32_t lost = 0;           // frames missing by the sequence numbers
  uint32_t sequence_resets = 0;  // a repeated or backwards sequence number
};

struct Frame {
  uint16_t sequence = 0;
  uint8_t type = 0;
  uint16_t length = 0;
  const uint8_t* payload = nullptr;  // valid until the next push()
};

// Byte-by-byte receiver.
class FrameReader {
 public:
  // Feed one byte; true when it completed a valid frame (then frame()).
  bool push(uint8_t byte);
  const Frame& frame() const { return frame_; }
  const LinkCounters& counters() const { return counters_; }

 private:
  uint8_t encoded_[kLinkMaxEncoded];
  uint8_t decoded_[kLinkMaxFrame];
  size_t n_ = 0;
  bool overflow_ = false;
  bool have_sequence_ = false;
  uint16_t last_sequence_ = 0;
  Frame frame_;
  LinkCounters counters_;
};

}  // namespace fh
