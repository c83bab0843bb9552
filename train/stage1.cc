#include "train/stage1.h"

#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <opencv2/core.hpp>

#include "autodiff/ops.h"
#include "scene/exr.h"
#include "scene/picture.h"
#include "smpl/model_io.h"
#include "splat/ply.h"
#include "splat/rasterize.h"
#include "train/loop_scenes.h"
#include "train/run_dir.h"
#include "train/run_record.h"
#include "train/trainer.h"
#include "util/atomic_file.h"
#include "util/base64.h"
#include "util/log.h"
#include "util/mpi.h"
#include "util/text.h"

namespace mvhr::train {

namespace {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

using CachedScene = Stage1Scene;

constexpr std::size_t kEvalChunk = 16;  // evaluation scenes in memory at once

CachedScene make_scene(const Stage1Options& o, const std::string& dir, bool with_labels,
                       const smpl::BodyModel<double>* model) {
  CachedScene c = make_stage1_scene(load_scene_sample(dir, o.data, o.model.fusion));
  if (with_labels)
    c.labels = token_human_labels(c.sample, scene::read_scene_ground_truth(c.sample.dir), *model, o.eval.distance);
  return c;
}

std::vector<CachedScene> load_names(const Stage1Options& o, const std::vector<std::string>& names, bool with_labels,
                                    const smpl::BodyModel<double>* model) {
  return load_scenes_parallel<CachedScene>(
      o.data.dir, names, [&](const std::string& dir) { return make_scene(o, dir, with_labels, model); });
}

struct Losses {
  Varf total, rgb, mask, alpha, scale, smooth;
};

// The stage-1 loss of one scene (optionally with the renders kept for pictures).
Losses stage1_loss(ad::Tapef& tape, const fusion::GaussianHead<float>& head, const CachedScene& s,
                   const Stage1Options& o, std::vector<Varf>* renders = nullptr) {
  const Varf f = tape.constant(s.f), p = tape.constant(s.p);
  const fusion::GaussianParams<float> g = head.forward(tape, f, p);
  splat::RasterizeOptions ro;
  ro.background = {o.loss.background[0], o.loss.background[1], o.loss.background[2]};
  Losses L;
  const float inv_views = 1.f / float(s.sample.views.size());
  Varf opac_literal;
  if (o.loss.mask == MaskMode::kLiteral) {  // logit(α·h), clamped away from 0 and 1
    const Varf ah = ad::clamp(g.alpha * g.human, 1e-6f, 1.f - 1e-6f);
    opac_literal = ad::log(ah) - ad::log(1.f - ah);
  }
  for (const ViewData& v : s.sample.views) {
    const Index HW = Index(v.camera.width) * v.camera.height;
    const Varf out = splat::rasterize<float>({g.means, g.log_scales, g.quats, g.opacity_logits, g.sh, g.human},
                                             v.camera, Varf(), ro);
    const Varf flat = ad::reshape(out, ad::Shape{HW, 6});
    const Varf rgb = ad::slice(flat, 1, 0, 3);
    Varf mask = ad::slice(flat, 1, 3, 4);
    if (o.loss.mask == MaskMode::kLiteral) {
      const Varf lit =
          splat::rasterize<float>({g.means, g.log_scales, g.quats, opac_literal, g.sh, Varf()}, v.camera, Varf(), ro);
      mask = ad::slice(ad::reshape(lit, ad::Shape{HW, 5}), 1, 4, 5);
    }
    // L1 over the pixels the tokens can explain (lifted feature pixels), as a mean over those pixels.
    const float rgb_norm = v.valid_fraction > 0 ? float(1.0 / (3.0 * double(HW) * v.valid_fraction)) : 0.f;
    const Varf l_rgb = ad::sum(ad::abs(rgb - tape.constant(v.image)) * tape.constant(v.valid)) * (rgb_norm * inv_views);
    const Varf l_mask = ad::bce(mask, tape.constant(v.mask)) * inv_views;
    L.rgb = L.rgb.valid() ? L.rgb + l_rgb : l_rgb;
    L.mask = L.mask.valid() ? L.mask + l_mask : l_mask;
    if (renders) {
      renders->push_back(rgb);
      renders->push_back(mask);
    }
  }
  L.alpha = ad::mean(ad::square(g.alpha));
  L.scale = ad::mean(ad::abs(g.log_rel_scales)) * 3.f;  // mean over tokens of the L1 norm over 3 axes
  if (!s.sample.pair_i.empty()) {
    const Varf hi = ad::gather_rows(g.human, s.sample.pair_i), hj = ad::gather_rows(g.human, s.sample.pair_j);
    L.smooth = ad::mean(ad::square(hi - hj));
  } else {
    L.smooth = ad::mean(g.human) * 0.f;
  }
  L.total = L.rgb + L.mask * float(o.loss.lambda_mask) + L.alpha * float(o.loss.lambda_alpha) +
            L.scale * float(o.loss.lambda_scale) + L.smooth * float(o.loss.lambda_smooth);
  return L;
}

std::map<std::string, double> values(const Losses& L) {
  return {{"loss", L.total.item()},  {"rgb", L.rgb.item()},     {"mask", L.mask.item()},
          {"alpha", L.alpha.item()}, {"scale", L.scale.item()}, {"smooth", L.smooth.item()}};
}

std::vector<double> human_scores(ad::Tapef& tape, const fusion::GaussianHead<float>& head, const CachedScene& s) {
  tape.reset();
  auto guard = tape.no_grad();
  const fusion::GaussianParams<float> g = head.forward(tape, tape.constant(s.f), tape.constant(s.p));
  std::vector<double> h(std::size_t(s.f.rows()));
  for (std::size_t t = 0; t < h.size(); ++t) h[t] = g.human.value()[Index(t)];
  return h;
}

nlohmann::json metrics_json(const eval::TokenMetrics& m) {
  return {{"precision", m.precision}, {"recall", m.recall},       {"F1", m.F1},
          {"PR-AUC", m.PR_AUC},       {"positives", m.positives}, {"tokens", m.total}};
}

Tensorf copy_of(const ad::TensorRef<float>& r) {
  const std::span<float> s = r.span();
  return Tensorf(r.shape(), std::span<const float>(s.data(), s.size()));
}

cv::Mat to_bgr8(const float* rgb, int W, int H, int channels) {
  cv::Mat m(H, W, CV_8UC3);
  for (int i = 0; i < H; ++i)
    for (int j = 0; j < W; ++j) {
      const float* px = rgb + (std::size_t(i) * W + j) * channels;
      cv::Vec3b& o = m.at<cv::Vec3b>(i, j);
      for (int c = 0; c < 3; ++c) {
        const float v = channels == 1 ? px[0] : px[2 - c];  // RGB → BGR
        o[c] = cv::saturate_cast<std::uint8_t>(std::lround(255.0 * std::clamp(double(v), 0.0, 1.0)));
      }
    }
  return m;
}

// renders/<scene>_<view>.png: input RGB | rendered RGB | input mask | rendered mask, captioned; and the tokens as a
// .ply.
std::vector<std::string> write_previews(ad::Tapef& tape, const fusion::GaussianHead<float>& head, const CachedScene& s,
                                        const Stage1Options& o, const std::string& run_dir) {
  std::vector<std::string> files;
  tape.reset();
  auto guard = tape.no_grad();
  std::vector<Varf> renders;
  stage1_loss(tape, head, s, o, &renders);
  std::filesystem::create_directories(run_dir + "/renders");
  for (std::size_t v = 0; v < s.sample.views.size(); ++v) {
    const ViewData& vd = s.sample.views[v];
    const int W = vd.camera.width, H = vd.camera.height;
    // Each panel at least 256 px on its long side (nearest neighbour: the rendered pixels stay visible), captioned.
    const auto panel = [](const cv::Mat& m, const char* caption) {
      return scene::with_caption(scene::upscaled(m, 256), caption);
    };
    cv::Mat row;
    cv::hconcat(std::vector<cv::Mat>{panel(to_bgr8(vd.image.data(), W, H, 3), "input image"),
                                     panel(to_bgr8(renders[2 * v].value().data(), W, H, 3), "rendered colour"),
                                     panel(to_bgr8(vd.mask.data(), W, H, 1), "input person mask"),
                                     panel(to_bgr8(renders[2 * v + 1].value().data(), W, H, 1), "rendered human mask")},
                row);
    const std::string name = "renders/" + s.sample.name + "_" + vd.camera.name + ".png";
    scene::write_png(run_dir + "/" + name, row);
    files.push_back(name);
  }
  // Tokens as 3DGS Gaussians with the human confidence as an extra property.
  tape.reset();
  const fusion::GaussianParams<float> g = head.forward(tape, tape.constant(s.f), tape.constant(s.p));
  splat::GaussianCloud cloud;
  cloud.sh_degree = o.model.head.sh_degree;
  cloud.means = copy_of(g.means.value());
  cloud.log_scales = copy_of(g.log_scales.value());
  cloud.quats = copy_of(g.quats.value());
  const Index T = s.f.rows();
  cloud.opacity_logits = Tensorf(ad::Shape{T});
  for (Index t = 0; t < T; ++t) cloud.opacity_logits[t] = g.opacity_logits.value()[t];
  cloud.sh = copy_of(g.sh.value());
  cloud.extra_names = {"human_confidence"};
  cloud.extra = Tensorf(ad::Shape{T, 1});
  for (Index t = 0; t < T; ++t) cloud.extra[t] = g.human.value()[t];
  const std::string ply = "tokens_" + s.sample.name + ".ply";
  splat::write_gaussians_ply(run_dir + "/" + ply, cloud);
  files.push_back(ply);
  return files;
}

std::string fmt(double v) { return table_cell(v, 1, 3); }

}  // namespace

Stage1Scene make_stage1_scene(SceneSample s) {
  Stage1Scene c;
  const Index T = s.tokens.size(), F = s.tokens.f.cols();
  c.f = Tensorf(ad::Shape{T, F});
  c.p = Tensorf(ad::Shape{T, 3});
  for (Index t = 0; t < T; ++t) {
    for (Index k = 0; k < F; ++k) c.f[t * F + k] = s.tokens.f(t, k);
    for (int k = 0; k < 3; ++k) c.p[t * 3 + k] = s.tokens.p(t, k);
  }
  c.sample = std::move(s);
  return c;
}

std::map<std::string, double> stage1_step(ad::Tapef& tape, const fusion::GaussianHead<float>& head,
                                          const Stage1Scene& scene, const Stage1Options& o, bool backward) {
  tape.reset();
  const Losses L = stage1_loss(tape, head, scene, o);
  std::map<std::string, double> v = values(L);
  if (backward) tape.backward(L.total);
  return v;
}

Stage1Result run_stage1(const Stage1Options& o, const std::string& resolved_yaml, bool resume,
                        std::int64_t stop_after) {
  if (const std::string e = o.loss.validate(); !e.empty()) throw ConfigError("loss: " + e);
  prepare_stage(o.data, o.train.threads);  // bad data is reported before a run folder is made
  StageRun opened = open_stage_run("stage1", o.train, o.name, resolved_yaml, resume, {{"data", o.data.dir}});
  resume = opened.dir.resuming();  // a run without a checkpoint yet starts afresh
  RunDir& run = opened.dir;
  const std::string& hash = opened.hash;

  const smpl::BodyModel<double> body(smpl::load_smpl_model(o.data.body_model_path()));
  MVHR_LOG(INFO) << "stage1: loading " << o.data.dir;
  // Each rank loads the scenes of its shard; rank 0 alone validates.
  const std::vector<std::string> all_train = read_split(o.data.dir, "train", o.data.max_train_scenes);
  const ShardedNames mine = shard_names(all_train, current_sharding(int(all_train.size()), "stage1"));
  LoopScenes<CachedScene> train_scenes(
      "stage1", o.prepared, o.train.out_dir, o.prepared.cache ? loop_scenes_key(1, o.data, o.model, all_train) : "",
      o.data.dir, mine.names, [&](const std::string& dir) { return make_scene(o, dir, false, nullptr); },
      std::size_t(o.train.batch_size));
  std::vector<CachedScene> val_scenes;
  if (mpi::is_root()) {
    val_scenes = load_names(o, read_split(o.data.dir, "val", o.data.max_val_scenes), true, &body);
    for (CachedScene& c : val_scenes) keep_loop_fields(c);
  }
  double tokens_counts[2] = {0, double(train_scenes.size())};
  for (std::size_t i = 0; i < train_scenes.size(); ++i) tokens_counts[0] += double(train_scenes.summary(i).tokens);
  mpi::sum_in_rank_order(std::span<double>(tokens_counts));
  const double mean_tokens = tokens_counts[0] / tokens_counts[1];
  MVHR_LOG(INFO) << "stage1: " << all_train.size() << " training scenes"
                 << (mpi::size() > 1 ? " (" + std::to_string(train_scenes.size()) + " on rank 0)" : std::string())
                 << ", " << val_scenes.size() << " validation scenes, " << mean_tokens
                 << " tokens per scene on average";
  const Index F = Index(train_scenes.summary(0).token_features);
  for (std::size_t i = 0; i < train_scenes.size(); ++i)
    if (train_scenes.summary(i).token_features != F)
      throw std::runtime_error(o.data.dir + "/" + mine.names[i] + ": token features have " +
                               std::to_string(train_scenes.summary(i).token_features) +
                               " channels, the first training scene " + std::to_string(F) +
                               " (all scenes need the same geo.* channel count)");
  if (mpi::max(double(F)) != double(F))
    throw std::runtime_error("stage1: the training scenes of " + mpi::rank_label() + " have " + std::to_string(F) +
                             " token feature channels, another rank's more (all scenes need the same geo.* channel "
                             "count)");

  ad::ParameterStore<float> store;
  const fusion::GaussianHead<float> head(store, "gaussian_head", F, o.model.head, o.model.fusion.sigma,
                                         std::uint64_t(o.train.seed));
  TrainLoop loop("stage1", o.train, run, store, store.all(), hash, int(all_train.size()), resume, o.clip_grad_norm);
  loop.set_meta("model_spec", model_spec_json(stage_model_spec(o.model, 1, "")));
  ad::Tapef tape;
  auto step_fn = [&](int k, std::int64_t) {
    return stage1_step(tape, head, *train_scenes.for_step(loop, k, mine.local), o, true);
  };
  auto validate = [&](std::int64_t) {
    std::map<std::string, double> mean;
    std::vector<double> scores;
    std::vector<std::uint8_t> labels;
    for (const CachedScene& c : val_scenes) {
      tape.reset();
      auto guard = tape.no_grad();
      for (const auto& [k, v] : values(stage1_loss(tape, head, c, o))) mean[k] += v / double(val_scenes.size());
      const std::vector<double> h = human_scores(tape, head, c);
      scores.insert(scores.end(), h.begin(), h.end());
      labels.insert(labels.end(), c.labels.begin(), c.labels.end());
    }
    nlohmann::json j(mean);
    const eval::TokenMetrics m = eval::token_metrics(scores, labels, o.eval.tau);
    j["human_PR-AUC"] = m.PR_AUC;
    j["human_F1"] = m.F1;
    return j;
  };
  const LoopResult lr = loop.run(step_fn, validate, o.val_every, stop_after);
  MVHR_LOG(INFO) << "stage1: " << train_scenes.reads_report();
  Stage1Result res;
  res.take(run, lr);
  res.mean_tokens = mean_tokens;
  if (lr.interrupted) return res;

  // Human awareness on the held-out split: learned h vs 2D mask fusion, over all tokens of all scenes. Every rank
  // scores every N-th scene (scene k on rank k mod N) and writes its previews; rank 0 pools the scores in the
  // split's order and writes the stage's record while the others wait.
  train_scenes.clear();  // the loop's scenes (and the cache reader) released before the evaluation
  const std::vector<std::string> eval_names = read_eval_split(o.data, o.eval_split);
  const RankShare share = rank_share(eval_names);
  nlohmann::json evaluated = nlohmann::json::array();
  for_scenes_in_chunks<CachedScene>(
      o.data.dir, share.names, kEvalChunk, [&](const std::string& dir) { return make_scene(o, dir, true, &body); },
      [&](std::size_t i, const CachedScene& c) {
        // (the scores travel as their bytes: exact, and JSON has no NaN)
        const std::vector<double> h = human_scores(tape, head, c);
        const std::vector<double> f = mask_fusion_scores(c.sample, o.eval.depth_tolerance);
        nlohmann::json e = {{"k", share.index[i]},
                            {"learned", base64_of(std::span<const double>(h))},
                            {"fused", base64_of(std::span<const double>(f))},
                            {"labels", base64_of(std::span<const std::uint8_t>(c.labels))},
                            {"pictures", nlohmann::json::array()}};
        if (share.index[i] < std::size_t(std::max(0, o.previews)))
          e["pictures"] = write_previews(tape, head, c, o, run.path());
        evaluated.push_back(std::move(e));
      });
  const std::vector<nlohmann::json> per_scene = gather_by_scene(evaluated, eval_names.size());
  if (!mpi::is_root()) {
    mpi::barrier();
    return res;
  }
  // The validation split's figures (its scenes are rank 0's), after the gather so that no rank waits in it.
  run.log({{"step", lr.steps_done}, {"val", validate(lr.steps_done)}});
  std::vector<double> learned, fused;
  std::vector<std::uint8_t> labels;
  std::vector<std::string> pictures;
  auto append_doubles = [](std::vector<double>& all, const nlohmann::json& text) {
    const std::vector<std::uint8_t> b = base64_decode(text.get<std::string>());
    const std::size_t at = all.size();
    all.resize(at + b.size() / sizeof(double));
    std::memcpy(all.data() + at, b.data(), b.size() / sizeof(double) * sizeof(double));
  };
  for (const nlohmann::json& e : per_scene) {
    append_doubles(learned, e.at("learned"));
    append_doubles(fused, e.at("fused"));
    const std::vector<std::uint8_t> l = base64_decode(e.at("labels").get<std::string>());
    labels.insert(labels.end(), l.begin(), l.end());
    for (const nlohmann::json& x : e.at("pictures")) pictures.push_back(x.get<std::string>());
  }
  res.learned = eval::token_metrics(learned, labels, o.eval.tau);
  res.mask_fusion = eval::token_metrics(fused, labels, o.eval.tau);
  auto with_curve = [&](const eval::TokenMetrics& m, const std::vector<double>& scores) {
    nlohmann::json j = metrics_json(m);
    const eval::PrCurve c = eval::pr_curve(scores, labels);
    j["pr_curve"] = {{"recall", c.recall}, {"precision", c.precision}, {"threshold", c.threshold}};
    return j;
  };
  const nlohmann::json hc = {{"learned", with_curve(res.learned, learned)},
                             {"mask_fusion", with_curve(res.mask_fusion, fused)},
                             {"split", o.eval_split},
                             {"scenes", eval_names.size()},
                             {"distance_m", o.eval.distance},
                             {"tau", o.eval.tau}};
  write_file_atomic(run.file("human_confidence.json"), hc.dump(1) + "\n");
  const auto pct = [](double v) { return table_cell(v, 100, 1); };
  std::string table = "| method | precision (%) | recall (%) | F1 (%) | PR-AUC (%) |\n|---|---|---|---|---|\n";
  table += "| 3D human confidence h (learned) | " + pct(res.learned.precision) + " | " + pct(res.learned.recall) +
           " | " + pct(res.learned.F1) + " | " + pct(res.learned.PR_AUC) + " |\n";
  table += "| 2D mask fusion (visibility-aware average) | " + pct(res.mask_fusion.precision) + " | " +
           pct(res.mask_fusion.recall) + " | " + pct(res.mask_fusion.F1) + " | " + pct(res.mask_fusion.PR_AUC) + " |\n";
  write_file_atomic(run.file("human_confidence.md"), table);
  std::string report = "# " + o.name + ": stage 1 (unified 3D feature space)\n\n";
  report += "Data: `" + o.data.dir + "` (simulated backbone when synthetic). " + std::to_string(lr.steps_done) +
            " steps, " + table_cell(mean_tokens, 1, 0) + " tokens per training scene, final training loss " +
            fmt(lr.last_losses.count("loss") ? lr.last_losses.at("loss") : 0.0) + ".\n\n";
  report += "## 3D human confidence vs 2D mask fusion (" + o.eval_split + " split, " +
            std::to_string(eval_names.size()) + " scenes, " + std::to_string(res.learned.total) + " tokens, " +
            std::to_string(res.learned.positives) + " human within " + table_cell(o.eval.distance * 1000, 1, 0) +
            " mm of a ground-truth body)\n\n" + table + "\nP/R/F1 at τ = " + table_cell(o.eval.tau, 1, 2) +
            "; PR-AUC = average precision.\n\n## Renders\n\n"
            "Each picture: input image | rendered colour | input person mask | rendered mask.\n\n";
  for (const std::string& f : pictures)
    if (f.ends_with(".png"))
      report += "![" + f + "](" + f + ")\n";
    else
      report += "\nTokens as 3DGS Gaussians (opens in splat viewers; extra property `human_confidence`): `" + f + "`\n";
  write_file_atomic(run.file("report.md"), report);
  write_stage_record(run, 1, o.name,
                     {{result::kHumanConfidence, "human_confidence.json"},
                      {"human_confidence_md", "human_confidence.md"},
                      {"report_md", "report.md"}});
  mpi::barrier();
  return res;
}

}  // namespace mvhr::train
