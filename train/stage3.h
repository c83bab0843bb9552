// Stage 3: person-token pooling and SMPL regression — its options by role and its public entry points (training,
// inference). Starts from the stage-2 checkpoint, whose networks are frozen, so each scene's enhanced tokens, human
// confidences, 3D labels and clusters are computed once and cached. Training pools over the 3D labels (every
// prediction has its ground-truth person); evaluation pools over the clusters and writes predictions.json per scene,
// scored by eval (metrics.json, metrics.md) beside the triangulation baseline. The implementation is split by role:
// stage3_scene (prepare), person_evidence (the maps' evidence), stage3_model, stage3_loss, stage3_infer, stage3_eval.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "eval/evaluate.h"
#include "scene/bundle.h"
#include "smpl/person_fit.h"
#include "smpl/regression.h"
#include "train/stage2.h"
#include "train/trainer.h"

namespace mvhr::train {

// The stage-3 ablations of the paper (stage 2's "w/o reprojection" is its enhance: false, stage 1's literal mask its
// loss.mask).
enum class Stage3Ablation { kFull, kNoUnified, kNoScl, kCount };
constexpr std::array<EnumName<Stage3Ablation>, 3> enum_table(Stage3Ablation) {
  return {{{Stage3Ablation::kFull, "full"},
           {Stage3Ablation::kNoUnified, "no_unified"},
           {Stage3Ablation::kNoScl, "no_scl"}}};
}

// The frame the 3D targets are taken into: gt/frame.json's similarity where the bundle has one (else the camera
// alignment) | always the camera alignment, the Sim(3) CA-MPJPE scores in.
enum class TargetsFrame { kGtFrame, kCameraAlignment, kCount };
constexpr std::array<EnumName<TargetsFrame>, 2> enum_table(TargetsFrame) {
  return {{{TargetsFrame::kGtFrame, "gt_frame"}, {TargetsFrame::kCameraAlignment, "camera_alignment"}}};
}

// The triangulation baseline's 2D joints.
enum class BaselineKeypoints { kDetections, kSimulated, kCount };
constexpr std::array<EnumName<BaselineKeypoints>, 2> enum_table(BaselineKeypoints) {
  return {{{BaselineKeypoints::kDetections, "detections"}, {BaselineKeypoints::kSimulated, "simulated"}}};
}

struct Stage3LossOptions {
  double lambda_j2d = 1.0;        // projected joints vs 2D keypoints (visible), Huber on image-normalised coordinates
  double lambda_j3d = 1.0;        // joints vs ground truth in the estimated frame (mean distance, estimated units)
  double lambda_j3d_local = 0.0;  // root-relative joints posed with the ground-truth root orientation
  double lambda_root = 0.0;       // root orientation vs the ground truth in the estimated frame, (1 − cos θ) / 2
  double lambda_pose = 0.0;       // body joint rotations vs the ground-truth body_pose, (1 − cos θ) / 2 per joint
  double lambda_shape = 0.0;      // betas vs the ground-truth betas, mean squared difference
  double lambda_seg = 0.1;        // posed vertices splatted as isotropic Gaussians, BCE against the person's mask
  double j2d_delta = 0.01;        // Huber δ of L_j2d (fraction of the image size)
  double seg_radius = 0.02;       // radius of the vertex Gaussians (m)
  double lambda_rgb = 1.0;        // photometric term when camera corrections train
  double lambda_betas = 1e-3;
  TargetsFrame targets_frame = TargetsFrame::kGtFrame;
  template <class V>
  void visit(V& v) {
    v("lambda_j2d", lambda_j2d, "weight of the 2D keypoint term", NonNegative{});
    v("lambda_j3d", lambda_j3d, "weight of the 3D joint term", NonNegative{});
    v("lambda_j3d_local", lambda_j3d_local,
      "weight of the root-relative 3D joint term with the ground-truth root orientation (the body pose learns "
      "apart from the root's errors)",
      NonNegative{});
    v("lambda_root", lambda_root,
      "weight of the root orientation term, (1 - cos θ) / 2 against the ground-truth root in the estimated frame",
      NonNegative{});
    v("lambda_pose", lambda_pose,
      "weight of the body pose term, (1 - cos θ) / 2 per body joint against the ground-truth body_pose", NonNegative{});
    v("lambda_shape", lambda_shape, "weight of the shape term, mean squared difference to the ground-truth betas",
      NonNegative{});
    v("lambda_seg", lambda_seg, "weight of the silhouette term", NonNegative{});
    v("j2d_delta", j2d_delta, "Huber threshold of the 2D term (fraction of the image size)", Positive{});
    v("seg_radius", seg_radius, "radius of the splatted vertex Gaussians (m)", Positive{});
    v("lambda_rgb", lambda_rgb, "photometric weight when camera corrections train", NonNegative{});
    v("lambda_betas", lambda_betas, "weight of mean β²", NonNegative{});
    v("targets_frame", targets_frame,
      "how the ground truth enters the estimated frame: gt_frame (gt/frame.json where the bundle has it, else the "
      "camera alignment) | camera_alignment (always the Sim(3) of the estimated onto the true cameras, as CA-MPJPE "
      "aligns; what real data without a frame.json gets)");
  }
};

// Test-time photometric refinement of the cameras: per-scene se(3) corrections of views 2..V that make the scene's
// Gaussians reproduce the images (no ground truth). Off by default: on the synthetic data it made the cameras
// worse (docs/training.md); data.registration is the camera refinement that works there.
struct PhotometricRefineOptions {
  bool enabled = false;
  int steps = 40;        // optimiser steps per scene
  double seconds = 2.0;  // and the time budget per scene
  double lr = 2e-4;      // learning rate of the corrections
  template <class V>
  void visit(V& v) {
    v("enabled", enabled, "refine the cameras at evaluation and inference from the photometric term");
    v("steps", steps, "refinement steps per scene", NonNegative{});
    v("seconds", seconds, "refinement budget per scene (s)", Positive{});
    v("lr", lr, "learning rate of the corrections", Positive{});
  }
};

// What runs on each scene after the feed-forward pass, at evaluation and inference.
struct TestTimeOptions {
  PhotometricRefineOptions refine;
  smpl::PersonFitOptions person_fit;
  double merge_radius = 0.0;  // σ; 0: off
  template <class V>
  void visit(V& v) {
    v("merge_radius", merge_radius,
      "at inference, a token within this many σ of a heavier one is merged into it (duplicates from overlapping "
      "views; the tokens then grow with the scene's surface, not with the views); 0: off",
      InRange{0, 5});
    v.section("refine", refine, "photometric camera refinement");
    v.section("person_fit", person_fit,
              "the fit of each person's rotation, translation and scale to the views' 2D keypoint detections");
  }
};

// The triangulation baseline reported beside the method.
struct BaselineOptions {
  BaselineKeypoints keypoints = BaselineKeypoints::kDetections;
  double noise_px = 3.0;  // keypoints: simulated
  template <class V>
  void visit(V& v) {
    v("keypoints", keypoints,
      "its 2D joints: detections (views/<v>/keypoints2d.json, the ones the person fit uses) | simulated (the "
      "ground-truth keypoints with noise_px of Gaussian noise drawn at evaluation)");
    v("noise_px", noise_px, "keypoints: simulated: the 2D detection noise (px)", NonNegative{});
  }
};

// Choices measured on the synthetic data and kept off (their figures are in docs/training.md); not part of the
// model spec.
struct Stage3ExperimentalOptions {
  // Per-scene se(3) corrections of views 2..V learnt during training with the photometric term (loss.lambda_rgb).
  bool camera_corrections = false;
  template <class V>
  void visit(V& v) {
    v("camera_corrections", camera_corrections,
      "learn per-scene camera corrections (views 2..V) during training from the photometric term (loss.lambda_rgb)");
  }
};

// How the training scenes reach the loop (docs/training.md, "Prepared scenes").
struct Stage3PreparedOptions {
  bool cache = true;
  std::string dir;  // "" = <train.out_dir>/prepared
  int read_ahead = 8;
  template <class V>
  void visit(V& v) {
    v("cache", cache,
      "prepare each training scene once into a cache on disk (keyed by the stage-2 checkpoint, the options that shape "
      "the preparation and the dataset's files) and stream the scenes into the loop, a few ahead; any rank of a "
      "data-parallel job then reads any scene, so the shards are balanced by persons; false: prepare and hold them "
      "all in memory (the same results in one process; with several shards each steps the scenes it prepared, k mod "
      "N)");
    v("dir", dir,
      "the cache's folder (\"\": <train.out_dir>/prepared); entries are never deleted, remove it to reclaim");
    v("read_ahead", read_ahead,
      "scenes read ahead of the loop on a worker thread; memory holds about read_ahead + batch_size + 1 scenes",
      InRange{1, 1024});
  }
};

struct Stage3Options {
  int stage = 3;
  std::string name = "stage3";
  std::string init_from;  // the stage-2 checkpoint
  DataOptions data;
  ModelSpec model;  // part 3 (pooling, smpl_head) from the config; parts 1 and 2 from init_from when the stage runs
                    // (inference: the whole spec from the stage-3 checkpoint)
  contrastive::ClusterOptions cluster;
  InstanceMapOptions instance_maps;
  Stage3Ablation ablation = Stage3Ablation::kFull;
  Stage3LossOptions loss;
  TestTimeOptions test_time;
  BaselineOptions baseline;
  Stage3ExperimentalOptions experimental;
  TrainOptions train;
  Stage3PreparedOptions prepared;
  HumanEvalOptions eval;
  eval::ScoreOptions scoring;
  std::string eval_split = "test";
  double clip_grad_norm = 1.0;
  InstanceOptions instances() const { return {cluster, instance_maps}; }
  // The sections of stages 1 and 2 are frozen in init_from's model spec.
  static void check_tree(const ConfigTree& tree) { check_frozen_keys(tree, 3); }
  template <class V>
  void visit(V& v) {
    v("stage", stage, "which training stage this config runs", InRange{3, 3});
    v("name", name, "run name (folder under train.out_dir)",
      Satisfies{[](const std::string& s) { return !s.empty() && s.find('/') == std::string::npos; },
                "is a non-empty name without '/'"});
    v("init_from", init_from, "stage-2 checkpoint to start from",
      Satisfies{[](const std::string& s) { return !s.empty(); }, "is not empty"});
    v.section("data", data, "the dataset");
    v.section("cluster", cluster, "instances from embeddings (evaluation)");
    v.section("instance_maps", instance_maps, "per-view instance maps from the clusters (evaluation)");
    v("ablation", ablation,
      "full (the method) | no_unified (w/o the unified 3D feature space: each view's own tokens, joints averaged "
      "across views, persons by the 3D labels; evaluated inside stage 3, no feed-forward inference) | no_scl (w/o "
      "SCL: persons from each view's 2D instance masks, ids shuffled per view, linked across views by the tokens they "
      "share, instead of the clusters of the embeddings)");
    model.visit_part(3, v);
    v.section("loss", loss, "stage-3 loss weights");
    v.section("test_time", test_time, "the steps after the feed-forward pass (evaluation and inference)");
    v.section("baseline", baseline, "the triangulation baseline");
    v.section("experimental", experimental, "choices measured and kept off (docs/training.md)");
    v.section("train", train, "optimisation");
    v.section("prepared", prepared, "the training scenes: prepared once on disk and streamed, or held in memory");
    v.section("eval", eval, "ground-truth labels for reporting");
    v.section("scoring", scoring, "how the final evaluation scores the predictions (as mvhr eval)");
    v("eval_split", eval_split, "split of the final evaluation", OneOf{"train", "val", "test"});
    v("clip_grad_norm", clip_grad_norm, "global gradient-norm clip, 0 = off", NonNegative{});
  }
  // Cross-field rules ("" when fine).
  std::string validate() const;
};

struct Stage3Result : RunOutcome {
  // Test-split means (null when nothing was matched).
  std::optional<double> ca_mpjpe, ga_mpjpe, pa_mpjpe, tri_ca_mpjpe, tri_ga_mpjpe, tri_pa_mpjpe;
  std::optional<double> ae_before, ae_after, ste_before, ste_after;
};

struct InferResult {
  std::string out_dir;
  int scenes = 0;
  double mean_total_s = 0;           // per scene, feed-forward + refinement (reading and writing excluded)
  double mean_feedforward_s = 0;     // without the test-time refinement
  std::vector<std::string> viewers;  // the viewer.html pages this rank wrote
};

// `mvhr infer`: the model the stage-3 `checkpoint`'s spec describes, with its parameters, on each bundle (the
// options give everything but the model: instances, test-time steps, data.registration):
// out_dir/<scene>/ predictions.json, views/<v>/instances.png, meshes/person_<id>.obj, gaussians.ply,
// overlays/<v>.png, timing.json and, with `viewer` (when three.js is installed; else a warning), viewer.html
// (viewer/page.h). Reads nothing under gt/.
InferResult run_inference(const Stage3Options& options, const std::string& checkpoint,
                          const std::vector<std::string>& bundle_dirs, const std::string& out_dir, bool viewer = true);

struct PipelineOutput {
  std::string scene;
  int persons = 0;
  nlohmann::json timing;  // as timing.json
};

// The feed-forward pipeline on bundles one at a time (mvhr infer, mvhr bench pipeline). An empty checkpoint gives
// untrained networks (for the runtime study only).
class Pipeline {
 public:
  Pipeline(const Stage3Options& options, const std::string& checkpoint);
  ~Pipeline();
  // Reads a bundle for inference (gt/ and instance masks optional).
  static scene::SceneBundle read(const std::string& bundle_dir);
  // Runs one bundle; writes its prediction folder under out_dir unless out_dir is empty.
  PipelineOutput run(const scene::SceneBundle& bundle, const std::string& bundle_dir, const std::string& out_dir);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Trains from init_from and evaluates on eval_split: predictions/<scene>/predictions.json (+ instance maps), the
// triangulation baseline's predictions, metrics.json / metrics.md and the usual run files.
Stage3Result run_stage3(const Stage3Options& options, const std::string& resolved_yaml, bool resume,
                        std::int64_t stop_after = -1);

}  // namespace mvhr::train
