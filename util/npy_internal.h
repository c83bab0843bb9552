// Internal to util/npy.cc and util/npz.cc: the error helper and little-endian byte access both formats use.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace mvhr::npy_internal {

// Throws std::runtime_error("<source>: <what>").
[[noreturn]] void fail(std::string_view source, const std::string& what);

// Little-endian reads from raw bytes and appends to a byte string.
std::uint16_t get16(const unsigned char* p);
std::uint32_t get32(const unsigned char* p);
std::uint64_t get64(const unsigned char* p);
void put16(std::string& out, std::uint16_t v);
void put32(std::string& out, std::uint32_t v);

}  // namespace mvhr::npy_internal
