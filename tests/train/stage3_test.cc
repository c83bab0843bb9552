// Stages 1 → 2 → 3 and `mvhr infer` on a tiny generated dataset: an interrupted + resumed stage-3 run (with the
// per-scene camera corrections) ends with the same parameters as an unbroken one; the evaluation writes
// predictions that eval reads; inference from the checkpoint reproduces the run's own predictions, works on a
// bundle without gt/, and rejects a config whose model differs from the checkpoint's, naming the key.
#include "tests/train/stage3_fixture.h"

namespace mvhr::train {
namespace {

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
        "baselines/gt_labels/metrics.json", "baselines/feed_forward/metrics.json", "baselines/mean_pose/metrics.json"})
    EXPECT_TRUE(fs::exists(run + "/" + f)) << f;
  const RunRecord rec = read_run_record(run);  // every file it names exists
  EXPECT_EQ(rec.kind, RunKind::kStage3);
  EXPECT_EQ(rec.results.at(result::kMetrics), "metrics.json");
  EXPECT_EQ(rec.results.at("baseline_feed_forward"), "baselines/feed_forward/metrics.json");
  for (const auto& [key, path] : rec.results) EXPECT_TRUE(fs::exists(run + "/" + path)) << key;
  // The feed-forward model and the model with its test-time steps in separate blocks, each with its time; the
  // constant mean pose beside them.
  const std::string md = read_file(run + "/metrics.md");
  EXPECT_THAT(md, HasSubstr("| **feed-forward** |"));
  EXPECT_THAT(md, HasSubstr("| **with test-time steps** |"));
  EXPECT_THAT(md, HasSubstr("| ours + photometric camera refinement + person fit | "));
  EXPECT_THAT(md, HasSubstr("constant mean pose"));
  EXPECT_LT(md.find("| **feed-forward** |"), md.find("| **with test-time steps** |"));
  const nlohmann::json mp = nlohmann::json::parse(read_file(run + "/baselines/mean_pose/metrics.json"));
  EXPECT_GT(mp["training_persons"].get<int>(), 0);
  EXPECT_GT(mp["mean"]["PA-MPJPE"].get<double>(), 0);
  EXPECT_THAT(read_file(run + "/metrics.md"), HasSubstr("triangulation"));
  const std::vector<std::string> preds = scene::find_predictions(run + "/predictions");
  ASSERT_EQ(preds.size(), read_split(o.data.dir, "test").size()) << "the test split's scenes";
  for (const std::string& p : preds) {
    const scene::Predictions pr = scene::read_predictions(p);
    EXPECT_EQ(pr.cameras.size(), 4u);
    EXPECT_TRUE(pr.persons.has_value());
    EXPECT_EQ(pr.view_instances.size(), 4u);
    const std::string dir = fs::path(p).parent_path().string();
    ASSERT_TRUE(fs::exists(dir + "/timing.json"));
    const nlohmann::json tj = nlohmann::json::parse(read_file(dir + "/timing.json"));
    // The instance maps' renders: no more Gaussians projected than tokens in the views.
    const long long projected = tj["instance_maps"]["gaussians"].get<long long>();
    EXPECT_GT(projected, 0) << dir;
    EXPECT_LE(projected, tj["tokens"].get<long long>() * tj["views"].get<long long>()) << dir;
    EXPECT_GT(tj["instance_maps"]["pixel_pairs"].get<long long>(), 0) << dir;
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
  // The feed-forward row is the network alone: inference with every test-time step off gives its persons and
  // cameras, and they differ from the run's (the steps did something).
  Stage3Options bare_model = o;
  bare_model.test_time.refine.enabled = bare_model.test_time.person_fit.enabled = false;
  run_inference(bare_model, run + "/checkpoint.ckpt", dirs, out + "/pred_ff");
  const std::vector<std::string> ff_preds = scene::find_predictions(run + "/baselines/feed_forward");
  ASSERT_EQ(ff_preds.size(), preds.size());
  expect_same_persons(ff_preds, out + "/pred_ff", true);
  double moved = 0;
  for (const std::string& p : preds) {
    const std::string name = fs::path(p).parent_path().filename().string();
    const scene::Predictions a = scene::read_predictions(p);
    const scene::Predictions b = scene::read_predictions(out + "/pred_ff/" + name + "/predictions.json");
    for (std::size_t k = 0; k < std::min(a.persons->size(), b.persons->size()); ++k)
      moved += ((*a.persons)[k].joints3d - (*b.persons)[k].joints3d).cwiseAbs().maxCoeff();
  }
  EXPECT_GT(moved, 1e-4) << "the test-time steps changed the persons";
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
  ASSERT_EQ(fitted.test_time.person_fit.pose_prior_deg, 0);  // the rigid fit: where the body is, its turn and size
  run_stage3(fitted, to_yaml(fitted), false);
  // Persons by the 3D labels (ids = instance ids): the same regressed bodies, fitted and not.
  const double before = reprojection_px(out + "/plain/baselines/gt_labels", data);
  const double after = reprojection_px(out + "/fitted/baselines/gt_labels", data);
  ASSERT_GT(before, 0);
  EXPECT_GT(before, 3.0);
  EXPECT_LT(after, 0.5 * before);
  // With the pose corrected too the joints come closer still.
  Stage3Options posed = fitted;
  posed.name = "posed";
  posed.test_time.person_fit.pose_prior_deg = 7;  // as configs/stage3.yaml
  run_stage3(posed, to_yaml(posed), false);
  const double after_pose = reprojection_px(out + "/posed/baselines/gt_labels", data);
  EXPECT_LT(after_pose, 0.5 * after) << "before " << before << " px, rigid " << after << " px";
  // The fitted parameters are the fitted body.
  const smpl::BodyModel<double> model(smpl::load_smpl_model(data + "/test_body.npz"));
  int checked = 0;
  for (const std::string run_name : {"fitted", "posed"})
    for (const std::string& p : scene::find_predictions(out + "/" + run_name + "/baselines/gt_labels")) {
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
  EXPECT_GE(checked, 6);
  EXPECT_LT(reprojection_px(out + "/fitted/baselines/triangulation", data, 2), 1e-3);
}

}  // namespace
}  // namespace mvhr::train
