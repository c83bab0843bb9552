// Stage 3 with the optional inputs and choices: the sampled maps and moments, the terms against ground-truth SMPL
// parameters, the root and pelvis from a single-view regressor's maps, the targets' frame, the ablations.
#include "tests/train/stage3_fixture.h"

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
