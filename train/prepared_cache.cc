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

#include "train/byte_layout.h"
#include "train/config.h"
#include "train/stage2_model.h"
#include "util/atomic_file.h"
#include "util/log.h"

namespace mvhr::train {

namespace fs = std::filesystem;

namespace {

using namespace layout;

constexpr char kMagic[8] = {'M', 'V', 'H', 'R', 'P', 'R', 'E', 'P'};
// Stage 3's layout: raise PreparedCache::kStage3Layout with any change to it, the checksum or what is kept.
constexpr std::uint32_t kLayoutVersion = PreparedCache::kStage3Layout;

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

nlohmann::json summary_to_json(const PreparedSummary& s) {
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
  nlohmann::json summary;
  std::span<const char> payload;  // empty when only the header was read
};

// Every header is smaller than this (a key, a scene name and a few numbers): the summary reads no more.
constexpr std::uint64_t kHeaderBytes = 64 << 10;

enum class Read { kSummary, kPayload, kCheckedPayload };

// An entry's header, checked against the layout, the key and the file's size; `b` is the file (or, for kSummary, at
// least its header). kSummary parses the summary, kPayload returns the payload unchecked, kCheckedPayload checks
// its checksum.
Entry parse_entry(std::span<const char> b, std::uint64_t file_size, std::uint32_t layout, const std::string& key,
                  const std::string& source, Read what) {
  In in(b, source);
  for (char c : kMagic)
    if (in.pod<char>() != c) in.fail("not a prepared scene");
  const auto version = in.pod<std::uint32_t>();
  if (version != layout)
    in.fail("layout version " + std::to_string(version) + ", this build reads " + std::to_string(layout));
  if (in.str() != key) in.fail("written for another key");
  Entry e;
  const std::string summary = in.str();
  if (what == Read::kSummary) try {
      e.summary = nlohmann::json::parse(summary);
      if (!e.summary.is_object()) throw std::runtime_error("not an object");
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

}  // namespace

nlohmann::json prepared_summary_json(const PreparedSummary& s) { return summary_to_json(s); }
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

PreparedCache::PreparedCache(const std::string& root, std::string key, std::uint32_t layout)
    : dir_(root + "/" + key), key_(std::move(key)), layout_(layout) {}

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

std::optional<nlohmann::json> PreparedCache::summary_json(const std::string& scene, bool remove_corrupt) const {
  const std::string p = path(scene);
  const FileBytes m(p, kHeaderBytes);
  if (!m.exists()) return std::nullopt;
  auto corrupt = [&](const std::runtime_error& e) {
    if (remove_corrupt) discard(p, e.what());
    return std::nullopt;
  };
  try {
    return parse_entry(m.bytes(), m.file_size(), layout_, key_, p, Read::kSummary).summary;
  } catch (const std::runtime_error& e) {
    if (m.file_size() <= kHeaderBytes) return corrupt(e);
  }
  try {  // a header longer than the first read (an uncommonly long scene name): the whole file before judging it
    const FileBytes all(p);
    return parse_entry(all.bytes(), all.file_size(), layout_, key_, p, Read::kSummary).summary;
  } catch (const std::runtime_error& e) {
    return corrupt(e);
  }
}

std::optional<PreparedSummary> PreparedCache::summary(const std::string& scene, bool remove_corrupt) const {
  const std::optional<nlohmann::json> j = summary_json(scene, remove_corrupt);
  if (!j) return std::nullopt;
  try {
    return summary_from_json(*j);
  } catch (const std::exception& e) {
    if (remove_corrupt) discard(path(scene), path(scene) + ": prepared scene: summary: " + e.what());
    return std::nullopt;
  }
}

bool PreparedCache::with_payload(const std::string& scene, bool verify,
                                 const std::function<void(std::span<const char>, const std::string&)>& use) const {
  const std::string p = path(scene);
  const FileBytes m(p);
  if (!m.exists()) return false;
  try {
    const Entry e =
        parse_entry(m.bytes(), m.file_size(), layout_, key_, p, verify ? Read::kCheckedPayload : Read::kPayload);
    use(e.payload, p);
    return true;
  } catch (const std::runtime_error& e) {
    discard(p, e.what());
    return false;
  }
}

std::optional<Stage3Scene> PreparedCache::load(const std::string& scene, bool verify) const {
  return load_as<Stage3Scene>(scene, verify, deserialize_scene);
}

void PreparedCache::store_payload(const std::string& scene, const std::string& payload,
                                  const nlohmann::json& summary) const {
  Out h;
  for (char c : kMagic) h.pod(c);
  h.pod(layout_);
  h.str(key_);
  h.str(summary.dump());
  h.pod(std::uint64_t(payload.size()));
  h.pod(hash_bytes(payload.data(), payload.size()));
  fs::create_directories(dir_);
  write_file_atomic(path(scene), [&](std::ostream& os) {
    os.write(h.bytes.data(), std::streamsize(h.bytes.size()));
    os.write(payload.data(), std::streamsize(payload.size()));
  });
}

void PreparedCache::store(const std::string& scene, const Stage3Scene& s, const PreparedSummary& summary) const {
  store_payload(scene, serialize_scene(s), summary_to_json(summary));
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
  hash_scene_folders(h, o.data.dir, names);
  return hex(h);
}

template <class T>
StreamedScenesOf<T>::StreamedScenesOf(const PreparedCache& cache, std::vector<std::string> names, std::size_t capacity,
                                      Decode decode, Remake remake)
    : cache_(cache),
      names_(std::move(names)),
      capacity_(std::max<std::size_t>(1, capacity)),
      decode_(std::move(decode)),
      remake_(std::move(remake)),
      verified_(names_.size(), 0) {
  if constexpr (std::is_same_v<T, Stage3Scene>)
    if (!decode_) decode_ = deserialize_scene;
  if (!decode_) throw std::logic_error("StreamedScenesOf: no decode function");
  thread_ = std::thread([this] { worker(); });
}

template <class T>
StreamedScenesOf<T>::~StreamedScenesOf() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

template <class T>
std::shared_ptr<const T> StreamedScenesOf<T>::read(int k) const {
  const std::string& n = names_[std::size_t(k)];
  // Entries are written once, atomically (a rewrite is a new file): one checksum per entry and run is enough.
  bool verified;
  {
    std::lock_guard<std::mutex> lock(mu_);
    verified = verified_[std::size_t(k)] != 0;
  }
  std::optional<T> s = cache_.load_as<T>(n, !verified, decode_);
  if (s) {
    std::lock_guard<std::mutex> lock(mu_);
    verified_[std::size_t(k)] = 1;
  }
  if (!s && remake_) {
    MVHR_LOG(WARN) << cache_.path(n) << ": prepared again while training";
    return std::make_shared<const T>(remake_(k));
  }
  if (!s)
    throw std::runtime_error(cache_.path(n) +
                             ": the prepared scene is missing or corrupt while training (another "
                             "process removed it?); run again to prepare it");
  return std::make_shared<const T>(std::move(*s));
}

template <class T>
void StreamedScenesOf<T>::evict_locked() {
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

template <class T>
void StreamedScenesOf<T>::hold_locked(int k, std::shared_ptr<const T> s) {
  ++reads_;
  held_[k] = std::move(s);
  last_use_[k] = ++clock_;
  evict_locked();
  peak_ = std::max(peak_, held_.size());
}

template <class T>
void StreamedScenesOf<T>::read_ahead(const std::vector<int>& upcoming) {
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

template <class T>
std::shared_ptr<const T> StreamedScenesOf<T>::get(int k) {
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
    std::shared_ptr<const T> s;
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

template <class T>
void StreamedScenesOf<T>::worker() {
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    cv_.wait(lock, [&] { return stop_ || !wanted_.empty(); });
    if (stop_) return;
    const int k = wanted_.front();
    wanted_.pop_front();
    if (held_.count(k) || std::find(pending_.begin(), pending_.end(), k) != pending_.end()) continue;
    pending_.push_back(k);
    lock.unlock();
    std::shared_ptr<const T> s;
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

template <class T>
std::size_t StreamedScenesOf<T>::peak_resident() const {
  std::lock_guard<std::mutex> lock(mu_);
  return peak_;
}

template <class T>
std::size_t StreamedScenesOf<T>::reads() const {
  std::lock_guard<std::mutex> lock(mu_);
  return reads_;
}

template class StreamedScenesOf<Stage3Scene>;
template class StreamedScenesOf<Stage1Scene>;
template class StreamedScenesOf<Stage2Scene>;

}  // namespace mvhr::train
