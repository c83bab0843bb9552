// util/base64: RFC 4648's test vectors, round trips of every length, and refused input.
#include "util/base64.h"

#include <gtest/gtest.h>

#include <cstring>
#include <random>
#include <stdexcept>

namespace mvhr {
namespace {

std::vector<std::uint8_t> bytes(const std::string& s) { return {s.begin(), s.end()}; }

TEST(Base64, MatchesTheRfcTestVectors) {  // RFC 4648 section 10
  const std::pair<const char*, const char*> cases[] = {{"", ""},
                                                       {"f", "Zg=="},
                                                       {"fo", "Zm8="},
                                                       {"foo", "Zm9v"},
                                                       {"foob", "Zm9vYg=="},
                                                       {"fooba", "Zm9vYmE="},
                                                       {"foobar", "Zm9vYmFy"}};
  for (const auto& [plain, coded] : cases) {
    EXPECT_EQ(base64_encode(bytes(plain)), coded) << plain;
    EXPECT_EQ(base64_decode(coded), bytes(plain)) << coded;
  }
  EXPECT_EQ(base64_encode(std::vector<std::uint8_t>{0xfb, 0xff, 0xbf}), "+/+/");
}

TEST(Base64, RoundTripsEveryLengthAndFloatArrays) {
  std::mt19937 rng(3);
  for (std::size_t n = 0; n < 70; ++n) {
    std::vector<std::uint8_t> v(n);
    for (auto& b : v) b = std::uint8_t(rng());
    const std::string text = base64_encode(v);
    EXPECT_EQ(text.size(), (n + 2) / 3 * 4);
    EXPECT_EQ(base64_decode(text), v) << n;
  }
  const std::vector<float> f = {1.5f, -2.25f, 3e-8f};
  const std::vector<std::uint8_t> back = base64_decode(base64_of(std::span<const float>(f)));
  ASSERT_EQ(back.size(), f.size() * 4);
  float g[3];
  std::memcpy(g, back.data(), back.size());
  EXPECT_EQ(g[0], 1.5f);
  EXPECT_EQ(g[1], -2.25f);
  EXPECT_EQ(g[2], 3e-8f);
}

TEST(Base64, RefusesMalformedText) {
  EXPECT_THROW(base64_decode("Zm9"), std::invalid_argument);       // length
  EXPECT_THROW(base64_decode("Zm9*"), std::invalid_argument);      // alphabet
  EXPECT_THROW(base64_decode("Z==="), std::invalid_argument);      // padding too early
  EXPECT_THROW(base64_decode("Zg==Zm8="), std::invalid_argument);  // padding before the end
  EXPECT_THROW(base64_decode("Zg=a"), std::invalid_argument);      // a character after padding
}

}  // namespace
}  // namespace mvhr
