// Stage 2: human semantics sampling, cross-modal fusion and spatial contrastive learning of instance embeddings;
// then instances by clustering, per-view instance maps by splatting, and association (AIDP) against baselines.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "contrastive/cluster.h"
#include "fusion/cross_modal.h"
#include "train/model_spec.h"
#include "train/stage1.h"
#include "train/trainer.h"

namespace mvhr::train {

// How the per-view instance maps are made from the splatted one-hot of the token labels (inference and evaluation
// only: not a model key).
struct InstanceMapOptions {
  // rendered: a person where the rendered human mask exceeds `threshold`, the label its arg-max | masks: each
  // region of the view's 2D instance mask (views/<v>/instances.png, as a per-image segmenter gives it; only the
  // regions within one view are used, never their ids across views) takes the cluster whose rendered weight
  // overlaps it best (soft IoU), one region per cluster and view, when that overlap is at least `min_iou`.
  std::string source = "masks";
  double threshold = 0.5;        // rendered: a person where the rendered human mask exceeds this
  double min_iou = 0.0;          // masks: least soft IoU of a cluster's rendered weight with a region (and > 0)
  double depth_tolerance = 0.1;  // masks: the overlap × exp(−½ (Δz / (tol·z))²), region vs cluster depth; 0 = off
  double render_scale = 0.25;    // the labels' weights rendered at this fraction of the image size, then upsampled
  template <class V>
  void visit(V& v) {
    v("source", source,
      "rendered: the person pixels are where the rendered human mask passes the threshold | masks: the regions of "
      "each view's 2D instance mask (views/<v>/instances.png, within the view only) take the cluster rendered over "
      "them",
      OneOf{"rendered", "masks"});
    v("threshold", threshold, "rendered: a pixel is a person where the rendered human mask exceeds this",
      InRange{0, 1});
    v("min_iou", min_iou,
      "masks: least soft IoU of a cluster's rendered weight with a region to label it (it must also be > 0)",
      InRange{0, 1});
    v("depth_tolerance", depth_tolerance,
      "masks: relative depth tolerance between a region (median backbone depth over it) and a cluster (median camera "
      "depth of its tokens); the overlap is multiplied by exp(-(dz / (tol z))^2 / 2); 0 = off",
      NonNegative{});
    v("render_scale", render_scale,
      "the clusters' weights are rendered at this fraction of each image's width and height and upsampled "
      "(bilinear) to it: the rendering's cost falls with its square. masks takes its pixel boundaries from the 2D "
      "masks, only the overlaps from the render (on the val split 0.25 scores as 1); rendered takes its boundaries "
      "from the upsampled render (there 0.25 cost about 1 mm of CA and 1.4 points of id coverage against 1)",
      InRange{0.0625, 1});
  }
};

// How instances are made from a stage-2 model's embeddings (stage 2's evaluation, stage 3, inference).
struct InstanceOptions {
  contrastive::ClusterOptions cluster;
  InstanceMapOptions instance_maps;
};

struct Stage2LossOptions {
  double lambda_mask = 1.0;  // L_rgb is kept with weight 1
  double lambda_iv = 1.0, lambda_cv = 1.0, lambda_3d = 1.0, lambda_sem = 0.5;
  double temperature = 0.1;
  int pixels_per_view = 256;  // instance pixels sampled per view and step for the rendered-embedding terms
  int ramp_steps = 100;       // the contrastive weights ramp linearly from 0 over this many steps
  template <class V>
  void visit(V& v) {
    v("lambda_mask", lambda_mask, "weight of the mask BCE (L_rgb keeps weight 1)", NonNegative{});
    v("lambda_iv", lambda_iv, "intra-view contrastive weight", NonNegative{});
    v("lambda_cv", lambda_cv, "cross-view contrastive weight", NonNegative{});
    v("lambda_3d", lambda_3d, "3D-space contrastive weight", NonNegative{});
    v("lambda_sem", lambda_sem, "semantic contrastive weight", NonNegative{});
    v("temperature", temperature, "τ of the prototype contrastive loss", Positive{});
    v("pixels_per_view", pixels_per_view, "instance pixels sampled per view and step", InRange{1, 1 << 20});
    v("ramp_steps", ramp_steps, "steps over which the contrastive weights ramp up", NonNegative{});
  }
};

struct Stage2Options {
  int stage = 2;
  std::string name = "stage2";
  std::string init_from;  // the stage-1 checkpoint (parameters only)
  DataOptions data;
  LoopScenesOptions prepared;
  ModelSpec model;  // part 2 (sampling, enhance, cross_modal, embed, projection) from the config; part 1 from
                    // init_from when the stage runs
  Stage2LossOptions loss;
  contrastive::ClusterOptions cluster;
  InstanceMapOptions instance_maps;
  TrainOptions train;
  HumanEvalOptions eval;
  int val_every = 0;
  std::string eval_split = "test";
  double clip_grad_norm = 1.0;
  InstanceOptions instances() const { return {cluster, instance_maps}; }
  // The sections of stages 1 are frozen in init_from's model spec.
  static void check_tree(const ConfigTree& tree) { check_frozen_keys(tree, 2); }
  template <class V>
  void visit(V& v) {
    v("stage", stage, "which training stage this config runs", InRange{2, 2});
    v("name", name, "run name (folder under train.out_dir)",
      Satisfies{[](const std::string& s) { return !s.empty() && s.find('/') == std::string::npos; },
                "is a non-empty name without '/'"});
    v("init_from", init_from, "stage-1 checkpoint to start from (parameters only)",
      Satisfies{[](const std::string& s) { return !s.empty(); }, "is not empty"});
    v.section("data", data, "the dataset");
    v.section("prepared", prepared, "the training scenes: prepared once on disk and streamed, or held in memory");
    model.visit_part(2, v);
    v.section("loss", loss, "stage-2 loss weights");
    v.section("cluster", cluster, "instances from embeddings");
    v.section("instance_maps", instance_maps, "per-view instance maps from the clusters");
    v.section("train", train, "optimisation");
    v.section("eval", eval, "3D labels (distance) for purity");
    v("val_every", val_every, "steps between validations, 0 = only at the end", NonNegative{});
    v("eval_split", eval_split, "split of the association evaluation", OneOf{"train", "val", "test"});
    v("clip_grad_norm", clip_grad_norm, "global gradient-norm clip, 0 = off", NonNegative{});
  }
};

struct AssociationResult {
  std::optional<double> AIDP, AIDR, AIDP_strict, id_coverage;  // eval::AssociationMetrics
  double purity = 0;
};

struct Stage2Result : RunOutcome {
  AssociationResult ours, pose_reid, no_scl, oracle;  // oracle: the 3D labels in place of the clusters (a bound)
};

// Trains from init_from and evaluates association on eval_split: writes association.json / association.md,
// predictions/<scene>/views/<v>/instances.png and the usual run files.
Stage2Result run_stage2(const Stage2Options& options, const std::string& resolved_yaml, bool resume,
                        std::int64_t stop_after = -1);

}  // namespace mvhr::train
