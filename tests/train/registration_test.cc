// fusion::register_views on generated scenes (default backbone noise): the cameras it returns must be closer to
// the ground truth than the backbone's; with exact cameras it must not move them; and it is an input step, not
// part of the model.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "eval/alignment.h"
#include "eval/metrics.h"
#include "fusion/register.h"
#include "scene/synth.h"
#include "smpl/model_io.h"
#include "smpl/test_body.h"
#include "train/scene_data.h"
#include "train/stage3.h"

#include <unistd.h>
#include <filesystem>
#include <nlohmann/json.hpp>

namespace mvhr {
namespace {

using ::testing::HasSubstr;

struct Scored {
  eval::CameraMetrics before, after;
  fusion::RegisterReport report;
};

Scored register_scene(const scene::SynthOptions& so, int index) {
  static const smpl::SmplModelData body = smpl::make_test_body();
  const scene::SceneBundle b = scene::generate_scene(so, body, index);
  train::DataOptions data;
  const train::SceneSample s = train::sample_from_bundle(b, "mem", data, fusion::AggregateOptions{});
  const std::vector<fusion::ViewInput> in = train::view_inputs(s, b);
  Scored r;
  const std::vector<geom::Camera> cams = fusion::register_views(in, fusion::RegisterOptions{}, &r.report);
  std::vector<geom::Camera> est;
  for (const auto& v : s.views) est.push_back(v.camera);
  r.before = eval::camera_metrics(est, s.gt_cameras, eval::align_cameras(est, s.gt_cameras));
  r.after = eval::camera_metrics(cams, s.gt_cameras, eval::align_cameras(cams, s.gt_cameras));
  return r;
}

scene::SynthOptions four_views() {
  scene::SynthOptions so;
  so.min_persons = so.max_persons = 2;
  so.pose_channels = so.app_channels = 0;
  so.geo_channels = 4;
  return so;
}

TEST(Registration, BringsTheBackboneCamerasCloserToTheTruth) {
  const scene::SynthOptions so = four_views();
  double ae0 = 0, ae1 = 0, te0 = 0, te1 = 0;
  const int n = 4;
  for (int k = 0; k < n; ++k) {
    const Scored r = register_scene(so, k);
    EXPECT_GT(r.report.residuals.size(), 0u);
    ae0 += r.before.AE / n, ae1 += r.after.AE / n, te0 += r.before.sTE / n, te1 += r.after.sTE / n;
  }
  // Default noise: 1° rotation and 2 % of the scene in position per camera. Over these scenes the registration
  // removes well over a third of both errors (about a half on the test split, see docs/training.md).
  EXPECT_GT(ae0, 0.5);
  EXPECT_LT(ae1, 0.7 * ae0);
  EXPECT_LT(te1, 0.7 * te0);
}

TEST(Registration, LeavesExactCamerasWhereTheyAre) {
  scene::SynthOptions so = four_views();
  so.noise.preset = scene::NoisePreset::kCustom;
  so.noise.rotation_deg = 0;
  so.noise.translation_frac = 0;
  const Scored r = register_scene(so, 1);
  EXPECT_LT(r.before.AE, 1e-6);
  // The depth noise (1 %) still pulls on the solution, along the nearly flat direction where a camera's rotation
  // and a sideways move of it look alike from 4–6 m: 0.28° and 1.2 cm here (0.22° at stride 1, so not the
  // feature pixels' sampling), a quarter of the default noise.
  EXPECT_LT(r.after.AE, 0.4);
  EXPECT_LT(r.after.sTE, 0.02);
}

TEST(Registration, OneViewIsReturnedAsGivenAndBadSizesNameTheView) {
  std::vector<float> depth(4, 1.f), conf(4, 1.f), image(8 * 8 * 3, 0.5f);
  fusion::RowMatrixXf feats = fusion::RowMatrixXf::Zero(4, 1);
  fusion::ViewInput v;
  v.camera = geom::look_at("cam", 8, 8, 8, {0, 0, -2}, {0, 0, 0}, {0, -1, 0});
  v.width = v.height = 2;
  v.depth = depth;
  v.confidence = conf;
  v.features = &feats;
  v.image = image;
  const std::vector<geom::Camera> one = fusion::register_views(std::vector<fusion::ViewInput>{v}, {});
  ASSERT_EQ(one.size(), 1u);
  EXPECT_EQ(one[0].R, v.camera.R);
  EXPECT_EQ(one[0].t, v.camera.t);
  fusion::ViewInput bad = v;
  bad.camera.name = "side";
  bad.depth = std::span<const float>(depth.data(), 3);
  try {
    fusion::register_views(std::vector<fusion::ViewInput>{v, bad}, {});
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("view 1 ('side')"));
    EXPECT_THAT(e.what(), HasSubstr("depth"));
  }
}

TEST(Registration, IsAnInputStepNotAModelKey) {
  // A data key: not in the model spec, so a checkpoint trained without it runs with it.
  train::ModelSpec spec;
  spec.stages = 3;
  for (const std::string& k : config_keys(spec)) EXPECT_EQ(k.find("registration"), std::string::npos) << k;
  EXPECT_THAT(config_keys(train::DataOptions{}), ::testing::Contains("registration.enabled"));
  // Enabled in the data path, it changes the cameras the stages see (view 0 fixed).
  static const smpl::SmplModelData body = smpl::make_test_body();
  const scene::SceneBundle b = scene::generate_scene(four_views(), body, 2);
  const fusion::AggregateOptions fo;
  train::DataOptions data;
  const train::SceneSample plain = train::sample_from_bundle(b, "mem", data, fo);
  data.registration.enabled = true;
  const train::SceneSample reg = train::sample_from_bundle(b, "mem", data, fo);
  EXPECT_EQ(reg.views[0].camera.R, plain.views[0].camera.R);
  EXPECT_GT((reg.views[1].camera.R - plain.views[1].camera.R).norm(), 1e-6);
  EXPECT_GT(reg.registration.iterations, 0);
}

TEST(Registration, InferenceTimesItAsRefinement) {
  namespace fs = std::filesystem;
  const fs::path d = fs::temp_directory_path() / ("mvhr_registration_test_" + std::to_string(::getpid()));
  fs::remove_all(d);
  scene::SynthOptions so = four_views();
  so.scenes = 1;
  so.width = so.height = 128;
  so.split = {1, 0, 0};
  so.pose_channels = so.app_channels = 2;
  const smpl::SmplModelData body = smpl::make_test_body();
  smpl::write_smpl_model((d / "test_body.npz").string(), body, false);
  scene::generate_dataset(so, body, d.string(), "test", "h");
  const std::string dir = (d / scene::synth_scene_name(0)).string();
  const scene::SceneBundle b = train::Pipeline::read(dir);
  train::Stage3Options o;
  o.data.dir = d.string();
  o.test_time.refine.enabled = false;
  const nlohmann::json off = train::Pipeline(o, "").run(b, dir, "").timing;
  o.data.registration.enabled = true;
  const nlohmann::json on = train::Pipeline(o, "").run(b, dir, "").timing;
  fs::remove_all(d);
  const double refine_off = off["stages_s"]["refinement"].get<double>();
  const double refine_on = on["stages_s"]["refinement"].get<double>();
  EXPECT_LT(refine_off, 1e-3);  // nothing to refine
  // The registration (tens of milliseconds here) is refinement; reconstruction stays the feed-forward part.
  EXPECT_GT(refine_on, 10 * std::max(refine_off, 1e-4));
  EXPECT_LT(on["stages_s"]["reconstruction"].get<double>(), refine_on);
  double sum = 0;
  for (const auto& [k, v] : on["stages_s"].items()) sum += v.get<double>();
  EXPECT_NEAR(on["total_s"].get<double>(), sum, 1e-9);
}

}  // namespace
}  // namespace mvhr
