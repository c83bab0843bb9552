#include "train/scene_data.h"

#include <omp.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <stdexcept>

#include "fusion/lift.h"
#include "util/json_file.h"
#include "util/threads.h"

namespace mvhr::train {

std::vector<std::string> read_split(const std::string& dataset_dir, const std::string& split, int max) {
  const std::string path = dataset_dir + "/splits.json";
  if (!std::filesystem::exists(path))
    throw std::runtime_error(path + ": not found (is " + dataset_dir + " a dataset folder? see mvhr synth)");
  const nlohmann::json j = read_json_file(path);  // a regular file of bounded size, JSON faults naming it
  if (!j.is_object()) throw std::runtime_error(path + ": expected an object of split name -> scene names");
  if (!j.contains(split) || !j[split].is_array())
    throw std::runtime_error(path + ": \"" + split + "\": missing or not a list of scene names");
  std::vector<std::string> names;
  std::set<std::string> seen;
  for (const auto& s : j[split]) {
    if (!s.is_string()) throw std::runtime_error(path + ": \"" + split + "\": entries must be scene names");
    if (!seen.insert(s.get<std::string>()).second)
      throw std::runtime_error(path + ": \"" + split + "\": scene \"" + s.get<std::string>() +
                               "\" is listed twice (each scene once per split)");
    names.push_back(s.get<std::string>());
    if (max > 0 && int(names.size()) >= max) break;
  }
  if (names.empty()) throw std::runtime_error(path + ": \"" + split + "\": no scenes");
  return names;
}

void prepare_stage(const DataOptions& data, int threads) {
  set_thread_count(threads, "train.threads");
  read_split(data.dir, "train", 1);
  if (!std::filesystem::exists(data.body_model_path()))
    throw std::runtime_error(data.body_model_path() +
                             ": no body model (data.body_model; mvhr synth writes <dataset>/test_body.npz)");
}

SceneSample load_scene_sample(const std::string& dir, const DataOptions& data, const fusion::AggregateOptions& fo) {
  return sample_from_bundle(scene::read_bundle(dir), dir, data, fo);
}

std::vector<fusion::ViewInput> view_inputs(const SceneSample& s, const scene::SceneBundle& b) {
  std::vector<fusion::ViewInput> inputs;
  for (std::size_t v = 0; v < s.views.size(); ++v) {
    const ViewData& vd = s.views[v];
    fusion::ViewInput in;
    in.camera = vd.camera;
    in.width = vd.feature_width;
    in.height = vd.feature_height;
    in.depth = vd.depth;
    in.confidence = b.views[v].backbone.channel("conf", s.dir + "/views/" + b.views[v].name + "/backbone.exr");
    in.features = &vd.geo;
    in.image = std::span<const float>(vd.image.data(), std::size_t(vd.image.numel()));
    inputs.push_back(in);
  }
  return inputs;
}

namespace {

// The named backbone channels as the columns of a [feature pixels, channels] matrix (0 × 0 for no names).
fusion::RowMatrixXf channel_columns(const scene::BundleView& bv, const std::vector<std::string>& names,
                                    const std::string& where) {
  const std::size_t n = names.empty() ? 0 : std::size_t(bv.backbone.width) * std::size_t(bv.backbone.height);
  fusion::RowMatrixXf m(Eigen::Index(n), Eigen::Index(names.size()));
  for (std::size_t c = 0; c < names.size(); ++c) {
    const std::vector<float>& ch = bv.backbone.channel(names[c], where);
    for (std::size_t q = 0; q < n; ++q) m(Eigen::Index(q), Eigen::Index(c)) = ch[q];
  }
  return m;
}

// An optional channel group of fixed width (`group` = "orient." …): empty when the bundle has none, an error naming
// the file and what was expected when it has another number of channels.
fusion::RowMatrixXf fixed_group(const scene::BundleView& bv, const std::string& group, std::size_t width,
                                const std::string& expected, const std::string& where) {
  const std::vector<std::string> names = bv.backbone.group(group);
  if (!names.empty() && names.size() != width)
    throw std::runtime_error(where + ": " + std::to_string(names.size()) + " " + group + "NNN channels; expected " +
                             std::to_string(width) + " (" + expected + ")");
  return channel_columns(bv, names, where);
}

// One view of a bundle as the stages read it (images as floats, masks, feature groups).
ViewData view_data(const scene::BundleView& bv, const geom::Camera& cam, const std::string& where,
                   const DataOptions& data) {
  const std::vector<std::string> geo = bv.backbone.group("geo.");
  if (geo.empty()) throw std::invalid_argument(where + ": no geo.NNN channels");
  ViewData vd;
  vd.camera = cam;
  const int W = cam.width, H = cam.height;
  vd.image = ad::Tensorf(ad::Shape{ad::Index(W) * H, 3});
  vd.mask = ad::Tensorf(ad::Shape{ad::Index(W) * H, 1});
  for (int i = 0; i < H; ++i) {
    const cv::Vec3b* row = bv.image.ptr<cv::Vec3b>(i);  // RGB
    float* im = vd.image.data() + ad::Index(i) * W * 3;
    for (int j = 0; j < W; ++j)
      for (int c = 0; c < 3; ++c) im[j * 3 + c] = float(row[j][c]) / 255.f;
  }
  // The instance map is column-major: walk it down its columns.
  for (int j = 0; j < W; ++j) {
    const std::uint16_t* col = bv.instances.data() + ad::Index(j) * H;
    for (int i = 0; i < H; ++i) vd.mask[ad::Index(i) * W + j] = col[i] > 0 ? 1.f : 0.f;
  }
  vd.instances = bv.instances;
  vd.detections = bv.detections;
  vd.feature_width = bv.backbone.width;
  vd.feature_height = bv.backbone.height;
  vd.depth = bv.backbone.channel("Z", where);
  vd.geo = channel_columns(bv, geo, where);
  // Pixels whose feature pixel is not lifted (low confidence: the sky) cannot be explained by any token.
  const std::vector<float>& conf = bv.backbone.channel("conf", where);
  vd.valid = ad::Tensorf(ad::Shape{ad::Index(W) * H, 1});
  double nvalid = 0;
  for (int i = 0; i < H; ++i) {
    const int fi = std::min(vd.feature_height - 1, i * vd.feature_height / H);
    const float* crow = conf.data() + std::size_t(fi) * std::size_t(vd.feature_width);
    float* out = vd.valid.data() + ad::Index(i) * W;
    for (int j = 0; j < W; ++j) {
      const int fj = std::min(vd.feature_width - 1, j * vd.feature_width / W);
      out[j] = crow[fj] >= data.min_confidence;
      nvalid += out[j];
    }
  }
  vd.valid_fraction = nvalid / (double(W) * H);
  vd.pose = channel_columns(bv, bv.backbone.group("pose."), where);
  vd.app = channel_columns(bv, bv.backbone.group("app."), where);
  vd.orient = fixed_group(bv, "orient.", 6, "a 6D rotation, orient.000..005", where);
  vd.centre = fixed_group(bv, "centre.", 3, "u / W, v / H, support: centre.000..002", where);
  return vd;
}

}  // namespace

SceneSample sample_from_bundle(const scene::SceneBundle& b, const std::string& dir, const DataOptions& data,
                               const fusion::AggregateOptions& fo) {
  SceneSample s;
  s.name = b.name;
  s.dir = dir;
  s.frame = b.frame;
  s.persons = b.persons;
  s.keypoints2d = b.keypoints2d;
  s.gt_cameras = b.gt_cameras;
  s.views.resize(b.views.size());
  parallel_for(b.views.size(), [&](std::size_t v) {
    s.views[v] = view_data(b.views[v], b.cameras[v], dir + "/views/" + b.views[v].name + "/backbone.exr", data);
  });
  std::vector<fusion::ViewInput> inputs = view_inputs(s, b);
  if (data.registration.enabled) {
    const std::vector<geom::Camera> cams = fusion::register_views(inputs, data.registration, &s.registration);
    for (std::size_t v = 0; v < inputs.size(); ++v) inputs[v].camera = s.views[v].camera = cams[v];
  }
  const fusion::LiftedPoints pts = fusion::lift(inputs, float(data.min_confidence));
  s.tokens = fusion::aggregate(pts, fo, &s.stats);
  if (s.tokens.size() == 0)
    throw std::runtime_error(dir + ": no tokens after aggregation (" + std::to_string(pts.size()) +
                             " lifted points; lower fusion.min_weight or data.min_confidence)");
  for (const auto& [i, j] : fusion::neighbour_pairs(s.tokens.p, fo.graph_radius * fo.sigma)) {
    s.pair_i.push_back(i);
    s.pair_j.push_back(j);
  }
  return s;
}

std::vector<std::string> read_eval_split(const DataOptions& data, const std::string& split) {
  const int max =
      split == "test" ? data.max_test_scenes : (split == "val" ? data.max_val_scenes : data.max_train_scenes);
  return read_split(data.dir, split, max);
}

}  // namespace mvhr::train
