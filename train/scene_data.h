// A scene bundle turned into what the training stages consume: estimated cameras, images and person masks as
// tensors, the backbone depth, and the fused tokens (lift + aggregate) with their neighbour graph. Built once per
// scene and cached for the run.
#pragma once

#include <algorithm>
#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "autodiff/tensor.h"
#include "fusion/aggregate.h"
#include "geom/se3.h"
#include "scene/bundle.h"
#include "util/options.h"
#include "util/parallel.h"

namespace mvhr::train {

struct DataOptions {
  std::string dir = "data/synth";  // a dataset folder (bundles + splits.json)
  std::string body_model;          // SMPL-layout .npz for ground-truth bodies; "" = <dir>/test_body.npz
  int max_train_scenes = 0;        // 0 = all of the split
  int max_val_scenes = 8;
  int max_test_scenes = 0;
  double min_confidence = 0.05;          // backbone pixels below this are not lifted
  fusion::RegisterOptions registration;  // the views registered before lifting (off by default)
  template <class V>
  void visit(V& v) {
    v("dir", dir, "dataset folder (scene bundles and splits.json)",
      Satisfies{[](const std::string& s) { return !s.empty(); }, "is not empty"});
    v("body_model", body_model, "body model .npz for the ground truth ('' = <dir>/test_body.npz)");
    v("max_train_scenes", max_train_scenes, "scenes of the train split used, 0 = all", NonNegative{});
    v("max_val_scenes", max_val_scenes, "scenes of the val split used, 0 = all", NonNegative{});
    v("max_test_scenes", max_test_scenes, "scenes of the test split used, 0 = all", NonNegative{});
    v("min_confidence", min_confidence, "backbone pixels below this confidence are not lifted", InRange{0, 1});
    v.section("registration", registration,
              "multi-view registration of the cameras before lifting, for every scene the stage reads");
  }
  std::string body_model_path() const { return body_model.empty() ? dir + "/test_body.npz" : body_model; }
};

// The `prepared` section of stages 1 and 2.
struct LoopScenesOptions {
  bool cache = true;
  std::string dir;     // "" = <train.out_dir>/prepared
  int read_ahead = 4;  // scenes read ahead of the loop
  template <class V>
  void visit(V& v) {
    v("cache", cache,
      "prepare each training scene once into a cache on disk (keyed by the options that shape the preparation and "
      "the dataset's files) and stream the scenes into the loop, a few ahead, so that memory does not grow with the "
      "dataset; false: prepare and hold them all in memory (the same results)");
    v("dir", dir,
      "the cache's folder (\"\": <train.out_dir>/prepared); entries are never deleted, remove it to reclaim");
    v("read_ahead", read_ahead,
      "scenes read ahead of the loop on a worker thread; memory holds about read_ahead + batch_size + 1 scenes",
      InRange{1, 1024});
  }
};

struct ViewData {
  geom::Camera camera;  // estimated, image resolution
  ad::Tensorf image;    // [H·W, 3] RGB in [0, 1]
  ad::Tensorf mask;     // [H·W, 1] union of the person masks (0/1)
  ad::Tensorf valid;    // [H·W, 1] 1 where the pixel's feature pixel was lifted (confidence ≥ min), else 0
  double valid_fraction = 0;
  scene::InstanceMap instances;
  std::optional<scene::ViewDetections> detections;  // views/<v>/keypoints2d.json, when the bundle has it
  int feature_width = 0, feature_height = 0;
  std::vector<float> depth;            // [h·w] backbone Z (estimated units)
  fusion::RowMatrixXf geo, pose, app;  // [h·w, C] feature groups (pose / app empty when the bundle has none)
  fusion::RowMatrixXf orient;          // [h·w, 6] "orient.000..005", camera-frame root rotations (empty: none)
  fusion::RowMatrixXf centre;  // [h·w, 3] "centre.000..002", (u / W, v / H, support) body centres (empty: none)
};

struct SceneSample {
  std::string name, dir;
  std::vector<ViewData> views;
  fusion::TokenSet tokens;
  std::vector<std::int32_t> pair_i, pair_j;  // neighbour graph
  fusion::AggregateStats stats;
  fusion::RegisterReport registration;  // when data.registration is enabled
  std::optional<geom::Sim3> frame;      // estimated → true world (synthetic)
  // Ground truth kept for stage 3's losses (empty when the bundle has none).
  std::vector<scene::GtPerson> persons;                                              // joints in metres, true world
  std::map<std::string, std::map<int, std::vector<scene::Keypoint2d>>> keypoints2d;  // view → person id → joints
  std::vector<geom::Camera> gt_cameras;
};

// The scene names of one split of a dataset ("train" | "val" | "test"), at most max (0 = all). Throws
// std::runtime_error naming splits.json and the field.
std::vector<std::string> read_split(const std::string& dataset_dir, const std::string& split, int max = 0);
// The scenes a stage evaluates on: `split` of data.dir, cut to its data.max_<split>_scenes.
std::vector<std::string> read_eval_split(const DataOptions& data, const std::string& split);

// What every stage does before making its run folder: fixes the thread count (threads > 0) and checks that the
// dataset has a train split and the body model exists, so bad data is reported before anything is written.
void prepare_stage(const DataOptions& data, int threads);

// make(dir) for every named scene of the dataset, in parallel (each load single-threaded), in the order given;
// the exception of the first failing scene in that order is rethrown after the loop.
template <class T, class Make>
std::vector<T> load_scenes_parallel(const std::string& dataset_dir, const std::vector<std::string>& names,
                                    const Make& make) {
  std::vector<T> out(names.size());
  parallel_for(names.size(), [&](std::size_t k) { out[k] = make(dataset_dir + "/" + names[k]); });
  return out;
}

// use(i, scene) for every named scene in order, the scenes made by load_scenes_parallel `chunk` at a time: only one
// chunk's scenes are in memory at once (an evaluation over a split of any size).
template <class T, class Make, class Use>
void for_scenes_in_chunks(const std::string& dataset_dir, const std::vector<std::string>& names, std::size_t chunk,
                          const Make& make, const Use& use) {
  for (std::size_t b = 0; b < names.size(); b += chunk) {
    const std::vector<std::string> part(names.begin() + std::ptrdiff_t(b),
                                        names.begin() + std::ptrdiff_t(std::min(names.size(), b + chunk)));
    std::vector<T> scenes = load_scenes_parallel<T>(dataset_dir, part, make);
    for (std::size_t j = 0; j < scenes.size(); ++j) use(b + j, scenes[j]);
  }
}

// The backbone inputs of a sample's views for fusion::lift / register_views (views into s and b's confidence).
std::vector<fusion::ViewInput> view_inputs(const SceneSample& s, const scene::SceneBundle& b);

// Reads, lifts and aggregates one bundle. Throws std::runtime_error naming the file (bundle validation) and
// std::invalid_argument when its backbone maps have no geo.* channels.
SceneSample load_scene_sample(const std::string& bundle_dir, const DataOptions& data,
                              const fusion::AggregateOptions& fusion);
// The same on a bundle already read (inference times the lifting apart from the reading).
SceneSample sample_from_bundle(const scene::SceneBundle& bundle, const std::string& bundle_dir, const DataOptions& data,
                               const fusion::AggregateOptions& fusion);

}  // namespace mvhr::train
