// Base64 (RFC 4648, standard alphabet, '=' padding): how binary arrays travel inside text files (the viewer's page).
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace mvhr {

std::string base64_encode(std::span<const std::uint8_t> bytes);
// Throws std::invalid_argument on a character outside the alphabet, a length that is not a multiple of 4, or
// misplaced padding.
std::vector<std::uint8_t> base64_decode(const std::string& text);

// The bytes of `values` in this machine's (little-endian) order, base64-encoded.
template <class T>
std::string base64_of(std::span<const T> values) {
  return base64_encode(
      std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(values.data()), values.size() * sizeof(T)));
}

}  // namespace mvhr
