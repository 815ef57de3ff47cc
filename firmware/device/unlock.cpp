#include "device/unlock.hpp"

#include <mbedtls/sha256.h>
#include <mbedtls/version.h>

#include <new>

namespace fh {
namespace {

static_assert(sizeof(mbedtls_sha256_context) <= 128, "Sha256::ctx_ too small");
static_assert(alignof(mbedtls_sha256_context) <= 8, "Sha256::ctx_ under-aligned");

constexpr char kUnlockLabel[] = "fiberhand-unlock-v1";
constexpr size_t kBlock = 64;

// mbedtls 2.x names its SHA-256 calls *_ret; 3.x dropped the suffix.
#if MBEDTLS_VERSION_MAJOR >= 3
int sha_starts(mbedtls_sha256_context* c) { return mbedtls_sha256_starts(c, 0); }
int sha_update(mbedtls_sha256_context* c, const uint8_t* d, size_t n) { return mbedtls_sha256_update(c, d, n); }
int sha_finish(mbedtls_sha256_context* c, uint8_t* out) { return mbedtls_sha256_finish(c, out); }
#else
int sha_starts(mbedtls_sha256_context* c) { return mbedtls_sha256_starts_ret(c, 0); }
int sha_update(mbedtls_sha256_context* c, const uint8_t* d, size_t n) { return mbedtls_sha256_update_ret(c, d, n); }
int sha_finish(mbedtls_sha256_context* c, uint8_t* out) { return mbedtls_sha256_finish_ret(c, out); }
#endif

mbedtls_sha256_context* ctx(unsigned char* storage) {
  return std::launder(reinterpret_cast<mbedtls_sha256_context*>(storage));
}

}  // namespace

// The software SHA-256 returns an error only for bad arguments, which these calls never pass.
Sha256::Sha256() : ctx_() {
  new (ctx_) mbedtls_sha256_context;
  mbedtls_sha256_init(ctx(ctx_));
  sha_starts(ctx(ctx_));
}

Sha256::~Sha256() { mbedtls_sha256_free(ctx(ctx_)); }

void Sha256::update(const uint8_t* data, size_t n) { sha_update(ctx(ctx_), data, n); }

void Sha256::update_u32(uint32_t v) {
  const uint8_t b[4] = {static_cast<uint8_t>(v), static_cast<uint8_t>(v >> 8),
                        static_cast<uint8_t>(v >> 16), static_cast<uint8_t>(v >> 24)};
  update(b, sizeof b);
}

void Sha256::finish(uint8_t (&out)[kDigestBytes]) { sha_finish(ctx(ctx_), out); }

void hmac_sha256(const uint8_t* key, size_t key_n, const uint8_t* msg, size_t msg_n,
                 uint8_t (&out)[kDigestBytes]) {
  uint8_t k[kBlock] = {};
  if (key_n > kBlock) {
    uint8_t hashed[kDigestBytes];
    Sha256 h;
    h.update(key, key_n);
    h.finish(hashed);
    for (size_t i = 0; i < kDigestBytes; ++i) k[i] = hashed[i];
  } else {
    for (size_t i = 0; i < key_n; ++i) k[i] = key[i];
  }
  uint8_t pad[kBlock];
  for (size_t i = 0; i < kBlock; ++i) pad[i] = static_cast<uint8_t>(k[i] ^ 0x36U);
  uint8_t inner[kDigestBytes];
  {
    Sha256 h;
    h.update(pad, kBlock);
    h.update(msg, msg_n);
    h.finish(inner);
  }
  for (size_t i = 0; i < kBlock; ++i) pad[i] = static_cast<uint8_t>(k[i] ^ 0x5CU);
  Sha256 h;
  h.update(pad, kBlock);
  h.update(inner, kDigestBytes);
  h.finish(out);
}

void unlock_response(const uint8_t (&secret)[kUnlockSecretBytes],
                     const uint8_t (&glove_id)[kGloveIdBytes],
                     const uint8_t (&challenge)[kChallengeBytes], uint8_t (&out)[kDigestBytes]) {
  constexpr size_t kLabel = sizeof kUnlockLabel - 1;
  uint8_t msg[kLabel + kGloveIdBytes + kChallengeBytes];
  for (size_t i = 0; i < kLabel; ++i) msg[i] = static_cast<uint8_t>(kUnlockLabel[i]);
  for (size_t i = 0; i < kGloveIdBytes; ++i) msg[kLabel + i] = glove_id[i];
  for (size_t i = 0; i < kChallengeBytes; ++i) msg[kLabel + kGloveIdBytes + i] = challenge[i];
  hmac_sha256(secret, kUnlockSecretBytes, msg, sizeof msg, out);
}

namespace {

int hex_digit(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

}  // namespace

bool parse_secret_hex(const char* text, size_t n, uint8_t (&secret)[kUnlockSecretBytes]) {
  size_t got = 0;
  int high = -1;
  for (size_t i = 0; i < n; ++i) {
    if (text[i] == ' ' || text[i] == '\n' || text[i] == '\r' || text[i] == '\t') continue;
    const int v = hex_digit(text[i]);
    if (v < 0 || got == kUnlockSecretBytes) return false;
    if (high < 0) {
      high = v;
    } else {
      secret[got++] = static_cast<uint8_t>(high << 4 | v);
      high = -1;
    }
  }
  return got == kUnlockSecretBytes && high < 0;
}

bool equal_constant_time(const uint8_t* a, const uint8_t* b, size_t n) {
  uint8_t diff = 0;
  for (size_t i = 0; i < n; ++i) diff = static_cast<uint8_t>(diff | (a[i] ^ b[i]));
  return diff == 0;
}

const char* to_string(UnlockStatus s) {
  switch (s) {
    case UnlockStatus::kOk: return "ok";
    case UnlockStatus::kNoSecret: return "this device has no unlock secret provisioned";
    case UnlockStatus::kTooManyFailures: return "too many failed unlocks; restart the device";
    case UnlockStatus::kNoChallenge: return "no challenge outstanding; ask for one first";
    case UnlockStatus::kWrongResponse: return "unlock response does not match: wrong station key";
  }
  return "unknown";
}

UnlockGate::UnlockGate(const uint8_t* secret, const uint8_t (&glove_id)[kGloveIdBytes],
                       RandomFn random)
    : secret_(), glove_id_(), challenge_(), random_(random), has_secret_(secret != nullptr) {
  for (size_t i = 0; i < kUnlockSecretBytes && secret != nullptr; ++i) secret_[i] = secret[i];
  for (size_t i = 0; i < kGloveIdBytes; ++i) glove_id_[i] = glove_id[i];
}

UnlockStatus UnlockGate::challenge(uint8_t (&out)[kChallengeBytes]) {
  if (!has_secret_ || random_ == nullptr) return UnlockStatus::kNoSecret;
  if (failures_ >= kMaxUnlockFailures) return UnlockStatus::kTooManyFailures;
  random_(challenge_, kChallengeBytes);
  for (size_t i = 0; i < kChallengeBytes; ++i) out[i] = challenge_[i];
  outstanding_ = true;
  return UnlockStatus::kOk;
}

UnlockStatus UnlockGate::answer(const uint8_t* response, size_t n) {
  if (!outstanding_) return UnlockStatus::kNoChallenge;
  outstanding_ = false;  // one answer per challenge: a replayed answer never matches a new one
  uint8_t want[kDigestBytes];
  unlock_response(secret_, glove_id_, challenge_, want);
  if (n != kDigestBytes || !equal_constant_time(want, response, kDigestBytes)) {
    ++failures_;
    return UnlockStatus::kWrongResponse;
  }
  unlocked_ = true;
  return UnlockStatus::kOk;
}

}  // namespace fh
