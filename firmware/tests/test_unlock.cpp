// The factory unlock's primitives against independent numbers: HMAC-SHA256
// from RFC 4231's test vectors (cases 1, 2 and 6: short key, text key, key
// longer than a block), and the unlock gate's one-answer-per-challenge rule.
#include <gtest/gtest.h>

#include <cstring>
#include <string>

#include "device/unlock.hpp"

namespace {

std::string hex(const uint8_t (&d)[fh::kDigestBytes]) {
  static const char* digits = "0123456789abcdef";
  std::string s;
  for (uint8_t b : d) {
    s += digits[b >> 4];
    s += digits[b & 15];
  }
  return s;
}

std::string hmac(const std::string& key, const std::string& msg) {
  uint8_t out[fh::kDigestBytes];
  fh::hmac_sha256(reinterpret_cast<const uint8_t*>(key.data()), key.size(),
                  reinterpret_cast<const uint8_t*>(msg.data()), msg.size(), out);
  return hex(out);
}

TEST(Unlock, HmacSha256MatchesRfc4231) {
  EXPECT_EQ(hmac(std::string(20, '\x0b'), "Hi There"),
            "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7");
  EXPECT_EQ(hmac("Jefe", "what do ya want for nothing?"),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
  EXPECT_EQ(hmac(std::string(131, '\xaa'), "Test Using Larger Than Block-Size Key - Hash Key First"),
            "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54");
}

void counting_random(uint8_t* out, size_t n) {
  static uint8_t next = 1;
  for (size_t i = 0; i < n; ++i) out[i] = next++;
}

TEST(Unlock, GateTakesOneAnswerPerChallenge) {
  uint8_t secret[fh::kUnlockSecretBytes];
  for (size_t i = 0; i < sizeof secret; ++i) secret[i] = static_cast<uint8_t>(i * 7 + 3);
  const uint8_t glove[fh::kGloveIdBytes] = {'F', 'H'};
  fh::UnlockGate gate(secret, glove, counting_random);
  uint8_t nonce[fh::kChallengeBytes];
  ASSERT_EQ(gate.challenge(nonce), fh::UnlockStatus::kOk);
  uint8_t answer[fh::kDigestBytes];
  fh::unlock_response(secret, glove, nonce, answer);
  EXPECT_EQ(gate.answer(answer, 31), fh::UnlockStatus::kWrongResponse);  // short
  EXPECT_EQ(gate.answer(answer, sizeof answer), fh::UnlockStatus::kNoChallenge);  // spent
  ASSERT_EQ(gate.challenge(nonce), fh::UnlockStatus::kOk);
  fh::unlock_response(secret, glove, nonce, answer);
  EXPECT_EQ(gate.answer(answer, sizeof answer), fh::UnlockStatus::kOk);
  EXPECT_TRUE(gate.unlocked());
  gate.lock();
  EXPECT_FALSE(gate.unlocked());
  EXPECT_EQ(gate.failures(), 1U);
  EXPECT_TRUE(fh::equal_constant_time(answer, answer, sizeof answer));
  uint8_t other[fh::kDigestBytes];
  std::memcpy(other, answer, sizeof other);
  other[0] ^= 1;
  EXPECT_FALSE(fh::equal_constant_time(answer, other, sizeof answer));
}

}  // namespace

namespace {

TEST(Unlock, SecretFilesParseAsExactly64HexDigits) {
  uint8_t s[fh::kUnlockSecretBytes];
  const std::string good = " 00112233445566778899aabbccddeeff\n00112233445566778899AABBCCDDEEFF\r\n";
  ASSERT_TRUE(fh::parse_secret_hex(good.data(), good.size(), s));
  EXPECT_EQ(s[0], 0x00);
  EXPECT_EQ(s[15], 0xFF);
  EXPECT_EQ(s[31], 0xFF);
  for (const std::string& bad : {good.substr(0, 64), good + "0", good + "00", std::string(63, 'a') + "g"}) {
    EXPECT_FALSE(fh::parse_secret_hex(bad.data(), bad.size(), s)) << bad;
  }
}

}  // namespace
