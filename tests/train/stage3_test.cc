// Stages 1 → 2 → 3 and `mvhr infer` on a tiny generated dataset: an interrupted + resumed stage-3 run (with the
// per-scene camera corrections) ends with the same parameters as an unbroken one; the evaluation writes
// predictions that eval reads; inference from the checkpoint reproduces the run's own predictions, works on a
// bundle without gt/, and rejects a config whose model differs from the checkpoint's, naming the key.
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
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

std::string tmp(const std::string& what) {
  return (fs::temp_directory_path() / ("mvhr_stage3_test_" + what + "_" + std::to_string(::getpid()))).string();
}

// A 6-scene dataset at 64×64 with pose and appearance maps, and a stage-2 checkpoint trained on it for a few
// steps (from a few stage-1 steps); made once per test process.
struct Fixture {
  std::string data, stage2_ckpt;
};

const Fixture& fixture() {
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
    Stage1Options s1;
    s1.name = "s1";
    s1.data.dir = x.data;
    s1.model.fusion.sigma = 0.04;
    s1.model.fusion.min_weight = 0.05;
    s1.model.head.hidden = {16};
    s1.train.steps = 6;
    s1.train.threads = 2;
    s1.train.checkpoint_every = 0;
    s1.train.out_dir = out;
    s1.val_every = 0;
    s1.previews = 0;
    run_stage1(s1, to_yaml(s1), false);
    Stage2Options s2;
    s2.name = "s2";
    s2.init_from = out + "/s1/checkpoint.ckpt";
    s2.data = s1.data;
    s2.model.sampling.tau_h = 0.3;
    s2.model.embed.hidden = {16};
    s2.model.projection.hidden = {16};
    s2.model.cross_modal.hidden = {16};
    s2.loss.pixels_per_view = 32;
    s2.loss.ramp_steps = 0;
    s2.train = s1.train;
    run_stage2(s2, to_yaml(s2), false);
    x.stage2_ckpt = out + "/s2/checkpoint.ckpt";
    return x;
  }();
  return f;
}

Stage3Options tiny_options(const std::string& out, const std::string& name) {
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
void expect_inference_error(const Stage3Options& o, const std::string& checkpoint, const std::string& scene,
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
Stage3Options untrained_options(const std::string& out, const std::string& name) {
  Stage3Options o = tiny_options(out, name);
  o.experimental.camera_corrections = o.test_time.refine.enabled = false;
  o.test_time.person_fit.enabled = false;
  o.train.steps = 1;
  o.train.lr = 1e-12;
  return o;
}

// Inference from the run's checkpoint (written under infer_dir) gives the persons the run itself predicted (its
// predictions.json files), joint for joint; with `cameras`, the same cameras too.
void expect_same_persons(const std::vector<std::string>& run_predictions, const std::string& infer_dir, bool cameras) {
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

TEST(Stage3, ResumedRunEndsWithTheSameParametersAsAnUnbrokenOne) {
  const std::string out = tmp("resume");
  fs::remove_all(out);
  Stage3Options a = tiny_options(out, "unbroken");
  const Stage3Result ra = run_stage3(a, to_yaml(a), false);
  EXPECT_EQ(ra.steps_done, 10);
  Stage3Options b = tiny_options(out, "broken");
  EXPECT_TRUE(run_stage3(b, to_yaml(b), false, 4).interrupted);
  EXPECT_FALSE(run_stage3(b, to_yaml(b), true).interrupted);
  const ad::Checkpoint ca = ad::Checkpoint::load(out + "/unbroken/checkpoint.ckpt");
  const ad::Checkpoint cb = ad::Checkpoint::load(out + "/broken/checkpoint.ckpt");
  int corrections = 0;
  double moved = 0;
  for (const auto& [name, t] : ca.tensors()) {
    if (name.rfind("param/", 0) != 0) continue;
    ASSERT_TRUE(cb.has(name)) << name;
    const ad::Tensorf ta = ca.get<float>(name), tb = cb.get<float>(name);
    ASSERT_EQ(ta.numel(), tb.numel()) << name;
    for (ad::Index i = 0; i < ta.numel(); ++i) ASSERT_EQ(ta[i], tb[i]) << name << " " << i;
    if (name.rfind("param/camera_refine.", 0) == 0) {
      ++corrections;
      for (ad::Index i = 0; i < ta.numel(); ++i) moved += std::abs(ta[i]);
    }
  }
  EXPECT_EQ(corrections, 3) << "one correction per training scene";
  EXPECT_GT(moved, 0) << "the corrections trained";
}

TEST(Stage3, EvaluationAndInferenceAgree) {
  const std::string out = tmp("infer");
  fs::remove_all(out);
  const Stage3Options o = tiny_options(out, "run");
  run_stage3(o, to_yaml(o), false);
  const std::string run = out + "/run";
  for (const char* f :
       {"metrics.json", "metrics.md", "baselines/triangulation/metrics.json", "baselines/no_refinement/metrics.json",
        "baselines/gt_labels/metrics.json", "baselines/feed_forward/metrics.json"})
    EXPECT_TRUE(fs::exists(run + "/" + f)) << f;
  const RunRecord rec = read_run_record(run);  // every file it names exists
  EXPECT_EQ(rec.kind, RunKind::kStage3);
  EXPECT_EQ(rec.results.at(result::kMetrics), "metrics.json");
  EXPECT_EQ(rec.results.at("baseline_feed_forward"), "baselines/feed_forward/metrics.json");
  for (const auto& [key, path] : rec.results) EXPECT_TRUE(fs::exists(run + "/" + path)) << key;
  EXPECT_THAT(read_file(run + "/metrics.md"), HasSubstr("feed-forward (without the person fit)"));
  EXPECT_THAT(read_file(run + "/metrics.md"), HasSubstr("triangulation"));
  const std::vector<std::string> preds = scene::find_predictions(run + "/predictions");
  ASSERT_EQ(preds.size(), read_split(o.data.dir, "test").size()) << "the test split's scenes";
  for (const std::string& p : preds) {
    const scene::Predictions pr = scene::read_predictions(p);
    EXPECT_EQ(pr.cameras.size(), 4u);
    EXPECT_TRUE(pr.persons.has_value());
    EXPECT_EQ(pr.view_instances.size(), 4u);
    const std::string dir = fs::path(p).parent_path().string();
    EXPECT_TRUE(fs::exists(dir + "/timing.json"));
    EXPECT_TRUE(fs::exists(dir + "/gaussians.ply"));
    EXPECT_TRUE(fs::exists(dir + "/overlays/" + pr.cameras[0].name + ".png"));
    for (const auto& person : *pr.persons)
      EXPECT_TRUE(fs::exists(dir + "/meshes/person_" + std::to_string(person.id) + ".obj"));
  }
  // Inference from the checkpoint, on copies of the test bundles without gt/: the same predictions.
  const std::string bare = out + "/bare";
  std::vector<std::string> dirs;
  fs::create_directories(bare);
  for (const std::string& p : preds) {
    const std::string name = fs::path(p).parent_path().filename().string();
    fs::copy(o.data.dir + "/" + name, bare + "/" + name, fs::copy_options::recursive);
    fs::remove_all(bare + "/" + name + "/gt");
    dirs.push_back(bare + "/" + name);
  }
  const InferResult r = run_inference(o, run + "/checkpoint.ckpt", dirs, out + "/pred");
  EXPECT_EQ(r.scenes, int(preds.size()));
  EXPECT_GT(r.mean_feedforward_s, 0);
  expect_same_persons(preds, out + "/pred", true);
  // Split persons are merged (cluster.merge_radius). Clusters made small on purpose (similarity 0.99, no minimum
  // weight) give several persons per scene; a merge radius wider than the scene makes them one.
  Stage3Options split = o;
  split.cluster.similarity = 0.99;
  split.cluster.min_weight = 0;
  split.cluster.merge_radius = 0;
  Stage3Options merged = split;
  merged.cluster.merge_radius = 100;
  run_inference(split, run + "/checkpoint.ckpt", dirs, out + "/split");
  run_inference(merged, run + "/checkpoint.ckpt", dirs, out + "/merged");
  for (const std::string& p : preds) {
    const std::string name = fs::path(p).parent_path().filename().string();
    EXPECT_GE(scene::read_predictions(out + "/split/" + name + "/predictions.json").persons->size(), 2u) << name;
    EXPECT_EQ(scene::read_predictions(out + "/merged/" + name + "/predictions.json").persons->size(), 1u) << name;
  }
  // A config whose model sections differ from the checkpoint's spec is rejected with the key and both values.
  Stage3Options other = o;
  other.model.pooling.token_dim = 8;
  try {
    run_inference(other, run + "/checkpoint.ckpt", dirs, out + "/pred2");
    ADD_FAILURE() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("pooling.token_dim (config 8, checkpoint 16)"));
  }
  // The model is the checkpoint's spec: the stage-3 checkpoint stores all three parts, the ones of stages 1 and 2
  // as the stage-2 checkpoint has them.
  const ModelSpec spec = read_model_spec(run + "/checkpoint.ckpt");
  EXPECT_EQ(spec.stages, 3);
  EXPECT_EQ(to_yaml(spec), to_yaml(stage_model_spec(o.model, 3, o.init_from)));
  EXPECT_EQ(spec.fusion.sigma, 0.04);
  EXPECT_EQ(spec.sampling.tau_h, 0.3);
  EXPECT_EQ(spec.pooling.token_dim, 16);
  // A checkpoint of the layout before model specs is an error naming the file and the converter; `mvhr ckpt
  // upgrade`'s conversion (from the older config layout, every stage's sections repeated) gives the same model.
  ad::Checkpoint older = ad::Checkpoint::load(run + "/checkpoint.ckpt");
  older.meta.erase("model_spec");
  older.meta["model"] = nlohmann::json::object();
  older.save(out + "/older.ckpt");
  try {
    run_inference(o, out + "/older.ckpt", dirs, out + "/pred_older");
    ADD_FAILURE() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(out + "/older.ckpt: no \"model_spec\""));
    EXPECT_THAT(e.what(), HasSubstr("mvhr ckpt upgrade"));
  }
  const ModelSpec legacy = legacy_model_spec(
      parse_config_string("stage: 3\nname: old\n" + to_yaml(spec) + "cluster: {}\n", "old/config.yaml"));
  EXPECT_EQ(to_yaml(legacy), to_yaml(spec));
  // A stage-2 checkpoint is not a stage-3 one.
  EXPECT_THROW(run_inference(o, fixture().stage2_ckpt, dirs, out + "/pred3"), std::runtime_error);
  // instance_maps.source "masks" (the default): every predicted instance pixel lies on a person of the view's input
  // mask. A bundle without a view's masks is an error naming the file; source "rendered" runs without them.
  ASSERT_EQ(o.instance_maps.source, "masks");
  int labelled = 0;
  for (const std::string& p : preds) {
    const scene::Predictions pr = scene::read_predictions(p);
    const std::string name = fs::path(p).parent_path().filename().string();
    for (const auto& [view, rel] : pr.view_instances) {
      const scene::InstanceMap pred = scene::read_instance_map(rel);  // read_predictions resolves the paths
      const scene::InstanceMap in =
          scene::read_instance_map(o.data.dir + "/" + name + "/views/" + view + "/instances.png");
      ASSERT_EQ(pred.size(), in.size());
      EXPECT_EQ(((pred.array() > 0) && (in.array() == 0)).count(), 0) << name << " " << view;
      labelled += int((pred.array() > 0).count());
    }
  }
  EXPECT_GT(labelled, 0);
  const std::string no_masks = out + "/no_masks";
  fs::copy(dirs[0], no_masks, fs::copy_options::recursive);
  const std::string masks0 =
      no_masks + "/views/" + scene::read_predictions(preds[0]).cameras[0].name + "/instances.png";
  fs::remove(masks0);
  try {
    run_inference(o, run + "/checkpoint.ckpt", {no_masks}, out + "/pred_no_masks");
    ADD_FAILURE() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(masks0));
    EXPECT_THAT(e.what(), HasSubstr("instance_maps.source"));
  }
  Stage3Options rendered = o;
  rendered.instance_maps.source = "rendered";
  EXPECT_EQ(run_inference(rendered, run + "/checkpoint.ckpt", {no_masks}, out + "/pred_rendered").scenes, 1);
  // person_fit (on by default) reads every view's 2D detections: a bundle without one view's is an error naming
  // the file; with the fit off it runs.
  const std::string no_detections = out + "/no_detections";
  fs::copy(dirs[0], no_detections, fs::copy_options::recursive);
  const std::string det0 =
      no_detections + "/views/" + scene::read_predictions(preds[0]).cameras[1].name + "/keypoints2d.json";
  ASSERT_TRUE(fs::exists(det0));
  fs::remove(det0);
  ASSERT_TRUE(o.test_time.person_fit.enabled);
  expect_inference_error(o, run + "/checkpoint.ckpt", no_detections, out + "/pred_no_det", {det0, "person_fit"});
  Stage3Options unfitted = o;
  unfitted.test_time.person_fit.enabled = false;
  EXPECT_EQ(run_inference(unfitted, run + "/checkpoint.ckpt", {no_detections}, out + "/pred_unfitted").scenes, 1);
  // Detections of another joint set cannot be fitted to the body's joints: an error naming the file and the field.
  scene::ViewDetections coco;
  coco.joint_set = "coco17";
  coco.persons[1] = std::vector<scene::Detection2d>(17, scene::Detection2d{10, 10, 1});
  scene::write_detections(det0, coco);
  expect_inference_error(o, run + "/checkpoint.ckpt", no_detections, out + "/pred_coco",
                         {det0, "\"joint_set\": \"coco17\"", "expected smpl24"});
}

// A 6-scene set at 128×128 made with exact cameras (the depth keeps its noise) under `data`, with the test body;
// `tweak` sets what else the test needs.
void make_exact_camera_set(const std::string& data, const std::function<void(scene::SynthOptions&)>& tweak) {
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
double reprojection_px(const std::string& folder, const std::string& data, int min_views = 1) {
  double sum = 0;
  int n = 0;
  for (const std::string& p : scene::find_predictions(folder)) {
    const scene::Predictions pr = scene::read_predictions(p);
    const scene::SceneBundle b = scene::read_bundle(data + "/" + pr.scene);
    for (const eval::PredictedPerson& q : *pr.persons)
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
// triangulation of the same detections is exact where a joint is seen twice.
TEST(Stage3, PersonFitMovesTheBodiesOntoTheDetections) {
  const std::string out = tmp("person_fit");
  fs::remove_all(out);
  const std::string data = out + "/data";
  make_exact_camera_set(data, [](scene::SynthOptions& so) { so.noise.keypoint_px = 0; });
  Stage3Options plain = untrained_options(out, "plain");
  plain.data.dir = data;
  plain.eval_split = "train";  // more persons
  run_stage3(plain, to_yaml(plain), false);
  Stage3Options fitted = plain;
  fitted.name = "fitted";
  fitted.test_time.person_fit.enabled = true;
  run_stage3(fitted, to_yaml(fitted), false);
  // Persons by the 3D labels (ids = instance ids): the same regressed bodies, fitted and not.
  const double before = reprojection_px(out + "/plain/baselines/gt_labels", data);
  const double after = reprojection_px(out + "/fitted/baselines/gt_labels", data);
  ASSERT_GT(before, 0);
  EXPECT_GT(before, 3.0);
  EXPECT_LT(after, 0.5 * before);
  // The fitted parameters are the fitted body.
  const smpl::BodyModel<double> model(smpl::load_smpl_model(data + "/test_body.npz"));
  int checked = 0;
  for (const std::string& p : scene::find_predictions(out + "/fitted/baselines/gt_labels")) {
    const nlohmann::json j = nlohmann::json::parse(read_file(p));
    for (const nlohmann::json& q : j["persons"]) {
      smpl::SmplParams sp;
      sp.pose = q["smpl"]["global_orient"].get<std::vector<double>>();
      for (double x : q["smpl"]["body_pose"].get<std::vector<double>>()) sp.pose.push_back(x);
      sp.betas = q["smpl"]["betas"].get<std::vector<double>>();
      for (int a = 0; a < 3; ++a) sp.transl[std::size_t(a)] = q["smpl"]["transl"][std::size_t(a)].get<double>();
      sp.scale = q["smpl"]["scale"].get<double>();
      const smpl::PosedBody b = smpl::pose_body(model, sp);
      for (int r = 0; r < 24; ++r)
        for (int a = 0; a < 3; ++a)
          EXPECT_NEAR(b.joints[r * 3 + a], q["joints3d"][std::size_t(r)][std::size_t(a)].get<double>(), 1e-4);
      ++checked;
    }
  }
  EXPECT_GE(checked, 3);
  EXPECT_LT(reprojection_px(out + "/fitted/baselines/triangulation", data, 2), 1e-3);
}

}  // namespace
}  // namespace mvhr::train

namespace mvhr::train {
namespace {

// The pooling inputs of configs/stage3_large.yaml: pool_mlp reads [f̃; ḡ; κ r; (f̃; ḡ) ⊗ κ r], the root-relative
// joint, root orientation, body pose and shape terms are logged, inference from the checkpoint gives the run's
// predictions, and a config without the sampled maps is rejected by name.
TEST(Stage3, SampledMapsMomentsAndTheGroundTruthTermsTrainAndInfer) {
  const std::string out = tmp("large_options");
  fs::remove_all(out);
  Stage3Options o = tiny_options(out, "run");
  o.experimental.camera_corrections = o.test_time.refine.enabled = false;
  o.model.pooling.sampled_maps = o.model.pooling.moments = true;
  o.model.pooling.position_scale = 5;
  o.loss.lambda_j3d_local = 1;
  o.loss.lambda_root = 1;
  o.loss.lambda_pose = o.loss.lambda_shape = 1;
  run_stage3(o, to_yaml(o), false);
  const std::string run = out + "/run";
  EXPECT_THAT(read_file(run + "/log.jsonl"), HasSubstr("\"j3d_local\""));
  for (const char* term : {"\"root\"", "\"pose\"", "\"shape\""})
    EXPECT_THAT(read_file(run + "/log.jsonl"), HasSubstr(term));
  const ad::Checkpoint ck = ad::Checkpoint::load(run + "/checkpoint.ckpt");
  // fuse_mlp reads [f, g]: F + G columns into its 16 hidden units.
  const ad::Index fg = ck.get<float>("param/fuse_mlp.layers.0.weight").numel() / 16;
  EXPECT_EQ(ck.get<float>("param/pool_mlp.layers.0.weight").numel(), 16 * (4 * fg + 3));
  std::vector<std::string> dirs;
  for (const std::string& name : read_split(o.data.dir, "test")) dirs.push_back(o.data.dir + "/" + name);
  run_inference(o, run + "/checkpoint.ckpt", dirs, out + "/pred");
  expect_same_persons(scene::find_predictions(run + "/predictions"), out + "/pred", false);
  Stage3Options other = o;
  other.model.pooling.sampled_maps = false;
  try {
    run_inference(other, run + "/checkpoint.ckpt", dirs, out + "/pred2");
    ADD_FAILURE() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("pooling.sampled_maps"));
  }
}

// Median angle (deg) between the predicted and the true root orientation of the persons pooled over the 3D labels
// (baselines/gt_labels: person id = ground-truth id) of a run's evaluated scenes.
double median_root_error_deg(const std::string& run, const std::string& data) {
  std::vector<double> angles;
  for (const std::string& p : scene::find_predictions(run + "/baselines/gt_labels")) {
    const std::string name = fs::path(p).parent_path().filename().string();
    const nlohmann::json pred = nlohmann::json::parse(read_file(p));
    const nlohmann::json gt = nlohmann::json::parse(read_file(data + "/" + name + "/gt/persons.json"));
    const nlohmann::json frame = nlohmann::json::parse(read_file(data + "/" + name + "/gt/frame.json"));
    Eigen::Matrix3d F;
    for (int a = 0; a < 9; ++a) F(a / 3, a % 3) = frame["R"][a].get<double>();
    auto rot = [](const nlohmann::json& aa) {
      return geom::axis_angle_to_matrix(Eigen::Vector3d(aa[0].get<double>(), aa[1].get<double>(), aa[2].get<double>()));
    };
    for (const nlohmann::json& q : pred["persons"])
      for (const nlohmann::json& g : gt["persons"])
        if (g["id"] == q["id"])
          angles.push_back(
              geom::rotation_angle_between(F * rot(q["smpl"]["global_orient"]), rot(g["smpl"]["global_orient"])) * 180 /
              M_PI);
  }
  if (angles.empty()) return 180;
  std::nth_element(angles.begin(), angles.begin() + std::ptrdiff_t(angles.size() / 2), angles.end());
  return angles[angles.size() / 2];
}

// The j3d term of a run's first logged step (log_every = 1).
double first_j3d(const std::string& run) {
  const std::string log = read_file(run + "/log.jsonl");
  return nlohmann::json::parse(log.substr(0, log.find('\n'))).at("j3d").get<double>();
}

// loss.targets_frame camera_alignment: the 3D targets go into the estimated frame by the camera alignment instead of
// gt/frame.json. On the fixture's noisy cameras the two frames differ, so the first step's j3d term differs (the
// same scenes, untrained); with exact cameras they agree (CentreFromMapsAndUprightRootsStartAtTheirMeasurements).
TEST(Stage3, AlignByCamerasMovesTheTargetsWhereTheCamerasAreOff) {
  const std::string out = tmp("align_by_cameras");
  fs::remove_all(out);
  Stage3Options o = untrained_options(out, "frame");
  run_stage3(o, to_yaml(o), false);
  Stage3Options a = o;
  a.name = "cameras";
  a.loss.targets_frame = TargetsFrame::kCameraAlignment;
  run_stage3(a, to_yaml(a), false);
  const double by_frame = first_j3d(out + "/frame"), by_cameras = first_j3d(out + "/cameras");
  EXPECT_GT(std::abs(by_cameras - by_frame), 1e-3 * by_frame) << by_frame << " " << by_cameras;
}

// smpl_head.root: maps: before any training (lr ≈ 0) each person's root is its measurement from the orient
// maps (0.15 rad per axis and view, averaged over the visible views) — far closer to the truth than the training
// bodies' mean orientation the root otherwise starts at; inference from the checkpoint gives the run's
// predictions; a bundle without the orient channels is an error naming its file and the channels.
TEST(Stage3, RootFromMapsStartsAtTheMeasuredOrientation) {
  const std::string out = tmp("root_maps");
  fs::remove_all(out);
  Stage3Options o = untrained_options(out, "maps");
  o.model.smpl_head.root = smpl::RootSource::kMaps;
  run_stage3(o, to_yaml(o), false);
  Stage3Options plain = o;
  plain.name = "plain";
  plain.model.smpl_head.root = smpl::RootSource::kRegressed;
  run_stage3(plain, to_yaml(plain), false);
  const double with_maps = median_root_error_deg(out + "/maps", o.data.dir);
  const double without = median_root_error_deg(out + "/plain", o.data.dir);
  EXPECT_LT(with_maps, 20.0);
  EXPECT_GT(without, 2 * with_maps);
  std::vector<std::string> dirs;
  for (const std::string& name : read_split(o.data.dir, "test")) dirs.push_back(o.data.dir + "/" + name);
  run_inference(o, out + "/maps/checkpoint.ckpt", dirs, out + "/pred");
  expect_same_persons(scene::find_predictions(out + "/maps/predictions"), out + "/pred", false);
  // The first test scene without its orient channels in view 0.
  const std::string bare = out + "/bare";
  fs::copy(dirs[0], bare, fs::copy_options::recursive);
  const std::string view0 = bare + "/views/" + scene::read_bundle(bare).views[0].name + "/backbone.exr";
  scene::FloatImage bb = scene::read_exr(view0);
  std::erase_if(bb.channels, [](const auto& kv) { return kv.first.starts_with("orient."); });
  scene::write_exr(view0, bb);
  expect_inference_error(o, out + "/maps/checkpoint.ckpt", bare, out + "/pred_bare", {view0, "orient.000..005"});
}

// Per person pooled over the 3D labels (baselines/gt_labels) of a run's evaluated scenes, in the true world: the
// predicted pelvis's distance to the true one (m) and the angle (deg) between the predicted root's up axis and the
// world's up (+y; the synthetic people stand upright). Medians.
struct PelvisAndTilt {
  double pelvis_m = 1e9, tilt_deg = 180;
  int persons = 0;
};
PelvisAndTilt median_pelvis_and_tilt(const std::string& run, const std::string& data) {
  std::vector<double> d, tilt;
  for (const std::string& p : scene::find_predictions(run + "/baselines/gt_labels")) {
    const std::string name = fs::path(p).parent_path().filename().string();
    const nlohmann::json pred = nlohmann::json::parse(read_file(p));
    const nlohmann::json gt = nlohmann::json::parse(read_file(data + "/" + name + "/gt/persons.json"));
    const nlohmann::json frame = nlohmann::json::parse(read_file(data + "/" + name + "/gt/frame.json"));
    Eigen::Matrix3d F;
    for (int a = 0; a < 9; ++a) F(a / 3, a % 3) = frame["R"][a].get<double>();
    const Eigen::Vector3d t(frame["t"][0].get<double>(), frame["t"][1].get<double>(), frame["t"][2].get<double>());
    const double s = frame["s"].get<double>();
    for (const nlohmann::json& q : pred["persons"])
      for (const nlohmann::json& g : gt["persons"])
        if (g["id"] == q["id"]) {
          const nlohmann::json& a = q["joints3d"][0];
          const Eigen::Vector3d x = s * F * Eigen::Vector3d(a[0], a[1], a[2]) + t;
          const nlohmann::json& b = g["joints3d"][0];
          d.push_back((x - Eigen::Vector3d(b[0], b[1], b[2])).norm());
          const nlohmann::json& r = q["smpl"]["global_orient"];
          const Eigen::Matrix3d R = F * geom::axis_angle_to_matrix(Eigen::Vector3d(r[0], r[1], r[2]));
          tilt.push_back(std::acos(std::clamp(R(1, 1), -1.0, 1.0)) * 180 / M_PI);
        }
  }
  PelvisAndTilt out;
  out.persons = int(d.size());
  if (d.empty()) return out;
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  out.pelvis_m = median(d);
  out.tilt_deg = median(tilt);
  return out;
}

// smpl_head.pelvis: maps and root: maps_upright, untrained (lr ≈ 0), on a set made with exact cameras and exact
// centre maps (the depth keeps its noise): each person's pelvis starts at its centre triangulated from the maps,
// which is then the true pelvis up to float rounding, against several centimetres from the tokens' centroid; and
// each measured root is turned upright by the ground plane fitted to the non-human tokens, against the per-view
// measurements' tilt of several degrees. Inference agrees with the run; a bundle without the centre channels is an
// error naming its file and the channels.
TEST(Stage3, CentreFromMapsAndUprightRootsStartAtTheirMeasurements) {
  const std::string out = tmp("centre_maps");
  fs::remove_all(out);
  const std::string data = out + "/data";
  make_exact_camera_set(data, [](scene::SynthOptions& so) {
    so.orient_maps = so.centre_maps = true;
    so.noise.centre_px = 0;
  });
  Stage3Options o = untrained_options(out, "centred");
  o.data.dir = data;
  o.eval_split = "train";  // more persons
  o.model.smpl_head.root = smpl::RootSource::kMapsUpright;
  o.model.smpl_head.pelvis = smpl::PelvisSource::kMaps;
  run_stage3(o, to_yaml(o), false);
  Stage3Options plain = o;
  plain.name = "plain";
  plain.model.smpl_head.root = smpl::RootSource::kMaps;
  plain.model.smpl_head.pelvis = smpl::PelvisSource::kCentroid;
  run_stage3(plain, to_yaml(plain), false);
  Stage3Options aligned = o;  // exact cameras: the camera alignment is the exact frame, so the targets agree
  aligned.name = "aligned";
  aligned.loss.targets_frame = TargetsFrame::kCameraAlignment;
  run_stage3(aligned, to_yaml(aligned), false);
  EXPECT_NEAR(first_j3d(out + "/aligned"), first_j3d(out + "/centred"), 1e-4 * first_j3d(out + "/centred"));
  const PelvisAndTilt with = median_pelvis_and_tilt(out + "/centred", data);
  const PelvisAndTilt without = median_pelvis_and_tilt(out + "/plain", data);
  ASSERT_GE(with.persons, 3);
  EXPECT_LT(with.pelvis_m, 1e-3);
  EXPECT_GT(without.pelvis_m, 0.02);
  EXPECT_LT(with.tilt_deg, 1.0);
  EXPECT_GT(without.tilt_deg, 3.0);
  std::vector<std::string> dirs;
  for (const std::string& name : read_split(data, "train")) dirs.push_back(data + "/" + name);
  run_inference(o, out + "/centred/checkpoint.ckpt", dirs, out + "/pred");
  expect_same_persons(scene::find_predictions(out + "/centred/predictions"), out + "/pred", false);
  const std::string bare = out + "/bare";
  fs::copy(dirs[0], bare, fs::copy_options::recursive);
  const std::string view0 = bare + "/views/" + scene::read_bundle(bare).views[0].name + "/backbone.exr";
  scene::FloatImage bb = scene::read_exr(view0);
  std::erase_if(bb.channels, [](const auto& kv) { return kv.first.starts_with("centre."); });
  scene::write_exr(view0, bb);
  expect_inference_error(o, out + "/centred/checkpoint.ckpt", bare, out + "/pred_bare", {view0, "centre.000..002"});
  // Two of the three channels: an error naming the file, the count and what was expected.
  bb = scene::read_exr(dirs[0] + "/views/" + scene::read_bundle(bare).views[0].name + "/backbone.exr");
  bb.channels.erase("centre.002");
  scene::write_exr(view0, bb);
  expect_inference_error(o, out + "/centred/checkpoint.ckpt", bare, out + "/pred_short",
                         {view0, "2 centre.NNN channels; expected 3"});
}

// A dataset whose persons have joints but no SMPL fits: the terms against SMPL parameters are an error naming the
// weights that ask for them (not silently skipped); the joint terms alone train.
TEST(Stage3, SmplTermsOnDataWithoutSmplFitsAreAnErrorNamingTheWeights) {
  const std::string out = tmp("no_smpl");
  fs::remove_all(out);
  const std::string data = out + "/data";
  fs::create_directories(out);
  fs::copy(fixture().data, data, fs::copy_options::recursive);
  int stripped = 0;
  for (const auto& e : fs::recursive_directory_iterator(data))
    if (e.path().filename() == "persons.json") {
      nlohmann::json j = nlohmann::json::parse(read_file(e.path().string()));
      for (nlohmann::json& p : j["persons"]) stripped += int(p.erase("smpl"));
      write_file_atomic(e.path().string(), j.dump());
    }
  ASSERT_GT(stripped, 0);
  Stage3Options o = tiny_options(out, "run");
  o.data.dir = data;
  o.data.body_model = fixture().data + "/test_body.npz";
  o.experimental.camera_corrections = o.test_time.refine.enabled = false;
  o.train.steps = 2;
  o.loss.lambda_pose = 1;
  o.loss.lambda_root = 0.5;
  try {
    run_stage3(o, to_yaml(o), false);
    ADD_FAILURE() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("loss.lambda_root, loss.lambda_pose > 0"));
    EXPECT_THAT(e.what(), HasSubstr("gt/persons.json"));
  }
  o.loss.lambda_pose = o.loss.lambda_root = 0;
  o.name = "joints_only";
  EXPECT_EQ(run_stage3(o, to_yaml(o), false).steps_done, 2);
}

TEST(Stage3, AblationWithoutTheUnifiedSpaceTrainsOnPerViewTokens) {
  const std::string out = tmp("ablation");
  fs::remove_all(out);
  Stage3Options o = tiny_options(out, "perview");
  o.ablation = Stage3Ablation::kNoUnified;
  o.test_time.refine.enabled = false;
  const Stage3Result r = run_stage3(o, to_yaml(o), false);
  EXPECT_EQ(r.steps_done, 10);
  const nlohmann::json m = nlohmann::json::parse(read_file(out + "/perview/metrics.json"));
  ASSERT_TRUE(m.contains("scenes"));
  EXPECT_EQ(m["scenes"].size(), read_split(o.data.dir, "test").size());
  EXPECT_THAT(read_file(out + "/perview/metrics.md"), HasSubstr("w/o unified 3D feature space"));
  EXPECT_EQ(read_run_record(out + "/perview").results.at(result::kMetrics), "metrics.json");
  // The per-view model has no camera corrections (one view per training scene).
  const ad::Checkpoint ck = ad::Checkpoint::load(out + "/perview/checkpoint.ckpt");
  for (const auto& [name, t] : ck.tensors()) EXPECT_EQ(name.find("camera_refine."), std::string::npos) << name;
}

}  // namespace
}  // namespace mvhr::train

namespace mvhr::train {
namespace {

// The w/o-SCL ablation's persons: the shuffled per-view masks linked through shared tokens give token labels that
// follow the ground-truth persons (one label per person, up to renaming), independent of the shuffle's seed.
TEST(Stage3, NoSclLabelsFollowThePersonsUpToRenaming) {
  const Stage3Options o = tiny_options(tmp("noscl"), "noscl");
  const ModelSpec spec = read_model_spec(fixture().stage2_ckpt);
  std::vector<Stage2Scene> scenes = load_stage2_scenes(spec, o.data, "train", 0, nullptr);
  ASSERT_FALSE(scenes.empty());
  int labelled = 0;
  for (const Stage2Scene& c : scenes) {
    const std::vector<std::int32_t> a = no_scl_token_labels(c, 1), b = no_scl_token_labels(c, 99);
    ASSERT_EQ(a.size(), std::size_t(c.s1.f.rows()));
    ASSERT_EQ(a.size(), c.labels3d.size());
    std::map<std::int32_t, std::map<std::int32_t, int>> by;  // no-SCL label → 3D label → tokens
    std::map<std::int32_t, std::int32_t> a_to_b;
    for (std::size_t t = 0; t < a.size(); ++t) {
      EXPECT_EQ(a[t] == 0, b[t] == 0) << "the shuffle's seed only renames";
      if (a[t] == 0) continue;
      auto [it, fresh] = a_to_b.emplace(a[t], b[t]);
      EXPECT_EQ(it->second, b[t]) << "the same partition of the tokens under another seed";
      if (c.labels3d[t] == 0) continue;  // mostly background at its projections: no person to compare with
      ++by[a[t]][c.labels3d[t]];
      ++labelled;
    }
    for (const auto& [label, counts] : by) {
      int total = 0, best = 0;
      for (const auto& [l3, n] : counts) total += n, best = std::max(best, n);
      EXPECT_GE(best, 0.8 * total) << c.s1.sample.name << ": no-SCL person " << label << " mixes persons"
                                   << ::testing::PrintToString(counts);
    }
  }
  EXPECT_GT(labelled, 0) << "no token got a person";
}

}  // namespace
}  // namespace mvhr::train
