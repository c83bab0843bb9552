#include "train/loop_scenes.h"

#include <yaml-cpp/yaml.h>

#include <mutex>
#include <optional>
#include <stdexcept>

#include "train/byte_layout.h"
#include "train/config.h"
#include "util/log.h"
#include "util/parallel.h"
#include "util/progress.h"

namespace mvhr::train {

using namespace layout;

namespace {

// The layouts' versions: raise with any change to the layout or to what is kept. (Distinct from stage 3's, so that
// an entry of another stage in the folder is refused by its header.)
template <class T>
constexpr std::uint32_t kLayout = 0;
template <>
constexpr std::uint32_t kLayout<Stage1Scene> = 101;
template <>
constexpr std::uint32_t kLayout<Stage2Scene> = 201;

// A field added to these structs must be added to the layout or to keep_loop_fields (and the version raised):
// these sizes stop the build until it is.
static_assert(sizeof(Stage1Scene) == 688, "Stage1Scene changed: see train/loop_scenes.cc");
static_assert(sizeof(Stage2Scene) == 856, "Stage2Scene changed: see train/loop_scenes.cc");

template <class... X>
void release(X&... x) {
  ((x = X()), ...);
}

void put_stage1(Out& o, const Stage1Scene& s) {
  const SceneSample& m = s.sample;
  o.str(m.name), o.str(m.dir);
  o.count(m.views.size());
  for (const ViewData& v : m.views) {
    put(o, v.camera);
    put_coded(o, v.image), put_coded(o, v.mask), put_coded(o, v.valid);
    o.pod(v.valid_fraction);
    o.pod(std::int32_t(v.feature_width)), o.pod(std::int32_t(v.feature_height));
    o.matrix(v.instances);
  }
  o.vec(m.pair_i), o.vec(m.pair_j);
  put(o, s.f), put(o, s.p);
  o.vec(s.labels);
}

Stage1Scene get_stage1(In& in) {
  Stage1Scene s;
  SceneSample& m = s.sample;
  m.name = in.str(), m.dir = in.str();
  m.views.resize(in.count(8));
  for (ViewData& v : m.views) {
    v.camera = get_camera(in);
    v.image = get_coded(in), v.mask = get_coded(in), v.valid = get_coded(in);
    v.valid_fraction = in.pod<double>();
    v.feature_width = in.pod<std::int32_t>(), v.feature_height = in.pod<std::int32_t>();
    v.instances = in.matrix<scene::InstanceMap>();
  }
  m.pair_i = in.vec<std::int32_t>(), m.pair_j = in.vec<std::int32_t>();
  if (m.pair_i.size() != m.pair_j.size()) in.fail("neighbour pairs of unequal lengths");
  s.f = get_tensor(in), s.p = get_tensor(in);
  if (s.f.shape().rank() != 2 || s.p.shape().rank() != 2 || s.f.rows() != s.p.rows() || s.p.cols() != 3)
    in.fail("token tensors of inconsistent shapes");
  s.labels = in.vec<std::uint8_t>();
  return s;
}

std::string to_yaml_text(const YAML::Node& n) {
  YAML::Emitter e;
  e << n;
  return e.c_str();
}

nlohmann::json summary_to_json(const LoopSceneSummary& s) {
  return {{"name", s.name},
          {"tokens", s.tokens},
          {"token_features", s.token_features},
          {"sample_features", s.sample_features}};
}
LoopSceneSummary summary_from_json(const nlohmann::json& j) {
  LoopSceneSummary s;
  s.name = j.at("name").get<std::string>();
  s.tokens = j.at("tokens").get<std::int64_t>();
  s.token_features = j.at("token_features").get<std::int64_t>();
  s.sample_features = j.at("sample_features").get<std::int64_t>();
  return s;
}

}  // namespace

void keep_loop_fields(Stage1Scene& s, bool instances) {
  SceneSample& m = s.sample;
  for (ViewData& v : m.views) {
    release(v.detections, v.depth, v.geo, v.pose, v.app, v.orient, v.centre);
    if (!instances) release(v.instances);
  }
  release(m.tokens, m.stats, m.registration, m.frame, m.persons, m.keypoints2d, m.gt_cameras);
}

void keep_loop_fields(Stage2Scene& s) { keep_loop_fields(s.s1, true); }

std::string serialize_loop_scene(const Stage1Scene& s) {
  Out o;
  put_stage1(o, s);
  return std::move(o.bytes);
}

Stage1Scene deserialize_stage1_scene(std::span<const char> bytes, const std::string& source) {
  In in(bytes, source);
  Stage1Scene s = get_stage1(in);
  if (!in.done()) in.fail("bytes after the last field");
  return s;
}

std::string serialize_loop_scene(const Stage2Scene& s) {
  Out o;
  put_stage1(o, s.s1);
  o.vec(s.samples.token), o.vec(s.samples.view);
  o.count(s.samples.uv.size());
  for (const Eigen::Vector2f& uv : s.samples.uv) o.pod(uv.x()), o.pod(uv.y());
  o.matrix(s.samples.g);
  o.vec(s.labels3d), o.vec(s.person3d);
  return std::move(o.bytes);
}

Stage2Scene deserialize_stage2_scene(std::span<const char> bytes, const std::string& source) {
  In in(bytes, source);
  Stage2Scene s;
  s.s1 = get_stage1(in);
  s.samples.token = in.vec<std::int32_t>(), s.samples.view = in.vec<std::int32_t>();
  s.samples.uv.resize(in.count(8));
  for (Eigen::Vector2f& uv : s.samples.uv) {
    const float u = in.pod<float>(), v = in.pod<float>();
    uv = Eigen::Vector2f(u, v);
  }
  s.samples.g = in.matrix<fusion::RowMatrixXf>();
  s.labels3d = in.vec<std::int32_t>(), s.person3d = in.vec<std::int32_t>();
  const std::size_t S = s.samples.token.size(), T = std::size_t(s.s1.f.rows());
  if (s.samples.view.size() != S || s.samples.uv.size() != S || std::size_t(s.samples.g.rows()) != S)
    in.fail("samples of unequal lengths");
  if (s.labels3d.size() != T)
    in.fail("3D labels for " + std::to_string(s.labels3d.size()) + " of " + std::to_string(T) + " tokens");
  for (std::size_t k = 0; k < S; ++k)
    if (s.samples.token[k] < 0 || std::size_t(s.samples.token[k]) >= T || s.samples.view[k] < 0 ||
        std::size_t(s.samples.view[k]) >= s.s1.sample.views.size())
      in.fail("a sample of a token or view that does not exist");
  if (!in.done()) in.fail("bytes after the last field");
  for (const ViewData& v : s.s1.sample.views) {
    if (v.instances.rows() != v.camera.height || v.instances.cols() != v.camera.width)
      in.fail("an instance map of another size than its view");
    s.instance_pixels.push_back(instance_pixels_of(v));
  }
  return s;
}

LoopSceneSummary summarise(const Stage1Scene& s) {
  return {s.sample.name, std::int64_t(s.f.rows()), std::int64_t(s.f.cols()), 0};
}
LoopSceneSummary summarise(const Stage2Scene& s) {
  LoopSceneSummary out = summarise(s.s1);
  out.sample_features = std::int64_t(s.samples.g.cols());
  return out;
}

std::string loop_scenes_key(int stage, const DataOptions& data, const ModelSpec& spec,
                            const std::vector<std::string>& names) {
  if (stage != 1 && stage != 2) throw std::invalid_argument("loop_scenes_key: stage " + std::to_string(stage));
  const std::string what = "mvhr prepared stage-" + std::to_string(stage) + " scenes";
  std::uint64_t h = hash_bytes(what.data(), what.size());
  const std::uint32_t version = stage == 1 ? kLayout<Stage1Scene> : kLayout<Stage2Scene>;
  h = hash_bytes(reinterpret_cast<const char*>(&version), sizeof version, h);
  YAML::Node d = YAML::Load(to_yaml(data, false));
  for (const char* k : {"max_train_scenes", "max_val_scenes", "max_test_scenes", "body_model"}) d.remove(k);
  std::string opts = "data:\n" + to_yaml_text(d) + "\nfusion:\n" + to_yaml(spec.fusion, false);
  if (stage == 2) {
    YAML::Node sm = YAML::Load(to_yaml(spec.sampling, false));
    sm.remove("tau_h");  // read by the loop's forward, not by the preparation
    opts += "\nsampling:\n" + to_yaml_text(sm);
  }
  h = hash_bytes(opts.data(), opts.size(), h);
  hash_scene_folders(h, data.dir, names);
  return hex(h);
}

template <class T>
LoopScenes<T>::LoopScenes(const std::string& who, const LoopScenesOptions& o, const std::string& out_dir,
                          const std::string& key, const std::string& dataset_dir, std::vector<std::string> names,
                          const Make& make, std::size_t batch)
    : names_(std::move(names)), read_ahead_(std::size_t(o.read_ahead)), summaries_(names_.size()) {
  const std::size_t N = names_.size();
  std::vector<std::size_t> missing;
  if (o.cache) {
    cache_ = std::make_unique<PreparedCache>(o.dir.empty() ? out_dir + "/prepared" : o.dir, key, kLayout<T>);
    for (std::size_t k = 0; k < N; ++k) {
      std::optional<LoopSceneSummary> sm;
      if (const std::optional<nlohmann::json> j = cache_->summary_json(names_[k])) try {
          sm = summary_from_json(*j);
        } catch (const std::exception&) {
          sm.reset();  // a header from another build: prepared again, the entry overwritten
        }
      if (sm)
        summaries_[k] = std::move(*sm);
      else
        missing.push_back(k);
    }
    MVHR_LOG(INFO) << who << ": prepared scenes in " << cache_->dir() << ": " << N - missing.size() << " of " << N
                   << " read from the cache, " << missing.size() << " to prepare";
  } else {
    held_.resize(N);
    for (std::size_t k = 0; k < N; ++k) missing.push_back(k);
  }
  // One scene per thread, each stored (or held) as soon as it is made: the bundles of only a few scenes are in
  // memory at once.
  std::optional<Progress> prep;
  if (!missing.empty()) prep.emplace(who + " preparing", std::int64_t(missing.size()));
  std::mutex mu;
  std::int64_t done = 0;
  auto prepare = [this, make, dataset_dir](std::size_t k) {  // (kept by the reader: copies)
    T s = make(dataset_dir + "/" + names_[k]);
    keep_loop_fields(s);
    const LoopSceneSummary sm = summarise(s);
    if (cache_) cache_->store_payload(names_[k], serialize_loop_scene(s), summary_to_json(sm));
    return std::make_pair(std::move(s), sm);
  };
  parallel_for(missing.size(), [&](std::size_t i) {
    const std::size_t k = missing[i];
    auto [s, sm] = prepare(k);
    summaries_[k] = std::move(sm);
    if (!cache_) held_[k] = std::move(s);
    std::lock_guard<std::mutex> lock(mu);
    prep->update(++done);
  });
  if (prep) prep->finish();
  if (cache_) {
    typename StreamedScenesOf<T>::Decode decode;
    if constexpr (std::is_same_v<T, Stage1Scene>)
      decode = deserialize_stage1_scene;
    else
      decode = deserialize_stage2_scene;
    // An entry found corrupt while training (its header was intact) is prepared again, the same scene.
    auto remake = [prepare](int k) { return prepare(std::size_t(k)).first; };
    streamed_ = std::make_unique<StreamedScenesOf<T>>(*cache_, names_, std::size_t(o.read_ahead) + batch + 1,
                                                      std::move(decode), std::move(remake));
  }
}

template <class T>
LoopScenes<T>::~LoopScenes() = default;

template <class T>
void LoopScenes<T>::read_ahead(const std::vector<int>& upcoming) {
  if (streamed_) streamed_->read_ahead(upcoming);
}

template <class T>
std::shared_ptr<const T> LoopScenes<T>::get(int i) {
  if (streamed_) return streamed_->get(i);
  return std::shared_ptr<const T>(std::shared_ptr<void>(), &held_.at(std::size_t(i)));
}

template <class T>
std::shared_ptr<const T> LoopScenes<T>::for_step(const TrainLoop& loop, int k, const std::vector<int>& local) {
  const int at = local.at(std::size_t(k));
  if (streamed_) {  // this scene first (it must not be dropped before it is used), then the next ones
    std::vector<int> ahead = {at};
    for (int j : loop.upcoming(read_ahead_)) ahead.push_back(local.at(std::size_t(j)));
    streamed_->read_ahead(ahead);
  }
  return get(at);
}

template <class T>
void LoopScenes<T>::clear() {
  streamed_.reset();
  cache_.reset();
  held_ = std::vector<T>();
}

template <class T>
std::string LoopScenes<T>::reads_report() const {
  if (!streamed_) return std::to_string(held_.size()) + " scenes held in memory";
  return std::to_string(streamed_->reads()) + " scene reads from the cache, at most " +
         std::to_string(streamed_->peak_resident()) + " scenes in memory at once";
}

template <class T>
std::size_t LoopScenes<T>::peak_resident() const {
  return streamed_ ? streamed_->peak_resident() : 0;
}

template class LoopScenes<Stage1Scene>;
template class LoopScenes<Stage2Scene>;

}  // namespace mvhr::train
