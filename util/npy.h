// NumPy .npy arrays: NpyArray (raw bytes and header fields, dtype casts) and the .npy format, read and written.
#pragma once

#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <initializer_list>
#include <span>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

namespace mvhr {

// One array as stored in a .npy file: raw bytes plus the header fields. Errors are std::runtime_error naming
// `source` (the file and key), what was expected and what was found.
struct NpyArray {
  std::string dtype_descr;      // numpy dtype.str: "<f4", "<f8", "<i4", "<i8", "<u4", "|u1", "|b1", ...
  std::vector<int64_t> shape;   // empty = a 0-d scalar (1 element)
  bool fortran_order = false;   // data in column-major order
  std::vector<std::byte> data;  // numel() * item_size() bytes, in the header's byte and dimension order
  std::string source;           // "file.npz:key" for messages; set by the readers, optional otherwise
  // True for a member whose dtype is not one of the numeric types below (a pickled Python object '|O', a string
  // '<U7', a structured dtype): the readers keep its name, descr, shape and raw bytes so an archive holding such
  // members (official SMPL files carry 'bs_style', 'bs_type' and often a pickled sparse 'J_regressor') still loads;
  // the value accessors and npz_get throw for it, naming the dtype.
  bool opaque = false;

  int64_t numel() const;          // product of shape (1 for a scalar)
  std::size_t item_size() const;  // bytes per element; throws for an unsupported dtype

  // Element values in C (row-major) order, whatever the stored order and byte order. Supported stored types:
  // bool, int8/16/32/64, uint8/16/32/64, float32/64. to_int64 accepts floats only when every value is integral
  // and in range, and uint64 only below 2^63.
  std::vector<double> to_double() const;
  std::vector<float> to_float() const;
  std::vector<int64_t> to_int64() const;

  // Throws unless the dtype is supported, extents are >= 0 and data holds exactly numel() * item_size() bytes.
  void validate() const;
  // Throws unless shape matches `expected`; -1 in `expected` matches any extent.
  void check_shape(std::initializer_list<int64_t> expected) const;
  std::string shape_string() const;  // "(2, 3)" like numpy

  // A C-order array of native little-endian T (float, double, int32_t, int64_t, uint32_t, uint8_t, bool ...).
  template <class T>
  static NpyArray from(std::vector<int64_t> shape, std::span<const T> values);
  template <class T>
  static NpyArray from(std::vector<int64_t> shape, const std::vector<T>& values) {
    return from(std::move(shape), std::span<const T>(values));
  }
};

// numpy's dtype.str for a C++ arithmetic type: float -> "<f4", uint8_t -> "|u1", bool -> "|b1".
template <class T>
std::string npy_descr() {
  static_assert(std::is_arithmetic_v<T>, "npy arrays hold arithmetic types");
  if constexpr (std::is_same_v<T, bool>) {
    return "|b1";
  } else {
    const char kind = std::is_floating_point_v<T> ? 'f' : (std::is_signed_v<T> ? 'i' : 'u');
    return std::string(1, sizeof(T) == 1 ? '|' : '<') + kind + std::to_string(sizeof(T));
  }
}

// One .npy file's bytes -> array. `source` names it in errors.
NpyArray read_npy(std::string_view bytes, std::string_view source = "npy data");
NpyArray read_npy(std::span<const std::byte> bytes, std::string_view source = "npy data");
NpyArray read_npy_file(const std::string& path);
// An array -> .npy bytes, version 1.0 header padded exactly as numpy's np.save does (64-byte alignment).
std::string npy_bytes(const NpyArray& array);
void write_npy(const std::string& path, const NpyArray& array);  // atomic (write_file_atomic)

template <class T>
NpyArray NpyArray::from(std::vector<int64_t> shape, std::span<const T> values) {
  static_assert(std::endian::native == std::endian::little, "npy writer assumes a little-endian host");
  NpyArray a;
  a.dtype_descr = npy_descr<T>();
  a.shape = std::move(shape);
  a.data.resize(values.size() * sizeof(T));
  if (!values.empty()) std::memcpy(a.data.data(), values.data(), a.data.size());
  a.validate();
  return a;
}

}  // namespace mvhr
