// NumPy .npz archives: zip containers of .npy members (stored and deflated, data descriptors, ZIP64, CRC-32 checked).
// The arrays themselves, NpyArray and the .npy format, are in util/npy.h.
#pragma once

#include <map>
#include <string>
#include <string_view>

#include "util/npy.h"

namespace mvhr {

using NpzArrays = std::map<std::string, NpyArray>;  // key (member name without ".npy") -> array

// A whole .npz (zip) archive. Members not ending in ".npy" are skipped with a warning.
NpzArrays read_npz(const std::string& path);
NpzArrays parse_npz(std::string_view bytes, std::string_view source);
// Members "key.npy", stored (compress = false, like np.savez) or deflated (like np.savez_compressed).
void write_npz(const std::string& path, const NpzArrays& arrays, bool compress);  // atomic
std::string npz_bytes(const NpzArrays& arrays, bool compress);

// arrays.at(key) with an error naming `source`, the key and the keys that exist; also throws when the member is
// opaque (not a numeric array), naming its dtype.
const NpyArray& npz_get(const NpzArrays& arrays, std::string_view key, std::string_view source);

}  // namespace mvhr
