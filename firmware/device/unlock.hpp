// The factory unlock: the station proves it holds this device's secret by
// answering a fresh random challenge with an HMAC-SHA256 (RFC 2104 over
// mbedtls' SHA-256), so factory data (tunnel tables, alignment provenance,
// handedness) can only be replaced by a station; the user-level part of a
// calibration (hand size, hub placement) stays writable without it.
// Threat model: firmware/device/README.md, "Factory unlock".
#pragma once

#include <cstddef>
#include <cstdint>

#include "store/store.hpp"

namespace fh {

constexpr size_t kUnlockSecretBytes = 32;
constexpr size_t kChallengeBytes = 32;
constexpr size_t kDigestBytes = 32;
// After this many wrong answers the device refuses challenges until it restarts.
constexpr uint32_t kMaxUnlockFailures = 5;

// The platform's entropy source (a TRNG on the MCU, getrandom on x86).
using RandomFn = void (*)(uint8_t* out, size_t n);

// Incremental SHA-256 (mbedtls), context on the caller's side: no heap.
class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void update(const uint8_t* data, size_t n);
  void update_u32(uint32_t v);  // little-endian
  void finish(uint8_t (&out)[kDigestBytes]);

 private:
  alignas(8) unsigned char ctx_[128];  // mbedtls_sha256_context (checked in unlock.cpp)
};

// RFC 2104 over Sha256: mbedtls' own HMAC (mbedtls_md_hmac_*) allocates its
// contexts on the heap, which the firmware has none of. Tested against
// Python's hmac (tests/test_unlock.cpp).
void hmac_sha256(const uint8_t* key, size_t key_n, const uint8_t* msg, size_t msg_n,
                 uint8_t (&out)[kDigestBytes]);

// HMAC-SHA256(secret, "fiberhand-unlock-v1" | glove id | challenge).
void unlock_response(const uint8_t (&secret)[kUnlockSecretBytes],
                     const uint8_t (&glove_id)[kGloveIdBytes],
                     const uint8_t (&challenge)[kChallengeBytes], uint8_t (&out)[kDigestBytes]);

// A provisioned secret as its file holds it: 64 hex digits, whitespace
// anywhere allowed; false for anything else.
bool parse_secret_hex(const char* text, size_t n, uint8_t (&secret)[kUnlockSecretBytes]);

// Equality in time independent of where the inputs differ.
bool equal_constant_time(const uint8_t* a, const uint8_t* b, size_t n);

enum class UnlockStatus : uint8_t { kOk, kNoSecret, kTooManyFailures, kNoChallenge, kWrongResponse };
const char* to_string(UnlockStatus s);

// One outstanding challenge at a time, each answerable once.
class UnlockGate {
 public:
  // secret: null when the device was never provisioned (it then cannot be unlocked).
  UnlockGate(const uint8_t* secret, const uint8_t (&glove_id)[kGloveIdBytes], RandomFn random);
  UnlockStatus challenge(uint8_t (&out)[kChallengeBytes]);
  UnlockStatus answer(const uint8_t* response, size_t n);
  bool unlocked() const { return unlocked_; }
  void lock() { unlocked_ = false; }
  uint32_t failures() const { return failures_; }

 private:
  uint8_t secret_[kUnlockSecretBytes];
  uint8_t glove_id_[kGloveIdBytes];
  uint8_t challenge_[kChallengeBytes];
  RandomFn random_;
  bool has_secret_;
  bool outstanding_ = false;
  bool unlocked_ = false;
  uint32_t failures_ = 0;
};

}  // namespace fh
