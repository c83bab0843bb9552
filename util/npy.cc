#include "util/npy.h"

#include <climits>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>

#include "util/atomic_file.h"
#include "util/npy_internal.h"

namespace mvhr {

namespace npy_internal {

void fail(std::string_view source, const std::string& what) {
  throw std::runtime_error(std::string(source) + ": " + what);
}

uint16_t get16(const unsigned char* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }
uint32_t get32(const unsigned char* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) | (static_cast<uint32_t>(p[2]) << 16) |
         (static_cast<uint32_t>(p[3]) << 24);
}
uint64_t get64(const unsigned char* p) { return get32(p) | (static_cast<uint64_t>(get32(p + 4)) << 32); }

void put16(std::string& out, uint16_t v) {
  out += static_cast<char>(v & 0xff);
  out += static_cast<char>(v >> 8);
}
void put32(std::string& out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out += static_cast<char>((v >> (8 * i)) & 0xff);
}

}  // namespace npy_internal

using npy_internal::fail;
using npy_internal::get16;
using npy_internal::get32;
using npy_internal::put16;
using npy_internal::put32;

namespace {

// ---- dtypes ---------------------------------------------------------------------------------------------------

struct Dtype {
  char kind = 0;      // 'b' bool, 'i' signed, 'u' unsigned, 'f' float
  int size = 0;       // bytes
  bool swap = false;  // stored big-endian (on this little-endian host)
};

Dtype parse_descr(const std::string& descr, std::string_view source) {
  auto unsupported = [&]() -> Dtype {
    fail(source, "unsupported dtype '" + descr +
                     "'; expected one of |b1, |i1, <i2, <i4, <i8, |u1, <u2, <u4, <u8, <f4, <f8 (or big-endian '>')");
  };
  if (descr.size() < 3) return unsupported();
  const char order = descr[0];
  if (order != '<' && order != '>' && order != '|' && order != '=') return unsupported();
  Dtype d;
  d.kind = descr[1];
  const std::string digits = descr.substr(2);
  if (digits.size() != 1 || digits[0] < '1' || digits[0] > '8') return unsupported();
  d.size = digits[0] - '0';
  bool ok = false;
  switch (d.kind) {
    case 'b':
      ok = d.size == 1;
      break;
    case 'i':
    case 'u':
      ok = d.size == 1 || d.size == 2 || d.size == 4 || d.size == 8;
      break;
    case 'f':
      ok = d.size == 4 || d.size == 8;
      break;
    default:
      ok = false;
  }
  if (!ok) return unsupported();
  d.swap = order == '>' && d.size > 1;
  return d;
}

bool numeric_descr(const std::string& descr) {
  try {
    parse_descr(descr, "");
    return true;
  } catch (const std::runtime_error&) {
    return false;
  }
}

// Raw element bytes in native (little-endian) order.
inline void load_raw(const std::byte* p, const Dtype& d, unsigned char (&out)[8]) {
  const auto* src = reinterpret_cast<const unsigned char*>(p);
  const int n = d.size < 8 ? d.size : 8;
  for (int i = 0; i < n; ++i) out[i] = src[d.swap ? n - 1 - i : i];
}

double load_double(const std::byte* p, const Dtype& d) {
  unsigned char b[8];
  load_raw(p, d, b);
  switch (d.kind) {
    case 'b':
      return b[0] != 0 ? 1.0 : 0.0;
    case 'f':
      if (d.size == 4) {
        float v;
        std::memcpy(&v, b, 4);
        return v;
      } else {
        double v;
        std::memcpy(&v, b, 8);
        return v;
      }
    case 'i':
      switch (d.size) {
        case 1: {
          int8_t v;
          std::memcpy(&v, b, 1);
          return v;
        }
        case 2: {
          int16_t v;
          std::memcpy(&v, b, 2);
          return v;
        }
        case 4: {
          int32_t v;
          std::memcpy(&v, b, 4);
          return v;
        }
        default: {
          int64_t v;
          std::memcpy(&v, b, 8);
          return static_cast<double>(v);
        }
      }
    default:  // 'u'
      switch (d.size) {
        case 1:
          return b[0];
        case 2: {
          uint16_t v;
          std::memcpy(&v, b, 2);
          return v;
        }
        case 4: {
          uint32_t v;
          std::memcpy(&v, b, 4);
          return v;
        }
        default: {
          uint64_t v;
          std::memcpy(&v, b, 8);
          return static_cast<double>(v);
        }
      }
  }
}

// Integer and bool elements exactly; returns false for a uint64 >= 2^63.
bool load_int64(const std::byte* p, const Dtype& d, int64_t& out) {
  unsigned char b[8];
  load_raw(p, d, b);
  if (d.kind == 'b') {
    out = b[0] != 0 ? 1 : 0;
    return true;
  }
  if (d.kind == 'i') {
    switch (d.size) {
      case 1: {
        int8_t v;
        std::memcpy(&v, b, 1);
        out = v;
        return true;
      }
      case 2: {
        int16_t v;
        std::memcpy(&v, b, 2);
        out = v;
        return true;
      }
      case 4: {
        int32_t v;
        std::memcpy(&v, b, 4);
        out = v;
        return true;
      }
      default:
        std::memcpy(&out, b, 8);
        return true;
    }
  }
  uint64_t v = 0;
  switch (d.size) {
    case 1:
      v = b[0];
      break;
    case 2: {
      uint16_t w;
      std::memcpy(&w, b, 2);
      v = w;
      break;
    }
    case 4: {
      uint32_t w;
      std::memcpy(&w, b, 4);
      v = w;
      break;
    }
    default:
      std::memcpy(&v, b, 8);
  }
  if (v > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) return false;
  out = static_cast<int64_t>(v);
  return true;
}

// Calls f(c_index, stored_index) for every element, c_index running over C (row-major) order.
template <class F>
void for_each_c_order(const NpyArray& a, int64_t n, F f) {
  const std::size_t rank = a.shape.size();
  if (!a.fortran_order || rank <= 1) {
    for (int64_t i = 0; i < n; ++i) f(i, i);
    return;
  }
  std::vector<int64_t> fstride(rank), idx(rank, 0);
  int64_t s = 1;
  for (std::size_t k = 0; k < rank; ++k) {
    fstride[k] = s;
    s *= a.shape[k];
  }
  int64_t off = 0;
  for (int64_t i = 0; i < n; ++i) {
    f(i, off);
    for (std::size_t k = rank; k-- > 0;) {
      ++idx[k];
      off += fstride[k];
      if (idx[k] < a.shape[k]) break;
      off -= fstride[k] * a.shape[k];
      idx[k] = 0;
    }
  }
}

std::string shape_repr(const std::vector<int64_t>& shape) {
  std::string s = "(";
  for (std::size_t i = 0; i < shape.size(); ++i) {
    if (i > 0) s += ", ";
    s += std::to_string(shape[i]);
  }
  if (shape.size() == 1) s += ',';
  s += ')';
  return s;
}

// ---- npy header: a Python dict literal -------------------------------------------------------------------------

class HeaderParser {
 public:
  HeaderParser(std::string_view text, std::string_view source) : s_(text), source_(source) {}

  void parse(NpyArray& out) {
    bool have_descr = false, have_order = false, have_shape = false;
    skip_ws();
    expect('{');
    for (;;) {
      skip_ws();
      if (eat('}')) break;
      const std::string key = string_literal();
      skip_ws();
      expect(':');
      skip_ws();
      if (key == "descr") {
        if (peek() != '\'' && peek() != '"') error("a dtype string for 'descr' (structured dtypes are unsupported)");
        out.dtype_descr = string_literal();
        have_descr = true;
      } else if (key == "fortran_order") {
        out.fortran_order = boolean();
        have_order = true;
      } else if (key == "shape") {
        out.shape = tuple();
        have_shape = true;
      } else {
        error("only the keys 'descr', 'fortran_order' and 'shape', got '" + key + "'");
      }
      skip_ws();
      if (eat('}')) break;
      expect(',');
    }
    if (!have_descr || !have_order || !have_shape) error("all of 'descr', 'fortran_order' and 'shape'");
  }

 private:
  [[noreturn]] void error(const std::string& expected) {
    fail(source_, "malformed npy header \"" + std::string(s_) + "\": expected " + expected + " at offset " +
                      std::to_string(pos_));
  }
  char peek() const { return pos_ < s_.size() ? s_[pos_] : '\0'; }
  void skip_ws() {
    while (pos_ < s_.size() && (s_[pos_] == ' ' || s_[pos_] == '\t' || s_[pos_] == '\n' || s_[pos_] == '\r')) ++pos_;
  }
  bool eat(char c) {
    if (peek() != c) return false;
    ++pos_;
    return true;
  }
  void expect(char c) {
    if (!eat(c)) error(std::string("'") + c + "'");
  }
  std::string string_literal() {
    const char q = peek();
    if (q != '\'' && q != '"') error("a quoted string");
    ++pos_;
    const std::size_t start = pos_;
    while (pos_ < s_.size() && s_[pos_] != q) ++pos_;
    if (pos_ >= s_.size()) error("a closing quote");
    std::string v(s_.substr(start, pos_ - start));
    ++pos_;
    return v;
  }
  bool boolean() {
    if (s_.substr(pos_, 4) == "True") {
      pos_ += 4;
      return true;
    }
    if (s_.substr(pos_, 5) == "False") {
      pos_ += 5;
      return false;
    }
    error("True or False");
  }
  std::vector<int64_t> tuple() {
    std::vector<int64_t> dims;
    expect('(');
    for (;;) {
      skip_ws();
      if (eat(')')) break;
      if (peek() < '0' || peek() > '9') error("a non-negative integer extent");
      int64_t v = 0;
      while (peek() >= '0' && peek() <= '9') {
        if (v > (std::numeric_limits<int64_t>::max() - 9) / 10) error("an extent that fits in 64 bits");
        v = v * 10 + (s_[pos_++] - '0');
      }
      eat('L');  // Python 2 long literals
      dims.push_back(v);
      skip_ws();
      if (eat(')')) break;
      expect(',');
    }
    return dims;
  }

  std::string_view s_;
  std::string_view source_;
  std::size_t pos_ = 0;
};

}  // namespace

// ---- NpyArray ---------------------------------------------------------------------------------------------------

int64_t NpyArray::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

std::size_t NpyArray::item_size() const {
  return static_cast<std::size_t>(parse_descr(dtype_descr, source.empty() ? "npy array" : source).size);
}

std::string NpyArray::shape_string() const { return shape_repr(shape); }

void NpyArray::validate() const {
  const std::string_view src = source.empty() ? std::string_view("npy array") : std::string_view(source);
  const Dtype d = parse_descr(dtype_descr, src);
  int64_t n = 1;
  for (int64_t e : shape) {
    if (e < 0) fail(src, "negative extent in shape " + shape_repr(shape));
    if (e != 0 && n > std::numeric_limits<int64_t>::max() / d.size / e) {
      fail(src, "shape " + shape_repr(shape) + " is too large");
    }
    n *= e;
  }
  const uint64_t need = static_cast<uint64_t>(n) * static_cast<uint64_t>(d.size);
  if (need != data.size()) {
    fail(src, "shape " + shape_repr(shape) + " of dtype " + dtype_descr + " needs " + std::to_string(need) +
                  " bytes of data, got " + std::to_string(data.size()));
  }
}

void NpyArray::check_shape(std::initializer_list<int64_t> expected) const {
  bool ok = expected.size() == shape.size();
  std::string want = "(";
  std::size_t i = 0;
  for (int64_t e : expected) {
    if (i > 0) want += ", ";
    want += e < 0 ? std::string("*") : std::to_string(e);
    if (ok && e >= 0 && shape[i] != e) ok = false;
    ++i;
  }
  if (expected.size() == 1) want += ',';
  want += ')';
  if (!ok) fail(source.empty() ? "npy array" : source, "expected shape " + want + ", got " + shape_repr(shape));
}

std::vector<double> NpyArray::to_double() const {
  validate();
  const Dtype d = parse_descr(dtype_descr, source);
  const int64_t n = numel();
  std::vector<double> out(static_cast<std::size_t>(n));
  for_each_c_order(*this, n, [&](int64_t i, int64_t s) { out[i] = load_double(data.data() + s * d.size, d); });
  return out;
}

std::vector<float> NpyArray::to_float() const {
  validate();
  const Dtype d = parse_descr(dtype_descr, source);
  const int64_t n = numel();
  std::vector<float> out(static_cast<std::size_t>(n));
  for_each_c_order(
      *this, n, [&](int64_t i, int64_t s) { out[i] = static_cast<float>(load_double(data.data() + s * d.size, d)); });
  return out;
}

std::vector<int64_t> NpyArray::to_int64() const {
  validate();
  const std::string_view src = source.empty() ? std::string_view("npy array") : std::string_view(source);
  const Dtype d = parse_descr(dtype_descr, src);
  const int64_t n = numel();
  std::vector<int64_t> out(static_cast<std::size_t>(n));
  for_each_c_order(*this, n, [&](int64_t i, int64_t s) {
    const std::byte* p = data.data() + s * d.size;
    if (d.kind == 'f') {
      const double v = load_double(p, d);
      // 2^63 is exactly representable; anything >= it (or NaN/inf, or a fraction) is not an int64.
      if (!(v >= -9223372036854775808.0 && v < 9223372036854775808.0) || std::trunc(v) != v) {
        fail(src, "expected integer values, got " + std::to_string(v) + " at flat index " + std::to_string(i) +
                      " (dtype " + dtype_descr + ")");
      }
      out[i] = static_cast<int64_t>(v);
    } else if (!load_int64(p, d, out[i])) {
      fail(src, "value at flat index " + std::to_string(i) + " does not fit in int64 (dtype " + dtype_descr + ")");
    }
  });
  return out;
}

// ---- .npy -------------------------------------------------------------------------------------------------------

NpyArray read_npy(std::string_view bytes, std::string_view source) {
  static constexpr char kMagic[] = "\x93NUMPY";
  if (bytes.size() < 10) {
    fail(source, "truncated npy data: " + std::to_string(bytes.size()) + " bytes, the header alone needs >= 10");
  }
  if (bytes.substr(0, 6) != std::string_view(kMagic, 6)) {
    fail(source, "bad magic: expected \\x93NUMPY at the start of an .npy file");
  }
  const auto* u = reinterpret_cast<const unsigned char*>(bytes.data());
  const int major = u[6], minor = u[7];
  std::size_t header_len = 0, header_start = 0;
  if (major == 1) {
    header_len = get16(u + 8);
    header_start = 10;
  } else if (major == 2 || major == 3) {
    if (bytes.size() < 12) fail(source, "truncated npy header");
    header_len = get32(u + 8);
    header_start = 12;
  } else {
    fail(source, "unsupported npy format version " + std::to_string(major) + "." + std::to_string(minor) +
                     "; expected 1.0, 2.0 or 3.0");
  }
  if (header_start + header_len > bytes.size()) {
    fail(source, "truncated npy header: needs " + std::to_string(header_start + header_len) + " bytes, got " +
                     std::to_string(bytes.size()));
  }
  NpyArray a;
  a.source = std::string(source);
  HeaderParser(bytes.substr(header_start, header_len), source).parse(a);
  const std::string_view payload = bytes.substr(header_start + header_len);
  if (!numeric_descr(a.dtype_descr)) {  // kept as raw bytes; accessors throw (see NpyArray::opaque)
    a.opaque = true;
    a.data.resize(payload.size());
    if (!payload.empty()) std::memcpy(a.data.data(), payload.data(), payload.size());
    return a;
  }
  const Dtype d = parse_descr(a.dtype_descr, source);
  int64_t n = 1;
  for (int64_t e : a.shape) {
    if (e != 0 && n > std::numeric_limits<int64_t>::max() / d.size / e) {
      fail(source, "shape " + shape_repr(a.shape) + " is too large");
    }
    n *= e;
  }
  const uint64_t need = static_cast<uint64_t>(n) * static_cast<uint64_t>(d.size);
  if (payload.size() != need) {
    fail(source, std::string(payload.size() < need ? "truncated data: " : "unexpected trailing bytes: ") + "shape " +
                     shape_repr(a.shape) + " of dtype " + a.dtype_descr + " needs " + std::to_string(need) +
                     " bytes of data, got " + std::to_string(payload.size()));
  }
  a.data.resize(payload.size());
  if (!payload.empty()) std::memcpy(a.data.data(), payload.data(), payload.size());
  return a;
}

NpyArray read_npy(std::span<const std::byte> bytes, std::string_view source) {
  return read_npy(std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()), source);
}

NpyArray read_npy_file(const std::string& path) { return read_npy(read_file(path), path); }

std::string npy_bytes(const NpyArray& array) {
  array.validate();
  // Exactly numpy.lib.format._write_array_header: sorted keys, repr values, spare room for the growth axis, then
  // spaces and '\n' up to a 64-byte boundary.
  std::string header = "{'descr': '" + array.dtype_descr +
                       "', 'fortran_order': " + (array.fortran_order ? "True" : "False") +
                       ", 'shape': " + shape_repr(array.shape) + ", }";
  if (!array.shape.empty()) {
    const int64_t growth = array.fortran_order ? array.shape.back() : array.shape.front();
    const std::size_t digits = std::to_string(growth).size();
    if (digits < 21) header.append(21 - digits, ' ');
  }
  std::string out = "\x93NUMPY";
  const std::size_t hlen = header.size() + 1;
  std::size_t pad = 64 - ((8 + 2 + hlen) % 64);
  if (hlen + pad <= 0xffff) {
    out += '\x01';
    out += '\x00';
    put16(out, static_cast<uint16_t>(hlen + pad));
  } else {
    pad = 64 - ((8 + 4 + hlen) % 64);
    out += '\x02';
    out += '\x00';
    put32(out, static_cast<uint32_t>(hlen + pad));
  }
  out += header;
  out.append(pad, ' ');
  out += '\n';
  out.append(reinterpret_cast<const char*>(array.data.data()), array.data.size());
  return out;
}

void write_npy(const std::string& path, const NpyArray& array) {
  const std::string bytes = npy_bytes(array);
  write_file_atomic(path, bytes);
}

}  // namespace mvhr
