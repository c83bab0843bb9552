// The stage-3 tests' shared set-up: a tiny generated dataset with a stage-2 checkpoint trained on it (made once per
// test process), small stage-3 options, and helpers that compare runs and predictions.
#pragma once

#include "train/stage3.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <functional>

#include "autodiff/checkpoint.h"
#include "eval/evaluate.h"
#include "geom/rotation.h"
#include "scene/exr.h"
#include "scene/synth.h"
#include "smpl/lbs.h"
#include "smpl/model_io.h"
#include "smpl/test_body.h"
#include "train/run_record.h"
#include "train/stage2_model.h"
#include "util/atomic_file.h"

namespace mvhr::train {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

inline std::string tmp(const std::string& what) {
  return (fs::temp_directory_path() / ("mvhr_stage3_test_" + what + "_" + std::to_string(::getpid()))).string();
}

// A 6-scene dataset at 64×64 with pose and appearance maps, and a stage-2 checkpoint trained on it for a few
// steps (from a few stage-1 steps); made once per test process.
// Small stage-1 and stage-2 options (6 steps, 2 threads, no checkpoints on the way) on a dataset: the fixture's own
// chain below and the tests of those stages start from them.
inline Stage1Options tiny_stage1_options(const std::string& data, const std::string& out, const std::string& name) {
  Stage1Options o;
  o.name = name;
  o.data.dir = data;
  o.model.fusion.sigma = 0.04;
  o.model.fusion.min_weight = 0.05;
  o.model.head.hidden = {16};
  o.train.steps = 6;
  o.train.threads = 2;
  o.train.checkpoint_every = 0;
  o.train.out_dir = out;
  o.val_every = 0;
  o.previews = 0;
  return o;
}
inline Stage2Options tiny_stage2_options(const std::string& data, const std::string& init_from, const std::string& out,
                                         const std::string& name) {
  Stage2Options o;
  o.name = name;
  o.init_from = init_from;
  o.data = tiny_stage1_options(data, out, name).data;
  o.model.sampling.tau_h = 0.3;
  o.model.embed.hidden = {16};
  o.model.projection.hidden = {16};
  o.model.cross_modal.hidden = {16};
  o.loss.pixels_per_view = 32;
  o.loss.ramp_steps = 0;
  o.train = tiny_stage1_options(data, out, name).train;
  return o;
}

struct Fixture {
  std::string data, stage1_ckpt, stage2_ckpt;
};

inline const Fixture& fixture() {
  static const Fixture f = [] {
    Fixture x;
    x.data = tmp("data");
    fs::remove_all(x.data);
    scene::SynthOptions o;
    o.scenes = 6;
    o.width = o.height = 64;
    o.max_persons = 2;
    o.geo_channels = 6;
    o.pose_channels = o.app_channels = 4;
    o.split = {0.5, 0.25, 0.25};
    o.stride = 4;
    o.orient_maps = true;  // read only by smpl_head.root: maps; every other channel is the same without them
    o.centre_maps = true;  // read only by smpl_head.pelvis: maps (likewise)
    const smpl::SmplModelData body = smpl::make_test_body();
    smpl::write_smpl_model(x.data + "/test_body.npz", body, false);
    scene::generate_dataset(o, body, x.data, "test", "h");
    const std::string out = tmp("chain");
    fs::remove_all(out);
    const Stage1Options s1 = tiny_stage1_options(x.data, out, "s1");
    run_stage1(s1, to_yaml(s1), false);
    const Stage2Options s2 = tiny_stage2_options(x.data, out + "/s1/checkpoint.ckpt", out, "s2");
    run_stage2(s2, to_yaml(s2), false);
    x.stage1_ckpt = out + "/s1/checkpoint.ckpt";
    x.stage2_ckpt = out + "/s2/checkpoint.ckpt";
    return x;
  }();
  return f;
}

inline Stage3Options tiny_options(const std::string& out, const std::string& name) {
  const Fixture& f = fixture();
  Stage3Options o;
  o.name = name;
  o.init_from = f.stage2_ckpt;
  o.data.dir = f.data;
  o.model.pooling.hidden = {16};
  o.model.pooling.token_dim = 16;
  o.model.pooling.s_min = 0.1;
  o.model.smpl_head.hidden = {32};
  o.experimental.camera_corrections = true;  // the corrections are part of the checkpoint and of exact resume
  o.test_time.refine.enabled = true;
  o.test_time.refine.steps = 3;
  o.test_time.refine.seconds = 1e6;  // bounded by its steps only: on a loaded machine a time budget would stop it
                                     // at a load-dependent step, and the run and inference would differ
  o.train.steps = 10;
  o.train.lr = 1e-3;
  o.train.threads = 2;
  o.train.checkpoint_every = 0;
  o.train.log_every = 1;
  o.train.out_dir = out;
  return o;
}

// Inference of `o` from `checkpoint` on the bundle `scene` fails with a std::runtime_error naming every one of
// `parts`.
inline void expect_inference_error(const Stage3Options& o, const std::string& checkpoint, const std::string& scene,
                                   const std::string& pred, std::initializer_list<std::string> parts) {
  try {
    run_inference(o, checkpoint, {scene}, pred);
    ADD_FAILURE() << "expected an error";
  } catch (const std::runtime_error& e) {
    for (const std::string& part : parts) EXPECT_THAT(e.what(), HasSubstr(part));
  }
}

// tiny_options for runs that look at the untrained start: one step at lr ≈ 0, no camera refinement and no person
// fit (the persons as regressed).
inline Stage3Options untrained_options(const std::string& out, const std::string& name) {
  Stage3Options o = tiny_options(out, name);
  o.experimental.camera_corrections = o.test_time.refine.enabled = false;
  o.test_time.person_fit.enabled = false;
  o.train.steps = 1;
  o.train.lr = 1e-12;
  return o;
}

// Inference from the run's checkpoint (written under infer_dir) gives the persons the run itself predicted (its
// predictions.json files), joint for joint; with `cameras`, the same cameras too.
inline void expect_same_persons(const std::vector<std::string>& run_predictions, const std::string& infer_dir,
                                bool cameras) {
  for (const std::string& p : run_predictions) {
    const std::string name = fs::path(p).parent_path().filename().string();
    const scene::Predictions a = scene::read_predictions(p);
    const scene::Predictions b = scene::read_predictions(infer_dir + "/" + name + "/predictions.json");
    ASSERT_EQ(a.persons->size(), b.persons->size()) << name;
    for (std::size_t k = 0; k < a.persons->size(); ++k)
      EXPECT_LT(((*a.persons)[k].joints3d - (*b.persons)[k].joints3d).cwiseAbs().maxCoeff(), 1e-6) << name;
    if (!cameras) continue;
    ASSERT_EQ(a.cameras.size(), b.cameras.size()) << name;
    for (std::size_t v = 0; v < a.cameras.size(); ++v)
      EXPECT_LT((a.cameras[v].t - b.cameras[v].t).norm(), 1e-6) << name << ": test-time refinement is deterministic";
  }
}

// A 6-scene set at 128×128 made with exact cameras (the depth keeps its noise) under `data`, with the test body;
// `tweak` sets what else the test needs.
inline void make_exact_camera_set(const std::string& data, const std::function<void(scene::SynthOptions&)>& tweak) {
  scene::SynthOptions so;
  so.scenes = 6;
  so.width = so.height = 128;
  so.max_persons = 2;
  so.geo_channels = 6;
  so.pose_channels = so.app_channels = 4;
  so.split = {0.5, 0.25, 0.25};
  so.stride = 4;
  so.noise.preset = scene::NoisePreset::kCustom;
  so.noise.rotation_deg = so.noise.translation_frac = 0;
  tweak(so);
  const smpl::SmplModelData body = smpl::make_test_body();
  smpl::write_smpl_model(data + "/test_body.npz", body, false);
  scene::generate_dataset(so, body, data, "test", "h");
}

// Mean distance (px) between the projections of the persons' joints in `folder` (predictions.json files whose person
// ids are the bundles' instance ids) and the views' detections of confidence 1; `min_views`: only joints detected
// in at least that many views.
inline double reprojection_px(const std::string& folder, const std::string& data, int min_views = 1) {
  double sum = 0;
  int n = 0;
  for (const std::string& p : scene::find_predictions(folder)) {
    const scene::Predictions pr = scene::read_predictions(p);
    const scene::SceneBundle b = scene::read_bundle(data + "/" + pr.scene);
    for (const scene::PredictedPerson& q : *pr.persons)
      for (int j = 0; j < int(q.joints3d.rows()); ++j) {
        int views = 0;
        for (const scene::BundleView& v : b.views) {
          const auto it = v.detections->persons.find(q.id);
          views += it != v.detections->persons.end() && it->second[std::size_t(j)].confidence == 1;
        }
        if (views < min_views) continue;
        for (std::size_t v = 0; v < b.views.size(); ++v) {
          const auto it = b.views[v].detections->persons.find(q.id);
          if (it == b.views[v].detections->persons.end() || it->second[std::size_t(j)].confidence != 1) continue;
          const auto uv = pr.cameras[v].project(q.joints3d.row(j).transpose());
          if (!uv) continue;
          sum += (*uv - Eigen::Vector2d(it->second[std::size_t(j)].u, it->second[std::size_t(j)].v)).norm();
          ++n;
        }
      }
  }
  return n > 0 ? sum / n : -1;
}

// person_fit on a set made with exact cameras and exact detections, untrained (lr ≈ 0): the fitted persons project
// far closer to the detections than the regressed ones; their SMPL parameters, posed, give their joints; the

}  // namespace mvhr::train
