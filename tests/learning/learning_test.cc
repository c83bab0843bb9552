// Each stage learns what it is for, on a small fixed-seed generated set, judged on held-out scenes against the
// baseline the method claims to beat and against its own untrained start. These train for real (tens of seconds
// each on 2 cores); ctest labels them `learning` (ctest -LE learning skips them).
//
// Checked by mutation when they were written: stage 1 with its mask term negated or dropped fails
// Stage1LearnsAHumanConfidenceBetterThanMaskFusion; stage 2 with its intra- and cross-view contrastive terms negated,
// or all four contrastive terms dropped, fails Stage2EmbeddingsSeparateThePersons (dropping only the intra- and
// cross-view terms does not: the 3D-space and semantic terms alone separate the embeddings here); stage 3 with every
// loss term negated, or its body-pose term dropped (PA 71 mm), fails
// Stage3LearnsBodiesBetterThanItsStartAndTheMeanPose.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <sstream>

#include "autodiff/checkpoint.h"
#include "scene/synth.h"
#include "smpl/model_io.h"
#include "smpl/test_body.h"
#include "train/stage1.h"
#include "train/stage2.h"
#include "train/stage2_model.h"
#include "train/stage3.h"
#include "util/atomic_file.h"

namespace mvhr::train {
namespace {

namespace fs = std::filesystem;

std::string tmp(const std::string& what) {
  return (fs::temp_directory_path() / ("mvhr_learning_" + what + "_" + std::to_string(::getpid()))).string();
}

// The training loss `key` of a run's log.jsonl, in step order (validation lines left out).
std::vector<double> logged(const std::string& run_dir, const std::string& key) {
  std::vector<double> v;
  std::istringstream log(read_file(run_dir + "/log.jsonl"));
  for (std::string line; std::getline(log, line);) {
    const nlohmann::json j = nlohmann::json::parse(line);
    if (j.contains(key) && !j.contains("val")) v.push_back(j[key].get<double>());
  }
  return v;
}

// Mean of the first and of the last `n` values.
std::pair<double, double> first_last(const std::vector<double>& v, std::size_t n) {
  double a = 0, b = 0;
  for (std::size_t k = 0; k < n; ++k) a += v[k], b += v[v.size() - 1 - k];
  return {a / double(n), b / double(n)};
}

void generate(const scene::SynthOptions& so, const std::string& dir) {
  fs::remove_all(dir);
  const smpl::SmplModelData body = smpl::make_test_body();
  smpl::write_smpl_model(dir + "/test_body.npz", body, false);
  scene::generate_dataset(so, body, dir, "test", "h");
}

// The human-confidence set: 24 scenes at 96×96 seen from 2.6–3.4 m (people fill enough pixels to be learned at this
// size), the hard backbone noise (3° camera errors: where fusing 2D masks goes wrong), and geometry features with
// a clear class signal. 12 / 6 / 6 scenes.
scene::SynthOptions confidence_set() {
  scene::SynthOptions so;
  so.scenes = 24;
  so.seed = 4;
  so.max_persons = 3;
  so.width = so.height = 96;
  so.stride = 4;
  so.area_radius = 0.6;
  so.camera_distance_min = 2.6;
  so.camera_distance_max = 3.4;
  so.geo_channels = 16;
  so.pose_channels = so.app_channels = 0;
  so.semantic_strength = 0.6;
  so.noise.preset = scene::NoisePreset::kHard;
  so.split = {0.5, 0.25, 0.25};
  so.threads = 2;
  return so;
}

Stage1Options stage1_options(const std::string& data, const std::string& out, int steps) {
  Stage1Options o;
  o.name = "s1";
  o.data.dir = data;
  o.model.head.hidden = {32};
  o.train.steps = steps;
  o.train.lr = 1e-2;
  o.train.threads = 2;
  o.train.checkpoint_every = 0;
  o.train.log_every = 10;
  o.train.out_dir = out;
  o.val_every = 0;
  o.previews = 0;
  return o;
}

TEST(Learning, Stage1LearnsAHumanConfidenceBetterThanMaskFusion) {
  const std::string data = tmp("s1_data"), out = tmp("s1_runs");
  generate(confidence_set(), data);
  fs::remove_all(out);
  const Stage1Options o = stage1_options(data, out, 400);
  const Stage1Result r = run_stage1(o, to_yaml(o), false);
  std::printf("stage 1: learned PR-AUC %.3f, mask fusion %.3f\n", r.learned.PR_AUC, r.mask_fusion.PR_AUC);
  EXPECT_GT(r.learned.positives, 50);
  // Measured when written: learned 0.68–0.70 against mask fusion 0.61–0.63 over two sets and two training seeds.
  EXPECT_GT(r.learned.PR_AUC, r.mask_fusion.PR_AUC + 0.02)
      << "learned " << r.learned.PR_AUC << ", mask fusion " << r.mask_fusion.PR_AUC;
  const std::vector<double> mask = logged(out + "/s1", "mask");
  ASSERT_GE(mask.size(), 30u);
  const auto [first, last] = first_last(mask, 5);
  EXPECT_LT(last, 0.8 * first) << "the mask term: first 5 logged " << first << ", last 5 " << last;
  fs::remove_all(data);
  fs::remove_all(out);
}

Stage2Options stage2_options(const std::string& data, const std::string& out, const std::string& name, int steps,
                             double lr) {
  Stage2Options o;
  o.name = name;
  o.init_from = out + "/s1/checkpoint.ckpt";
  o.data.dir = data;
  o.model.embed.hidden = {16};
  o.model.projection.hidden = {16};
  o.model.cross_modal.hidden = {16};
  o.loss.pixels_per_view = 64;
  o.loss.ramp_steps = 20;
  o.train.steps = steps;
  o.train.lr = lr;
  o.train.threads = 2;
  o.train.checkpoint_every = 0;
  o.train.log_every = 10;
  o.train.out_dir = out;
  return o;
}

// The ROC AUC of the embeddings' cosine similarity for telling two tokens of one person from tokens of two persons
// (pairs within a scene; tokens labelled by their 3D instance label) over a split: 0.5 is chance, 1 separates them.
double embedding_auc(const std::string& checkpoint, const DataOptions& data, const std::string& split) {
  const ad::Checkpoint c = ad::Checkpoint::load(checkpoint);
  const ModelSpec spec = read_model_spec(c, checkpoint);
  const std::vector<Stage2Scene> scenes = load_stage2_scenes(spec, data, split, 0, nullptr);
  Stage2Model m(spec, scenes.at(0).s1.f.cols(), scenes.at(0).samples.g.cols(), 0);
  ad::load_parameters_strict(c, m.store);
  std::vector<std::pair<double, bool>> pairs;  // (similarity, same person)
  ad::Tapef tape;
  for (const Stage2Scene& sc : scenes) {
    tape.reset();
    auto guard = tape.no_grad();
    const Stage2Forward F = stage2_forward(tape, m, sc);
    const ad::TensorRef<float> e = F.e.value();
    const ad::Index D = e.shape()[1];
    std::vector<ad::Index> tokens;
    for (std::size_t t = 0; t < sc.labels3d.size(); ++t)
      if (sc.labels3d[t] > 0) tokens.push_back(ad::Index(t));
    for (std::size_t a = 0; a < tokens.size(); ++a)
      for (std::size_t b = a + 1; b < tokens.size(); ++b) {
        double dot = 0;
        for (ad::Index d = 0; d < D; ++d) dot += double(e[tokens[a] * D + d]) * double(e[tokens[b] * D + d]);
        pairs.emplace_back(dot, sc.labels3d[std::size_t(tokens[a])] == sc.labels3d[std::size_t(tokens[b])]);
      }
  }
  // AUC by ranks (ties counted half): the chance that a same-person pair is more similar than a two-person pair.
  std::sort(pairs.begin(), pairs.end());
  double pos = 0, neg = 0, rank_sum = 0;
  for (std::size_t k = 0; k < pairs.size();) {
    std::size_t j = k;
    while (j < pairs.size() && pairs[j].first == pairs[k].first) ++j;
    const double mid = 0.5 * double(k + 1 + j);  // mean 1-based rank of the tie group
    for (std::size_t q = k; q < j; ++q)
      if (pairs[q].second) rank_sum += mid, ++pos;
    k = j;
  }
  neg = double(pairs.size()) - pos;
  return (rank_sum - pos * (pos + 1) / 2) / (pos * neg);
}

TEST(Learning, Stage2EmbeddingsSeparateThePersons) {
  const std::string data = tmp("s2_data"), out = tmp("s2_runs");
  scene::SynthOptions so = confidence_set();  // with 2–3 persons per scene on a wider floor, and appearance maps
  so.scenes = 32;
  so.min_persons = 2;
  so.area_radius = 1.0;
  so.camera_distance_min = 3.0;
  so.camera_distance_max = 3.8;
  so.pose_channels = so.app_channels = 8;
  generate(so, data);
  fs::remove_all(out);
  const Stage1Options o1 = stage1_options(data, out, 400);
  run_stage1(o1, to_yaml(o1), false);
  const Stage2Options trained = stage2_options(data, out, "s2", 300, 2e-3),
                      start = stage2_options(data, out, "s2_start", 1, 1e-12);
  const Stage2Result r = run_stage2(trained, to_yaml(trained), false);
  run_stage2(start, to_yaml(start), false);
  const double auc = embedding_auc(out + "/s2/checkpoint.ckpt", trained.data, "test"),
               auc0 = embedding_auc(out + "/s2_start/checkpoint.ckpt", trained.data, "test");
  std::printf("stage 2: embedding AUC trained %.3f, untrained %.3f; AIDR ours %.1f, w/o SCL %.1f\n", auc, auc0,
              r.ours.AIDR.value_or(-1), r.no_scl.AIDR.value_or(-1));
  EXPECT_GT(auc, auc0 + 0.05) << "trained " << auc << ", untrained " << auc0;
  ASSERT_TRUE(r.ours.id_coverage && r.no_scl.AIDR && r.ours.AIDR);
  EXPECT_GE(*r.ours.id_coverage, 0.25);  // the floor: 0.35–0.5 over four sets at this size
  std::vector<double> contrastive = logged(out + "/s2", "iv");
  const std::vector<double> cv = logged(out + "/s2", "cv");
  ASSERT_EQ(contrastive.size(), cv.size());
  ASSERT_GE(contrastive.size(), 25u);
  for (std::size_t k = 0; k < cv.size(); ++k) contrastive[k] += cv[k];
  // After the ramp (the first two logged steps have the contrastive weights below 1).
  const std::vector<double> ramped(contrastive.begin() + 2, contrastive.end());
  const auto [first, last] = first_last(ramped, 5);
  EXPECT_LT(last, 0.9 * first) << "intra- + cross-view contrastive: first 5 logged " << first << ", last 5 " << last;
  fs::remove_all(data);
  fs::remove_all(out);
}

// The body set: 150 scenes at 64×64 (112 / 8 / 30) with the ROMP-like pose maps, orientation and centre maps: enough
// training persons for the regressor to generalise. Stages 1 and 2 are trained for a few steps only: stage 3's
// training pools over the 3D labels and so does the oracle it is judged by, so their quality does not decide it.
TEST(Learning, Stage3LearnsBodiesBetterThanItsStartAndTheMeanPose) {
  const std::string data = tmp("s3_data"), out = tmp("s3_runs");
  scene::SynthOptions so;
  so.scenes = 150;
  so.seed = 6;
  so.max_persons = 3;
  so.width = so.height = 64;
  so.stride = 4;
  so.area_radius = 0.6;
  so.camera_distance_min = 2.6;
  so.camera_distance_max = 3.4;
  so.geo_channels = 8;
  so.pose_channels = 32;
  so.pose_maps = "romp";
  so.orient_maps = so.centre_maps = true;
  so.app_channels = 4;
  so.semantic_strength = 0.6;
  so.split = {0.75, 0.05, 0.2};
  so.threads = 2;
  generate(so, data);
  fs::remove_all(out);
  const Stage1Options o1 = stage1_options(data, out, 6);
  run_stage1(o1, to_yaml(o1), false);
  const Stage2Options o2 = stage2_options(data, out, "s2", 6, 2e-3);
  run_stage2(o2, to_yaml(o2), false);
  auto stage3 = [&](const std::string& name, int steps, double lr) {
    Stage3Options o;
    o.name = name;
    o.init_from = out + "/s2/checkpoint.ckpt";
    o.data.dir = data;
    o.model.pooling.hidden = {32};
    o.model.pooling.token_dim = 32;
    o.model.pooling.s_min = 0.1;
    o.model.pooling.sampled_maps = true;
    o.model.pooling.moments = true;
    o.model.smpl_head.hidden = {64};
    o.model.smpl_head.root = smpl::RootSource::kMaps;
    o.model.smpl_head.pelvis = smpl::PelvisSource::kMaps;
    o.loss.lambda_pose = 3;
    o.loss.lambda_j3d_local = 1;
    o.loss.lambda_seg = 0;
    o.test_time.person_fit.enabled = false;
    o.test_time.refine.enabled = false;
    o.train.steps = steps;
    o.train.lr = lr;
    o.train.batch_size = 4;
    o.train.threads = 2;
    o.train.checkpoint_every = 0;
    o.train.log_every = 20;
    o.train.out_dir = out;
    run_stage3(o, to_yaml(o), false);
    return nlohmann::json::parse(read_file(out + "/" + name + "/baselines/gt_labels/metrics.json"));
  };
  const nlohmann::json trained = stage3("s3", 800, 5e-3), start = stage3("s3_start", 1, 1e-12);
  // A run that diverged has no number here (NaN is written as null): it must fail the comparisons, not throw.
  const auto pa_of = [](const nlohmann::json& m) {
    const nlohmann::json& v = m["mean"]["PA-MPJPE"];
    return v.is_number() ? v.get<double>() : std::numeric_limits<double>::quiet_NaN();
  };
  const double pa = pa_of(trained), pa0 = pa_of(start),
               mean_pose = pa_of(nlohmann::json::parse(read_file(out + "/s3/baselines/mean_pose/metrics.json")));
  std::printf("stage 3: PA-MPJPE trained %.1f mm, untrained %.1f, mean pose %.1f\n", 1000 * pa, 1000 * pa0,
              1000 * mean_pose);
  // Measured when written: trained 60 mm, untrained 176, the mean pose 91.
  EXPECT_LT(pa, 0.75 * mean_pose) << "trained " << pa << ", the constant mean pose " << mean_pose;
  EXPECT_LT(pa, 0.5 * pa0) << "trained " << pa << ", untrained " << pa0;
  const std::vector<double> loss = logged(out + "/s3", "loss");
  ASSERT_GE(loss.size(), 30u);
  const auto [first, last] = first_last(loss, 5);
  EXPECT_LT(last, 0.5 * first) << "first 5 logged " << first << ", last 5 " << last;
  fs::remove_all(data);
  fs::remove_all(out);
}

}  // namespace
}  // namespace mvhr::train
