// The byte layouts of prepared scenes on disk (train/prepared_cache.h, train/loop_scenes.h): a little-endian writer
// and a bounds-checked reader of plain values, arrays and Eigen matrices, the shared pieces (cameras, tensors), the
// hash the entries' checksums and the caches' keys use, and the fingerprint of a dataset's scene folders.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <cstring>
#include <span>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "autodiff/tensor.h"
#include "geom/camera.h"

namespace mvhr::train::layout {

using ad::Index;
using ad::Tensorf;

// 64-bit hash of bytes (FNV-1a's prime on 8-byte words in four interleaved lanes: several GB/s).
std::uint64_t hash_bytes(const char* p, std::size_t n, std::uint64_t h = 1469598103934665603ull);
// 16 lower-case hex digits.
std::string hex(std::uint64_t v);
// Folds into h every regular file under <dataset_dir>/<name> for each name: its path relative to the scene folder,
// its size, the whole of its bytes for .json files and small files, the first and last 4 KiB of the others.
// Timestamps play no part. std::runtime_error naming a file that cannot be read.
void hash_scene_folders(std::uint64_t& h, const std::string& dataset_dir, const std::vector<std::string>& names);

class Out {
 public:
  std::string bytes;
  template <class T>
  void pod(const T& v) {
    static_assert(std::is_arithmetic_v<T>);
    bytes.append(reinterpret_cast<const char*>(&v), sizeof v);
  }
  void count(std::size_t n) { pod(std::uint64_t(n)); }
  void str(const std::string& s) {
    count(s.size());
    bytes.append(s);
  }
  template <class T>
  void array(const T* p, std::size_t n) {
    static_assert(std::is_arithmetic_v<T>);
    count(n);
    if (n > 0) bytes.append(reinterpret_cast<const char*>(p), n * sizeof(T));
  }
  template <class T>
  void vec(const std::vector<T>& v) {
    array(v.data(), v.size());
  }
  template <class M>
  void matrix(const M& m) {  // rows, cols, then the values in the matrix's storage order
    pod(std::int64_t(m.rows()));
    pod(std::int64_t(m.cols()));
    array(m.data(), std::size_t(m.size()));
  }
};

class In {
 public:
  In(std::span<const char> b, const std::string& source) : p_(b.data()), end_(b.data() + b.size()), src_(source) {}
  template <class T>
  T pod() {
    need(sizeof(T));
    T v;
    std::memcpy(&v, p_, sizeof v);
    p_ += sizeof v;
    return v;
  }
  std::size_t count(std::size_t element_size) {
    const std::uint64_t n = pod<std::uint64_t>();
    if (element_size > 0 && n > std::uint64_t(end_ - p_) / element_size) fail("a length beyond the end");
    return std::size_t(n);
  }
  std::string str() {
    const std::size_t n = count(1);
    std::string s(p_, n);
    p_ += n;
    return s;
  }
  template <class T>
  void array_into(T* dst, std::size_t expected) {
    const std::size_t n = count(sizeof(T));
    if (n != expected) fail("an array of " + std::to_string(n) + " values where " + std::to_string(expected) + " fit");
    if (n > 0) std::memcpy(dst, p_, n * sizeof(T));  // an empty tensor's data() may be null
    p_ += n * sizeof(T);
  }
  template <class T>
  std::vector<T> vec() {
    const std::size_t n = count(sizeof(T));
    std::vector<T> v(n);
    if (n > 0) std::memcpy(v.data(), p_, n * sizeof(T));
    p_ += n * sizeof(T);
    return v;
  }
  template <class M>
  M matrix() {
    const auto r = pod<std::int64_t>(), c = pod<std::int64_t>();
    if (r < 0 || c < 0 || (c > 0 && r > std::int64_t(end_ - p_) / c)) fail("a matrix size beyond the end");
    if (M::RowsAtCompileTime > 0 && r != M::RowsAtCompileTime) fail("a matrix of the wrong shape");
    if (M::ColsAtCompileTime > 0 && c != M::ColsAtCompileTime) fail("a matrix of the wrong shape");
    M m(r, c);
    array_into(m.data(), std::size_t(r * c));
    return m;
  }
  bool done() const { return p_ == end_; }
  std::size_t left() const { return std::size_t(end_ - p_); }
  [[noreturn]] void fail(const std::string& what) const {
    throw std::runtime_error(src_ + ": prepared scene: " + what + " (a corrupt or foreign file)");
  }

 private:
  void need(std::size_t n) const {
    if (std::size_t(end_ - p_) < n) fail("truncated");
  }
  const char* p_;
  const char* end_;
  std::string src_;
};

void put(Out& o, const geom::Camera& c);
geom::Camera get_camera(In& in);
void put(Out& o, const Tensorf& t);
Tensorf get_tensor(In& in);
// A float tensor stored as bytes where that is exact: values k / 255.f (an 8-bit image read as floats) or the
// integers 0..255 (0/1 masks) take one byte each, any other tensor its floats. Read back bit for bit.
void put_coded(Out& o, const Tensorf& t);
Tensorf get_coded(In& in);

}  // namespace mvhr::train::layout
