#include "train/byte_layout.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <filesystem>
#include <fstream>

namespace mvhr::train::layout {

namespace fs = std::filesystem;

static_assert(std::endian::native == std::endian::little, "the prepared-scene layouts are little-endian");

// 64-bit hash of bytes: FNV-1a's prime on 8-byte words in four interleaved lanes (no chain of dependent multiplies
// across the whole buffer, so it runs at several GB/s), the lanes and the tail bytes folded at the end.
std::uint64_t hash_bytes(const char* p, std::size_t n, std::uint64_t h) {
  constexpr std::uint64_t kPrime = 1099511628211ull;
  std::uint64_t lane[4] = {h, h ^ 0x9e3779b97f4a7c15ull, h ^ 0xbf58476d1ce4e5b9ull, h ^ 0x94d049bb133111ebull};
  std::size_t i = 0;
  for (; i + 32 <= n; i += 32)
    for (int k = 0; k < 4; ++k) {
      std::uint64_t w;
      std::memcpy(&w, p + i + 8 * std::size_t(k), 8);
      lane[k] = (lane[k] ^ w) * kPrime;
      lane[k] ^= lane[k] >> 29;
    }
  std::uint64_t out = h;
  for (std::uint64_t l : lane) out = (out ^ l) * kPrime;
  for (; i < n; ++i) out = (out ^ std::uint8_t(p[i])) * kPrime;
  return (out ^ std::uint64_t(n)) * kPrime;
}

std::string hex(std::uint64_t v) {
  static const char* d = "0123456789abcdef";
  std::string s(16, '0');
  for (int i = 15; i >= 0; --i, v >>= 4) s[std::size_t(i)] = d[v & 15];
  return s;
}

void put(Out& o, const geom::Camera& c) {
  o.str(c.name);
  o.pod(std::int32_t(c.width)), o.pod(std::int32_t(c.height));
  o.pod(c.fx), o.pod(c.fy), o.pod(c.cx), o.pod(c.cy);
  o.matrix(c.R), o.matrix(c.t);
  o.pod(std::uint8_t(c.dist.has_value()));
  if (c.dist)
    for (double d : *c.dist) o.pod(d);
}
geom::Camera get_camera(In& in) {
  geom::Camera c;
  c.name = in.str();
  c.width = in.pod<std::int32_t>(), c.height = in.pod<std::int32_t>();
  c.fx = in.pod<double>(), c.fy = in.pod<double>(), c.cx = in.pod<double>(), c.cy = in.pod<double>();
  c.R = in.matrix<Eigen::Matrix3d>(), c.t = in.matrix<Eigen::Vector3d>();
  if (in.pod<std::uint8_t>()) {
    std::array<double, 5> d;
    for (double& x : d) x = in.pod<double>();
    c.dist = d;
  }
  return c;
}

void put(Out& o, const Tensorf& t) {
  o.pod(std::int32_t(t.shape().rank()));
  for (int i = 0; i < t.shape().rank(); ++i) o.pod(std::int64_t(t.shape()[i]));
  o.array(t.data(), std::size_t(t.numel()));
}
Tensorf get_tensor(In& in) {
  const auto rank = in.pod<std::int32_t>();
  if (rank < 0 || rank > ad::Shape::kMaxRank) in.fail("a tensor rank of " + std::to_string(rank));
  std::vector<Index> dims(static_cast<std::size_t>(rank));
  for (Index& d : dims) d = Index(in.pod<std::int64_t>());
  if (rank == 0) {
    if (in.count(sizeof(float)) != 0) in.fail("values in a tensor without a shape");
    return Tensorf();
  }
  Tensorf t{ad::Shape(std::span<const Index>(dims))};
  in.array_into(t.data(), std::size_t(t.numel()));
  return t;
}

namespace {

enum Code : std::uint8_t { kFloats = 0, kOver255 = 1, kIntegers = 2 };

// The code that stores t exactly in bytes, or kFloats.
Code code_of(const Tensorf& t) {
  const float* v = t.data();
  const Index n = t.numel();
  auto exact = [&](auto decode) {
    for (Index i = 0; i < n; ++i) {
      const float x = v[i];
      if (!(x >= 0.f && x <= 255.f)) return false;
      const long k = std::lround(double(x) * 255.0);
      if (k < 0 || k > 255) return false;
      const float back = decode(std::uint8_t(k));
      if (std::memcmp(&back, &x, sizeof x) != 0) return false;
    }
    return true;
  };
  auto exact_int = [&] {
    for (Index i = 0; i < n; ++i) {
      const float x = v[i];
      if (!(x >= 0.f && x <= 255.f) || x != std::floor(x) || std::signbit(x)) return false;
    }
    return true;
  };
  if (n > 0 && exact_int()) return kIntegers;
  if (n > 0 && exact([](std::uint8_t k) { return float(k) / 255.f; })) return kOver255;
  return kFloats;
}

}  // namespace

void put_coded(Out& o, const Tensorf& t) {
  const Code c = code_of(t);
  o.pod(std::uint8_t(c));
  if (c == kFloats) return put(o, t);
  o.pod(std::int32_t(t.shape().rank()));
  for (int i = 0; i < t.shape().rank(); ++i) o.pod(std::int64_t(t.shape()[i]));
  std::vector<std::uint8_t> b(std::size_t(t.numel()));
  for (std::size_t i = 0; i < b.size(); ++i)
    b[i] = std::uint8_t(c == kIntegers ? long(t[Index(i)]) : std::lround(double(t[Index(i)]) * 255.0));
  o.vec(b);
}

Tensorf get_coded(In& in) {
  const auto c = in.pod<std::uint8_t>();
  if (c == kFloats) return get_tensor(in);
  if (c != kOver255 && c != kIntegers) in.fail("a tensor code of " + std::to_string(int(c)));
  const auto rank = in.pod<std::int32_t>();
  if (rank < 1 || rank > ad::Shape::kMaxRank) in.fail("a coded tensor rank of " + std::to_string(rank));
  std::vector<Index> dims(static_cast<std::size_t>(rank));
  for (Index& d : dims) {
    d = Index(in.pod<std::int64_t>());
    if (d < 0) in.fail("a negative tensor dimension");
  }
  const std::vector<std::uint8_t> b = in.vec<std::uint8_t>();
  Tensorf t{ad::Shape(std::span<const Index>(dims))};
  if (std::size_t(t.numel()) != b.size())
    in.fail("a coded tensor of " + std::to_string(b.size()) + " values where " + std::to_string(t.numel()) + " fit");
  for (std::size_t i = 0; i < b.size(); ++i) t[Index(i)] = c == kIntegers ? float(b[i]) : float(b[i]) / 255.f;
  return t;
}

namespace {

void hash_file_fingerprint(std::uint64_t& h, const fs::path& p, const std::string& rel) {
  const std::uint64_t size = fs::file_size(p);
  h = hash_bytes(rel.data(), rel.size(), h);
  h = hash_bytes(reinterpret_cast<const char*>(&size), sizeof size, h);
  std::ifstream f(p, std::ios::binary);
  if (!f) throw std::runtime_error(p.string() + ": cannot be read (for the prepared-scene cache key)");
  constexpr std::uint64_t kEdge = 4096;
  std::string buf;
  auto chunk = [&](std::uint64_t at, std::uint64_t n) {
    buf.resize(std::size_t(n));
    f.seekg(std::streamoff(at));
    f.read(buf.data(), std::streamsize(n));
    h = hash_bytes(buf.data(), std::size_t(f.gcount()), h);
  };
  if (p.extension() == ".json" || size <= 2 * kEdge) {
    chunk(0, size);
  } else {
    chunk(0, kEdge);
    chunk(size - kEdge, kEdge);
  }
}

}  // namespace

void hash_scene_folders(std::uint64_t& h, const std::string& dataset_dir, const std::vector<std::string>& names) {
  for (const std::string& n : names) {
    const fs::path dir = fs::path(dataset_dir) / n;
    std::vector<fs::path> files;
    for (const auto& f : fs::recursive_directory_iterator(dir))
      if (f.is_regular_file()) files.push_back(f.path());
    std::sort(files.begin(), files.end());
    h = hash_bytes(n.data(), n.size(), h);
    for (const fs::path& f : files) hash_file_fingerprint(h, f, fs::relative(f, dir).string());
  }
}

}  // namespace mvhr::train::layout
