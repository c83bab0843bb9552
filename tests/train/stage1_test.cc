// Stage 1 on a tiny generated dataset: an interrupted + resumed run ends with the same parameters as an unbroken
// one; the outputs exist and parse; the human-evaluation pieces against plain references (point–triangle
// distance by dense sampling, mask fusion on a hand-made scene, labels from the posed bodies).
#include "train/stage1.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <random>

#include "autodiff/checkpoint.h"
#include "scene/masks.h"
#include "scene/synth.h"
#include "smpl/test_body.h"
#include "splat/ply.h"
#include "train/run_record.h"
#include "util/atomic_file.h"

namespace mvhr::train {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

// A 6-scene dataset at 64×64, generated once per test binary.
const std::string& dataset() {
  static const std::string dir = [] {
    // Per process: ctest runs the test cases of this file as separate processes, possibly at once.
    const fs::path d = fs::temp_directory_path() / ("mvhr_stage1_test_data_" + std::to_string(::getpid()));
    fs::remove_all(d);
    scene::SynthOptions o;
    o.scenes = 6;
    o.width = o.height = 64;
    o.max_persons = 2;
    o.geo_channels = 6;
    o.pose_channels = o.app_channels = 0;
    o.split = {0.5, 0.25, 0.25};
    o.stride = 4;
    const smpl::SmplModelData body = smpl::make_test_body();
    smpl::write_smpl_model((d / "test_body.npz").string(), body, false);
    scene::generate_dataset(o, body, d.string(), "test", "h");
    return d.string();
  }();
  return dir;
}

Stage1Options tiny_options(const std::string& out, const std::string& name) {
  Stage1Options o;
  o.name = name;
  o.data.dir = dataset();
  o.model.fusion.sigma = 0.04;
  o.model.fusion.min_weight = 0.05;
  o.model.head.hidden = {16};
  o.train.steps = 12;
  o.train.lr = 1e-2;
  o.train.threads = 2;
  o.train.checkpoint_every = 0;
  o.train.log_every = 1;
  o.train.out_dir = out;
  o.val_every = 5;
  return o;
}

std::string yaml_of(const Stage1Options& o) { return to_yaml(o); }

TEST(Stage1, ResumedRunEndsWithTheSameParametersAsAnUnbrokenOne) {
  const std::string out =
      (fs::temp_directory_path() / ("mvhr_stage1_test_runs_" + std::to_string(::getpid()))).string();
  fs::remove_all(out);
  Stage1Options a = tiny_options(out, "unbroken");
  const Stage1Result ra = run_stage1(a, yaml_of(a), false);
  EXPECT_EQ(ra.steps_done, 12);
  Stage1Options b = tiny_options(out, "broken");
  const Stage1Result rb1 = run_stage1(b, yaml_of(b), false, 7);
  EXPECT_TRUE(rb1.interrupted);
  EXPECT_EQ(rb1.steps_done, 7);
  const Stage1Result rb2 = run_stage1(b, yaml_of(b), true);
  EXPECT_FALSE(rb2.interrupted);
  const ad::Checkpoint ca = ad::Checkpoint::load(out + "/unbroken/checkpoint.ckpt");
  const ad::Checkpoint cb = ad::Checkpoint::load(out + "/broken/checkpoint.ckpt");
  ad::ParameterStore<float> sa, sb;
  fusion::GaussianHead<float> ha(sa, "gaussian_head", 9, a.model.head, a.model.fusion.sigma, 0),
      hb(sb, "gaussian_head", 9, b.model.head, b.model.fusion.sigma, 0);
  ad::load_parameters_strict(ca, sa);
  ad::load_parameters_strict(cb, sb);
  ASSERT_EQ(sa.size(), sb.size());
  for (std::size_t k = 0; k < sa.all().size(); ++k) {
    const auto& pa = *sa.all()[k];
    const auto& pb = *sb.all()[k];
    ASSERT_EQ(pa.name, pb.name);
    for (ad::Index i = 0; i < pa.value.numel(); ++i) ASSERT_EQ(pa.value[i], pb.value[i]) << pa.name << " " << i;
  }
  // The optimiser really moved the parameters.
  ad::ParameterStore<float> s0;
  fusion::GaussianHead<float> h0(s0, "gaussian_head", 9, a.model.head, a.model.fusion.sigma,
                                 std::uint64_t(a.train.seed));
  double moved = 0;
  for (std::size_t k = 0; k < s0.all().size(); ++k)
    for (ad::Index i = 0; i < s0.all()[k]->value.numel(); ++i)
      moved += std::abs(s0.all()[k]->value[i] - sa.all()[k]->value[i]);
  EXPECT_GT(moved, 1e-3);
  // The same log lines (step, losses) in both runs.
  auto losses = [](const std::string& path) {
    std::ifstream in(path);
    std::vector<double> v;
    for (std::string line; std::getline(in, line);) {
      const nlohmann::json j = nlohmann::json::parse(line);
      if (j.contains("loss")) v.push_back(j["loss"].get<double>());
    }
    return v;
  };
  EXPECT_EQ(losses(out + "/unbroken/log.jsonl"), losses(out + "/broken/log.jsonl"));
  // A different config cannot resume this run.
  Stage1Options c = b;
  c.train.lr = 2e-2;
  EXPECT_THROW(run_stage1(c, yaml_of(c), true), std::runtime_error);
}

TEST(Stage1, WritesTheEvaluationRendersAndTokens) {
  const std::string out =
      (fs::temp_directory_path() / ("mvhr_stage1_test_outputs_" + std::to_string(::getpid()))).string();
  fs::remove_all(out);
  Stage1Options o = tiny_options(out, "run");
  o.loss.mask = MaskMode::kLiteral;  // the paper's variant runs too
  const Stage1Result r = run_stage1(o, yaml_of(o), false);
  const std::string dir = out + "/run";
  for (const char* f : {"config.yaml", "provenance.json", "log.jsonl", "checkpoint.ckpt", "human_confidence.json",
                        "human_confidence.md", "report.md", "run.json"})
    EXPECT_TRUE(fs::exists(dir + "/" + f)) << f;
  const RunRecord rec = read_run_record(dir);  // the typed record of what the run wrote, for mvhr report
  EXPECT_EQ(rec.kind, RunKind::kStage1);
  EXPECT_EQ(rec.name, "run");
  EXPECT_EQ(rec.results.at(result::kHumanConfidence), "human_confidence.json");
  for (const auto& [key, path] : rec.results) EXPECT_TRUE(fs::exists(dir + "/" + path)) << key;
  const nlohmann::json hc = nlohmann::json::parse(read_file(dir + "/human_confidence.json"));
  for (const char* m : {"learned", "mask_fusion"})
    for (const char* k : {"precision", "recall", "F1", "PR-AUC"}) {
      ASSERT_TRUE(hc[m].contains(k)) << m << " " << k;
      EXPECT_GE(hc[m][k].get<double>(), 0.0);
      EXPECT_LE(hc[m][k].get<double>(), 1.0);
    }
  EXPECT_EQ(hc["learned"]["PR-AUC"].get<double>(), r.learned.PR_AUC);
  for (const char* m : {"learned", "mask_fusion"}) {  // the curve behind PR-AUC, for the report's plot
    const auto& c = hc[m]["pr_curve"];
    ASSERT_TRUE(c["recall"].is_array()) << m;
    ASSERT_FALSE(c["recall"].empty()) << m;
    EXPECT_EQ(c["recall"].size(), c["precision"].size());
    EXPECT_NEAR(c["recall"].back().get<double>(), 1.0, 1e-12) << "the lowest threshold takes every token";
  }
  EXPECT_GT(r.learned.positives, 0) << "some tokens lie on people";
  bool have_png = false;
  std::string ply;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().extension() == ".ply") ply = e.path().string();
  }
  for (const auto& e : fs::directory_iterator(dir + "/renders")) have_png = have_png || e.path().extension() == ".png";
  EXPECT_TRUE(have_png);
  ASSERT_FALSE(ply.empty());
  const splat::GaussianCloud cloud = splat::read_gaussians_ply(ply);
  ASSERT_EQ(cloud.extra_names, std::vector<std::string>{"human_confidence"});
  EXPECT_GT(cloud.size(), 10);
  EXPECT_THAT(read_file(dir + "/report.md"), HasSubstr("mask fusion"));
  // Validation records in the log.
  EXPECT_THAT(read_file(dir + "/log.jsonl"), HasSubstr("\"human_PR-AUC\""));
}

TEST(HumanEval, PointTriangleDistanceMatchesDenseSampling) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> U(-1, 1);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector3d a(U(rng), U(rng), U(rng)), b(U(rng), U(rng), U(rng)), c(U(rng), U(rng), U(rng));
    const Eigen::Vector3d x(2 * U(rng), 2 * U(rng), 2 * U(rng));
    double best = 1e9;
    const int n = 300;
    for (int i = 0; i <= n; ++i)
      for (int j = 0; i + j <= n; ++j) {
        const double u = double(i) / n, v = double(j) / n;
        best = std::min(best, (x - (a + u * (b - a) + v * (c - a))).norm());
      }
    const double d = point_triangle_distance(x, a, b, c);
    EXPECT_LE(d, best + 1e-12) << trial;  // never above a sampled point's distance
    EXPECT_GE(d, best - 0.02 * (b - a).norm() - 0.02 * (c - a).norm()) << trial;  // within the sampling step
  }
}

TEST(HumanEval, MaskFusionAveragesTheMaskOverViewsWhereTheDepthAgrees) {
  SceneSample s;
  s.tokens.p.resize(3, 3);
  s.tokens.p << 0, 0, 2,  // seen by both views, on the mask in view 0 only
      0, 0, 5,            // behind the backbone depth (2) in both views: occluded, score 0
      9, 0, 2;            // outside both images
  for (int v = 0; v < 2; ++v) {
    ViewData vd;
    vd.camera.name = "v" + std::to_string(v);
    vd.camera.width = vd.camera.height = 16;
    vd.camera.fx = vd.camera.fy = 16;
    vd.camera.cx = vd.camera.cy = 8;
    vd.feature_width = vd.feature_height = 4;
    vd.depth.assign(16, 2.0f);
    vd.mask = ad::Tensorf(ad::Shape{256, 1});
    if (v == 0) vd.mask.fill(1.f);
    s.views.push_back(vd);
  }
  const std::vector<double> score = mask_fusion_scores(s, 0.05);
  ASSERT_EQ(score.size(), 3u);
  EXPECT_DOUBLE_EQ(score[0], 0.5);
  EXPECT_DOUBLE_EQ(score[1], 0.0);
  EXPECT_DOUBLE_EQ(score[2], 0.0);
}

TEST(HumanEval, TokensOnTheBodyAreLabelledHuman) {
  const scene::SceneGroundTruth gt = scene::read_scene_ground_truth(dataset() + "/scene_0000");
  const smpl::BodyModel<double> model(smpl::load_smpl_model(dataset() + "/test_body.npz"));
  const scene::PosedPerson body = scene::pose_gt_person(model, 1, *gt.persons[0].smpl, "test");
  SceneSample s;
  s.frame = geom::Sim3{};  // tokens given in world coordinates
  s.tokens.p.resize(3, 3);
  s.tokens.p.row(0) = body.vertices.row(100).cast<float>();                                     // on the surface
  s.tokens.p.row(1) = (body.vertices.row(100) + Eigen::RowVector3d(0.05, 0, 0)).cast<float>();  // 5 cm off it
  s.tokens.p.row(2) = (body.joints.row(0) + Eigen::RowVector3d(0, 5, 0)).cast<float>();         // 5 m above the pelvis
  const std::vector<std::uint8_t> l = token_human_labels(s, gt, model, 0.08);
  EXPECT_EQ(l[0], 1);
  EXPECT_EQ(l[1], 1);
  EXPECT_EQ(l[2], 0);
}

}  // namespace
}  // namespace mvhr::train
