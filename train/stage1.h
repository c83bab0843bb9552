// Stage 1: the unified 3D feature space. Tokens fused from the backbone outputs are decoded by the GaussianHead into
// Gaussians that are splatted into every view; L = L_rgb + λ_mask BCE(rendered mask, person masks) + L_reg.
// After training: human awareness of the tokens on held-out scenes (learned h vs 2D mask fusion), renders, tokens.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "autodiff/tape.h"
#include "fusion/aggregate.h"
#include "fusion/gaussian_head.h"
#include "train/config.h"
#include "train/human_eval.h"
#include "train/model_spec.h"
#include "train/options.h"
#include "train/scene_data.h"
#include "train/trainer.h"
#include "util/enum_names.h"

namespace mvhr::train {

// How the human mask is rendered: the extra channel h with the colour pass's weights αT (default: occluders in
// front hide people, as in the 2D masks), or the paper's literal variant, opacity α·h rasterised on its own.
enum class MaskMode { kComposited, kLiteral, kCount };
constexpr std::array<EnumName<MaskMode>, 2> enum_table(MaskMode) {
  return {{{MaskMode::kComposited, "composited"}, {MaskMode::kLiteral, "literal"}}};
}

struct Stage1LossOptions {
  double lambda_mask = 1.0;    // BCE of the rendered mask
  double lambda_alpha = 0.01;  // mean α²
  double lambda_scale = 0.01;  // mean ‖log(s/σ)‖₁
  double lambda_smooth = 0.1;  // mean (h_i − h_j)² over neighbour pairs
  MaskMode mask = MaskMode::kComposited;
  std::vector<double> background = {0, 0, 0};
  template <class V>
  void visit(V& v) {
    v("lambda_mask", lambda_mask, "weight of the mask BCE", NonNegative{});
    v("lambda_alpha", lambda_alpha, "weight of mean α²", NonNegative{});
    v("lambda_scale", lambda_scale, "weight of mean |log(s/σ)|₁", NonNegative{});
    v("lambda_smooth", lambda_smooth, "weight of the human-confidence smoothness over neighbour pairs", NonNegative{});
    v("mask", mask, "composited (h with the colour weights) | literal (opacity α·h on its own)");
    v("background", background, "background colour of the renders", InRange{0, 1});
  }
  std::string validate() const { return background.size() == 3 ? "" : "background must have 3 values (r, g, b)"; }
};

struct Stage1Options {
  int stage = 1;
  std::string name = "stage1";
  DataOptions data;
  LoopScenesOptions prepared;
  ModelSpec model;  // part 1: fusion, head
  Stage1LossOptions loss;
  TrainOptions train;
  HumanEvalOptions eval;
  int val_every = 250;              // validation on the val split every this many steps (0: only at the end)
  std::string eval_split = "test";  // where the final human-awareness evaluation runs
  int previews = 1;                 // eval scenes whose renders and tokens are written
  double clip_grad_norm = 1.0;      // 0 = off
  template <class V>
  void visit(V& v) {
    v("stage", stage, "which training stage this config runs (mvhr train dispatches on it)", InRange{1, 1});
    v("name", name, "run name (folder under train.out_dir)",
      Satisfies{[](const std::string& s) { return !s.empty() && s.find('/') == std::string::npos; },
                "is a non-empty name without '/'"});
    v.section("data", data, "the dataset");
    v.section("prepared", prepared, "the training scenes: prepared once on disk and streamed, or held in memory");
    model.visit_part(1, v);
    v.section("loss", loss, "stage-1 loss weights");
    v.section("train", train, "optimisation");
    v.section("eval", eval, "human-awareness evaluation");
    v("val_every", val_every, "steps between validations on the val split, 0 = only at the end", NonNegative{});
    v("eval_split", eval_split, "split of the final evaluation", OneOf{"train", "val", "test"});
    v("previews", previews, "evaluation scenes with renders and a token .ply written", NonNegative{});
    v("clip_grad_norm", clip_grad_norm, "global gradient-norm clip, 0 = off", NonNegative{});
  }
};

// A scene ready for stage 1: the sample and its token tensors; labels when it is an evaluation scene.
struct Stage1Scene {
  SceneSample sample;
  ad::Tensorf f, p;                  // [T, F] token features, [T, 3] positions
  std::vector<std::uint8_t> labels;  // ground-truth human labels of the tokens (val / eval scenes)
};
Stage1Scene make_stage1_scene(SceneSample sample);

// One scene's stage-1 loss on a fresh tape: forward, and backward into the head's parameters when `backward`.
// Returns the terms: loss, rgb, mask, alpha, scale, smooth. The trainer and `mvhr bench stage1` share it.
std::map<std::string, double> stage1_step(ad::Tapef& tape, const fusion::GaussianHead<float>& head,
                                          const Stage1Scene& scene, const Stage1Options& options, bool backward);

struct Stage1Result : RunOutcome {
  eval::TokenMetrics learned, mask_fusion;
  double mean_tokens = 0;  // per training scene
};

// Trains (or continues, with resume) and evaluates. Writes <train.out_dir>/<name>/: config.yaml, provenance.json,
// log.jsonl, checkpoint.ckpt, human_confidence.json + .md, report.md, renders/*.png, tokens_<scene>.ply.
// stop_after >= 0 stops once that many steps are done, as Ctrl-C does (tests of --resume).
Stage1Result run_stage1(const Stage1Options& options, const std::string& resolved_yaml, bool resume,
                        std::int64_t stop_after = -1);

}  // namespace mvhr::train
