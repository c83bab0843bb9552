#include "train/prepared_cache.h"

#include <fcntl.h>
#include <omp.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>
#include <stdexcept>
#include <type_traits>

#include <yaml-cpp/yaml.h>

#include "train/config.h"
#include "util/atomic_file.h"
#include "util/log.h"

namespace mvhr::train {

namespace fs = std::filesystem;

static_assert(std::endian::native == std::endian::little, "the prepared-scene layout is little-endian");

namespace {

constexpr char kMagic[8] = {'M', 'V', 'H', 'R', 'P', 'R', 'E', 'P'};
constexpr std::uint32_t kLayoutVersion = 3;  // raise with any change to the layout, the checksum or what is kept

// 64-bit hash of bytes: FNV-1a's prime on 8-byte words in four interleaved lanes (no chain of dependent multiplies
// across the whole buffer, so it runs at several GB/s), the lanes and the tail bytes folded at the end.
std::uint64_t hash_bytes(const char* p, std::size_t n, std::uint64_t h = 1469598103934665603ull) {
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

// ---- the layout ----------------------------------------------------------------------------------------------------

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
  const std::string& src_;
};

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

void put(Out& o, const scene::ViewDetections& d) {
  o.str(d.joint_set);
  o.count(d.persons.size());
  for (const auto& [id, joints] : d.persons) {
    o.pod(std::int32_t(id));
    o.count(joints.size());
    for (const scene::Detection2d& j : joints) o.pod(j.u), o.pod(j.v), o.pod(j.confidence);
  }
}
scene::ViewDetections get_detections(In& in) {
  scene::ViewDetections d;
  d.joint_set = in.str();
  const std::size_t n = in.count(4);
  for (std::size_t k = 0; k < n; ++k) {
    const int id = in.pod<std::int32_t>();
    std::vector<scene::Detection2d>& v = d.persons[id];
    v.resize(in.count(24));
    for (scene::Detection2d& j : v) j.u = in.pod<double>(), j.v = in.pod<double>(), j.confidence = in.pod<double>();
  }
  return d;
}

void put(Out& o, const std::map<std::string, std::map<int, std::vector<scene::Keypoint2d>>>& kp) {
  o.count(kp.size());
  for (const auto& [view, per] : kp) {
    o.str(view);
    o.count(per.size());
    for (const auto& [id, joints] : per) {
      o.pod(std::int32_t(id));
      o.count(joints.size());
      for (const scene::Keypoint2d& k : joints) o.pod(k.u), o.pod(k.v), o.pod(std::int32_t(k.visible));
    }
  }
}
std::map<std::string, std::map<int, std::vector<scene::Keypoint2d>>> get_keypoints(In& in) {
  std::map<std::string, std::map<int, std::vector<scene::Keypoint2d>>> kp;
  const std::size_t nv = in.count(8);
  for (std::size_t a = 0; a < nv; ++a) {
    auto& per = kp[in.str()];
    const std::size_t np = in.count(4);
    for (std::size_t b = 0; b < np; ++b) {
      std::vector<scene::Keypoint2d>& v = per[in.pod<std::int32_t>()];
      v.resize(in.count(20));
      for (scene::Keypoint2d& k : v) k.u = in.pod<double>(), k.v = in.pod<double>(), k.visible = in.pod<std::int32_t>();
    }
  }
  return kp;
}

template <class M>
void put_map(Out& o, const std::map<int, M>& m) {
  o.count(m.size());
  for (const auto& [id, x] : m) o.pod(std::int32_t(id)), o.matrix(x);
}
template <class M>
std::map<int, M> get_map(In& in) {
  std::map<int, M> m;
  const std::size_t n = in.count(4);
  for (std::size_t k = 0; k < n; ++k) {
    const int id = in.pod<std::int32_t>();
    m[id] = in.matrix<M>();
  }
  return m;
}

void put(Out& o, const ViewData& v) {
  put(o, v.camera);
  put(o, v.image), put(o, v.mask), put(o, v.valid);
  o.pod(v.valid_fraction);
  o.matrix(v.instances);
  o.pod(std::uint8_t(v.detections.has_value()));
  if (v.detections) put(o, *v.detections);
  o.pod(std::int32_t(v.feature_width)), o.pod(std::int32_t(v.feature_height));
  o.vec(v.depth);
  o.matrix(v.geo), o.matrix(v.pose), o.matrix(v.app), o.matrix(v.orient), o.matrix(v.centre);
}
ViewData get_view(In& in) {
  ViewData v;
  v.camera = get_camera(in);
  v.image = get_tensor(in), v.mask = get_tensor(in), v.valid = get_tensor(in);
  v.valid_fraction = in.pod<double>();
  v.instances = in.matrix<scene::InstanceMap>();
  if (in.pod<std::uint8_t>()) v.detections = get_detections(in);
  v.feature_width = in.pod<std::int32_t>(), v.feature_height = in.pod<std::int32_t>();
  v.depth = in.vec<float>();
  v.geo = in.matrix<fusion::RowMatrixXf>(), v.pose = in.matrix<fusion::RowMatrixXf>();
  v.app = in.matrix<fusion::RowMatrixXf>(), v.orient = in.matrix<fusion::RowMatrixXf>();
  v.centre = in.matrix<fusion::RowMatrixXf>();
  return v;
}

// A field added to these structs must be added to the layout (and kLayoutVersion raised): these sizes stop the
// build until it is.
static_assert(sizeof(ViewData) == 680, "ViewData changed: serialise the new field in train/prepared_cache.cc");
// Not serialised: inst.map_stats (the instance maps' render counts, read from timing.json at inference, which does
// not go through the cache; a scene read back has zeros there).
static_assert(sizeof(Stage3Scene) == 1224, "Stage3Scene changed: serialise the new field in train/prepared_cache.cc");

nlohmann::json summary_json(const PreparedSummary& s) {
  std::vector<double> root(s.root_sum.data(), s.root_sum.data() + 9);
  return {{"name", s.name},
          {"views", s.views},
          {"token_features", s.token_features},
          {"sample_features", s.sample_features},
          {"inv_frame_scale", s.inv_frame_scale},
          {"root_sum", root},
          {"has_smpl", s.has_smpl},
          {"labelled_tokens", s.labelled_tokens},
          {"human_tokens", s.human_tokens},
          {"persons", s.persons}};
}
PreparedSummary summary_from_json(const nlohmann::json& j) {
  PreparedSummary s;
  s.name = j.at("name").get<std::string>();
  s.views = j.at("views").get<int>();
  s.token_features = j.at("token_features").get<int>();
  s.sample_features = j.at("sample_features").get<int>();
  s.inv_frame_scale = j.at("inv_frame_scale").get<double>();
  const std::vector<double> r = j.at("root_sum").get<std::vector<double>>();
  if (r.size() != 9) throw std::runtime_error("root_sum: expected 9 numbers");
  std::copy(r.begin(), r.end(), s.root_sum.data());
  s.has_smpl = j.at("has_smpl").get<bool>();
  s.labelled_tokens = j.at("labelled_tokens").get<double>();
  s.human_tokens = j.at("human_tokens").get<double>();
  s.persons = j.at("persons").get<double>();
  return s;
}

// A file's bytes read with read(2) (its first `limit` bytes, or all of it); nothing when it does not exist. (An entry
// is read once, front to back: on the machines measured, read(2) into a buffer took a fifth of the time of mapping
// the file, whose page faults or MAP_POPULATE cost more than the copy; docs/experiments.md.) The buffer is not
// zeroed first: the read fills it.
class FileBytes {
 public:
  explicit FileBytes(const std::string& path, std::uint64_t limit = ~std::uint64_t(0)) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
      if (errno == ENOENT) return;
      throw std::runtime_error(path + ": cannot open: " + std::strerror(errno));
    }
    struct stat st {};
    if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
      ::close(fd);
      throw std::runtime_error(path + ": not a regular file");
    }
    file_size_ = std::uint64_t(st.st_size);
    size_ = std::size_t(std::min(file_size_, limit));
    bytes_.reset(new char[std::max<std::size_t>(size_, 1)]);
    std::size_t got = 0;
    while (got < size_) {
      const ssize_t r = ::read(fd, bytes_.get() + got, size_ - got);
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) {
        const int err = errno;
        ::close(fd);
        throw std::runtime_error(path +
                                 ": read failed: " + (r == 0 ? std::string("early end of file") : std::strerror(err)));
      }
      got += std::size_t(r);
    }
    ::close(fd);
    exists_ = true;
  }
  bool exists() const { return exists_; }
  std::uint64_t file_size() const { return file_size_; }
  std::span<const char> bytes() const { return {bytes_.get(), size_}; }

 private:
  std::unique_ptr<char[]> bytes_;
  std::size_t size_ = 0;
  std::uint64_t file_size_ = 0;
  bool exists_ = false;
};

struct Entry {
  PreparedSummary summary;
  std::span<const char> payload;  // empty when only the header was read
};

// Every header is smaller than this (a key, a scene name and a few numbers): the summary reads no more.
constexpr std::uint64_t kHeaderBytes = 64 << 10;

enum class Read { kSummary, kPayload, kCheckedPayload };

// An entry's header, checked against the key and the file's size; `b` is the file (or, for kSummary, at least its
// header). kSummary parses the summary, kPayload returns the payload unchecked, kCheckedPayload checks its checksum.
Entry parse_entry(std::span<const char> b, std::uint64_t file_size, const std::string& key, const std::string& source,
                  Read what) {
  In in(b, source);
  for (char c : kMagic)
    if (in.pod<char>() != c) in.fail("not a prepared scene");
  const auto version = in.pod<std::uint32_t>();
  if (version != kLayoutVersion)
    in.fail("layout version " + std::to_string(version) + ", this build reads " + std::to_string(kLayoutVersion));
  if (in.str() != key) in.fail("written for another key");
  Entry e;
  const std::string summary = in.str();
  if (what == Read::kSummary) try {
      e.summary = summary_from_json(nlohmann::json::parse(summary));
    } catch (const std::exception& ex) {
      in.fail(std::string("summary: ") + ex.what());
    }
  const auto size = in.pod<std::uint64_t>(), checksum = in.pod<std::uint64_t>();
  const std::uint64_t header = b.size() - in.left();
  if (file_size - header != size)
    in.fail("truncated (" + std::to_string(file_size - header) + " of " + std::to_string(size) + " bytes)");
  if (what == Read::kSummary) return e;
  e.payload = b.subspan(header);
  if (what == Read::kCheckedPayload && hash_bytes(e.payload.data(), e.payload.size()) != checksum)
    in.fail("checksum mismatch");
  return e;
}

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

nlohmann::json prepared_summary_json(const PreparedSummary& s) { return summary_json(s); }
PreparedSummary prepared_summary_from_json(const nlohmann::json& j) { return summary_from_json(j); }

PreparedSummary summarise(const Stage3Scene& s, double tau_h) {
  PreparedSummary out;
  out.name = s.name;
  out.views = int(s.views.size());
  out.inv_frame_scale = 1.0 / s.frame.s;
  for (const Eigen::Matrix3d& q : s.gt_root) out.root_sum += s.frame.R.transpose() * q;
  out.has_smpl = !s.smpl.empty();
  std::set<int> ids;
  for (std::size_t t = 0; t < s.labels3d.size(); ++t) {
    if (s.labels3d[t] > 0) out.labelled_tokens += 1, ids.insert(s.labels3d[t]);
    out.human_tokens += s.h[Index(t)] > tau_h;
  }
  out.persons = double(ids.size());
  return out;
}

std::string serialize_scene(const Stage3Scene& s) {
  Out o;
  o.str(s.name), o.str(s.dir);
  o.count(s.views.size());
  for (const ViewData& v : s.views) put(o, v);
  put(o, s.ft), put(o, s.p), put(o, s.h), put(o, s.orient);
  o.count(s.centres.size());
  for (const fusion::CentreSample& c : s.centres) o.pod(c.token), o.pod(c.view), o.pod(c.pixel[0]), o.pod(c.pixel[1]);
  o.pod(std::uint8_t(s.up.has_value()));
  if (s.up) o.matrix(*s.up);
  put(o, s.means), put(o, s.log_scales), put(o, s.quats), put(o, s.opacity_logits), put(o, s.sh);
  o.vec(s.labels3d);
  o.pod(std::int32_t(s.num_gt_labels));
  o.vec(s.inst.labels);
  o.count(s.inst.view_maps.size());
  for (const scene::InstanceMap& m : s.inst.view_maps) o.matrix(m);
  o.pod(std::int32_t(s.num_clusters));
  o.pod(s.frame.s), o.matrix(s.frame.R), o.matrix(s.frame.t);
  put_map(o, s.joints), put_map(o, s.joints_w);
  put(o, s.keypoints2d);
  o.count(s.gt_cameras.size());
  for (const geom::Camera& c : s.gt_cameras) put(o, c);
  o.count(s.gt_root.size());
  for (const Eigen::Matrix3d& r : s.gt_root) o.matrix(r);
  put_map(o, s.root);
  o.count(s.smpl.size());
  for (const auto& [id, t] : s.smpl) o.pod(std::int32_t(id)), o.vec(t.body_rot), o.vec(t.betas);
  return std::move(o.bytes);
}

Stage3Scene deserialize_scene(std::span<const char> bytes, const std::string& source) {
  In in(bytes, source);
  Stage3Scene s;
  s.name = in.str(), s.dir = in.str();
  s.views.resize(in.count(8));
  for (ViewData& v : s.views) v = get_view(in);
  s.ft = get_tensor(in), s.p = get_tensor(in), s.h = get_tensor(in), s.orient = get_tensor(in);
  s.centres.resize(in.count(24));
  for (fusion::CentreSample& c : s.centres) {
    c.token = in.pod<std::int32_t>(), c.view = in.pod<std::int32_t>();
    c.pixel[0] = in.pod<double>(), c.pixel[1] = in.pod<double>();
  }
  if (in.pod<std::uint8_t>()) s.up = in.matrix<Eigen::Vector3d>();
  s.means = get_tensor(in), s.log_scales = get_tensor(in), s.quats = get_tensor(in);
  s.opacity_logits = get_tensor(in), s.sh = get_tensor(in);
  s.labels3d = in.vec<std::int32_t>();
  s.num_gt_labels = in.pod<std::int32_t>();
  s.inst.labels = in.vec<std::int32_t>();
  s.inst.view_maps.resize(in.count(16));
  for (scene::InstanceMap& m : s.inst.view_maps) m = in.matrix<scene::InstanceMap>();
  s.num_clusters = in.pod<std::int32_t>();
  s.frame.s = in.pod<double>(), s.frame.R = in.matrix<Eigen::Matrix3d>(), s.frame.t = in.matrix<Eigen::Vector3d>();
  s.joints = get_map<Eigen::MatrixX3d>(in), s.joints_w = get_map<Eigen::MatrixX3d>(in);
  s.keypoints2d = get_keypoints(in);
  s.gt_cameras.resize(in.count(8));
  for (geom::Camera& c : s.gt_cameras) c = get_camera(in);
  s.gt_root.resize(in.count(16));
  for (Eigen::Matrix3d& r : s.gt_root) r = in.matrix<Eigen::Matrix3d>();
  s.root = get_map<Eigen::Matrix3d>(in);
  const std::size_t n = in.count(4);
  for (std::size_t k = 0; k < n; ++k) {
    Stage3Scene::SmplTarget& t = s.smpl[in.pod<std::int32_t>()];
    t.body_rot = in.vec<float>();
    t.betas = in.vec<float>();
  }
  if (!in.done()) in.fail("bytes after the last field");
  return s;
}

PreparedCache::PreparedCache(const std::string& root, std::string key) : dir_(root + "/" + key), key_(std::move(key)) {}

void PreparedCache::discard(const std::string& path, const std::string& why) const {
  const int n = discarded_.fetch_add(1) + 1;
  if (n <= 5)
    MVHR_LOG(WARN) << why << "; removed, the scene is prepared again";
  else if (n == 6)
    MVHR_LOG(WARN) << dir_ << ": more entries unreadable; removed and prepared again without a warning each";
  std::error_code ec;
  fs::remove(path, ec);
}

std::string PreparedCache::path(const std::string& scene) const { return dir_ + "/" + scene + ".scene"; }

std::optional<PreparedSummary> PreparedCache::summary(const std::string& scene, bool remove_corrupt) const {
  const std::string p = path(scene);
  const FileBytes m(p, kHeaderBytes);
  if (!m.exists()) return std::nullopt;
  auto corrupt = [&](const std::runtime_error& e) {
    if (remove_corrupt) discard(p, e.what());
    return std::nullopt;
  };
  try {
    return parse_entry(m.bytes(), m.file_size(), key_, p, Read::kSummary).summary;
  } catch (const std::runtime_error& e) {
    if (m.file_size() <= kHeaderBytes) return corrupt(e);
  }
  try {  // a header longer than the first read (an uncommonly long scene name): the whole file before judging it
    const FileBytes all(p);
    return parse_entry(all.bytes(), all.file_size(), key_, p, Read::kSummary).summary;
  } catch (const std::runtime_error& e) {
    return corrupt(e);
  }
}

std::optional<Stage3Scene> PreparedCache::load(const std::string& scene, bool verify) const {
  const std::string p = path(scene);
  const FileBytes m(p);
  if (!m.exists()) return std::nullopt;
  try {
    const Entry e = parse_entry(m.bytes(), m.file_size(), key_, p, verify ? Read::kCheckedPayload : Read::kPayload);
    return deserialize_scene(e.payload, p);
  } catch (const std::runtime_error& e) {
    discard(p, e.what());
    return std::nullopt;
  }
}

void PreparedCache::store(const std::string& scene, const Stage3Scene& s, const PreparedSummary& summary) const {
  const std::string payload = serialize_scene(s);
  Out h;
  for (char c : kMagic) h.pod(c);
  h.pod(kLayoutVersion);
  h.str(key_);
  h.str(summary_json(summary).dump());
  h.pod(std::uint64_t(payload.size()));
  h.pod(hash_bytes(payload.data(), payload.size()));
  fs::create_directories(dir_);
  write_file_atomic(path(scene), [&](std::ostream& os) {
    os.write(h.bytes.data(), std::streamsize(h.bytes.size()));
    os.write(payload.data(), std::streamsize(payload.size()));
  });
}

std::string prepared_cache_key(const Stage3Options& o, const std::vector<std::string>& names) {
  std::uint64_t h = hash_bytes("mvhr prepared stage-3 scenes", 28);
  h = hash_bytes(reinterpret_cast<const char*>(&kLayoutVersion), sizeof kLayoutVersion, h);
  const std::string ck = read_file(o.init_from, std::uint64_t(1) << 34);
  h = hash_bytes(ck.data(), ck.size(), h);
  // The options that shape the preparation: all but the sections only the loop and the evaluation read.
  YAML::Node cfg = YAML::Load(to_yaml(o, false));
  for (const char* k :
       {"name", "init_from", "test_time", "baseline", "scoring", "eval", "eval_split", "clip_grad_norm", "prepared"})
    cfg.remove(k);
  cfg["data"].remove("max_val_scenes");  // the training scenes are the names below; the other splits play no part
  cfg["data"].remove("max_test_scenes");
  cfg["data"].remove("max_train_scenes");
  const std::string targets = cfg["loss"]["targets_frame"].as<std::string>();
  const std::string seed = cfg["train"]["seed"].as<std::string>();
  cfg.remove("loss");
  cfg.remove("train");
  YAML::Emitter e;
  e << cfg;
  // Of the loss, what the prepared scene holds depends on: the targets' frame, and whether the silhouette term
  // (the only reader of the ground-truth instance maps) is on.
  const std::string silhouette = o.loss.lambda_seg > 0 ? "on" : "off";
  const std::string opts = std::string(e.c_str()) + "\nloss.targets_frame=" + targets +
                           "\nloss.silhouette=" + silhouette + "\ntrain.seed=" + seed;
  h = hash_bytes(opts.data(), opts.size(), h);
  for (const std::string& n : names) {
    const fs::path dir = fs::path(o.data.dir) / n;
    std::vector<fs::path> files;
    for (const auto& f : fs::recursive_directory_iterator(dir))
      if (f.is_regular_file()) files.push_back(f.path());
    std::sort(files.begin(), files.end());
    h = hash_bytes(n.data(), n.size(), h);
    for (const fs::path& f : files) hash_file_fingerprint(h, f, fs::relative(f, dir).string());
  }
  return hex(h);
}

StreamedScenes::StreamedScenes(const PreparedCache& cache, std::vector<std::string> names, std::size_t capacity)
    : cache_(cache),
      names_(std::move(names)),
      capacity_(std::max<std::size_t>(1, capacity)),
      verified_(names_.size(), 0) {
  thread_ = std::thread([this] { worker(); });
}

StreamedScenes::~StreamedScenes() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

std::shared_ptr<const Stage3Scene> StreamedScenes::read(int k) const {
  const std::string& n = names_[std::size_t(k)];
  // Entries are written once, atomically (a rewrite is a new file): one checksum per entry and run is enough.
  bool verified;
  {
    std::lock_guard<std::mutex> lock(mu_);
    verified = verified_[std::size_t(k)] != 0;
  }
  std::optional<Stage3Scene> s = cache_.load(n, !verified);
  if (s) {
    std::lock_guard<std::mutex> lock(mu_);
    verified_[std::size_t(k)] = 1;
  }
  if (!s)
    throw std::runtime_error(cache_.path(n) +
                             ": the prepared scene is missing or corrupt while training (another "
                             "process removed it?); run again to prepare it");
  return std::make_shared<const Stage3Scene>(std::move(*s));
}

void StreamedScenes::evict_locked() {
  // Keep the scenes the loop asks for next (read or not); drop the least recently used others beyond the capacity.
  while (held_.size() > capacity_) {
    int victim = -1;
    std::uint64_t oldest = ~std::uint64_t(0);
    for (const auto& [k, p] : held_)
      if (!ahead_.count(k) && last_use_[k] < oldest) oldest = last_use_[k], victim = k;
    if (victim < 0) break;
    held_.erase(victim);
  }
}

void StreamedScenes::hold_locked(int k, std::shared_ptr<const Stage3Scene> s) {
  ++reads_;
  held_[k] = std::move(s);
  last_use_[k] = ++clock_;
  evict_locked();
  peak_ = std::max(peak_, held_.size());
}

void StreamedScenes::read_ahead(const std::vector<int>& upcoming) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    wanted_.clear();
    ahead_.clear();
    for (int k : upcoming) {
      if (ahead_.size() + 1 >= capacity_) break;  // room for the scene in use
      if (!ahead_.insert(k).second) continue;
      if (!held_.count(k)) wanted_.push_back(k);
    }
  }
  cv_.notify_all();
}

std::shared_ptr<const Stage3Scene> StreamedScenes::get(int k) {
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    if (error_) std::rethrow_exception(error_);
    if (auto it = held_.find(k); it != held_.end()) {
      last_use_[k] = ++clock_;
      return it->second;
    }
    if (std::find(pending_.begin(), pending_.end(), k) != pending_.end()) {
      ready_.wait(lock);
      continue;
    }
    // Not held nor being read: read it here (the worker reads the others).
    pending_.push_back(k);
    lock.unlock();
    std::shared_ptr<const Stage3Scene> s;
    try {
      s = read(k);
    } catch (...) {
      lock.lock();
      pending_.erase(std::find(pending_.begin(), pending_.end(), k));
      throw;
    }
    lock.lock();
    pending_.erase(std::find(pending_.begin(), pending_.end(), k));
    hold_locked(k, s);
    ready_.notify_all();
    return s;
  }
}

void StreamedScenes::worker() {
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    cv_.wait(lock, [&] { return stop_ || !wanted_.empty(); });
    if (stop_) return;
    const int k = wanted_.front();
    wanted_.pop_front();
    if (held_.count(k) || std::find(pending_.begin(), pending_.end(), k) != pending_.end()) continue;
    pending_.push_back(k);
    lock.unlock();
    std::shared_ptr<const Stage3Scene> s;
    std::exception_ptr err;
    try {
      s = read(k);
    } catch (...) {
      err = std::current_exception();
    }
    lock.lock();
    pending_.erase(std::find(pending_.begin(), pending_.end(), k));
    if (err)
      error_ = err;
    else
      hold_locked(k, s);
    ready_.notify_all();
  }
}

std::size_t StreamedScenes::peak_resident() const {
  std::lock_guard<std::mutex> lock(mu_);
  return peak_;
}

std::size_t StreamedScenes::reads() const {
  std::lock_guard<std::mutex> lock(mu_);
  return reads_;
}

}  // namespace mvhr::train
