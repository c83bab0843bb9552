// Stage 3: person-token pooling and SMPL regression, with per-scene camera corrections. Starts from the stage-2
// checkpoint; the stage-2 networks are frozen, so each scene's enhanced tokens, human confidences, 3D labels and
// clusters are computed once and cached. Training pools over the 3D labels (every prediction has its ground-truth
// person); evaluation pools over the clusters and writes predictions.json per scene, scored by eval (metrics.json,
// metrics.md) beside the triangulation baseline.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "scene/bundle.h"
#include "smpl/person_fit.h"
#include "smpl/regression.h"
#include "train/stage2.h"
#include "train/trainer.h"

namespace mvhr::train {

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
  // The 3D targets in the estimated frame by the camera alignment (the Sim(3) the CA metrics use) even where
  // gt/frame.json gives the exact frame: the frame the cameras imply, which is where CA scores the joints.
  bool align_by_cameras = false;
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
    v("align_by_cameras", align_by_cameras,
      "map the ground truth into the estimated frame by the camera alignment (as CA-MPJPE does) even where "
      "gt/frame.json gives the exact frame");
  }
};

struct CameraRefineOptions {
  // Both off by default: on the synthetic data neither improves the cameras yet (see docs/training.md).
  bool train = false;         // per-scene se(3) corrections of views 2..V during training
  bool test_time = false;     // test-time refinement from the photometric term only
  int test_steps = 40;        // steps of test-time refinement
  double test_seconds = 2.0;  // and its time budget per scene
  double lr = 2e-4;           // learning rate of the corrections (test time)
  template <class V>
  void visit(V& v) {
    v("train", train, "learn per-scene camera corrections (views 2..V) during training");
    v("test_time", test_time, "refine the cameras at evaluation and inference (photometric term; no ground truth)");
    v("test_steps", test_steps, "test-time refinement steps per scene", NonNegative{});
    v("test_seconds", test_seconds, "test-time refinement budget per scene (s)", Positive{});
    v("lr", lr, "test-time learning rate of the corrections", Positive{});
  }
};

struct Stage3Options {
  int stage = 3;
  std::string name = "stage3";
  std::string init_from;  // the stage-2 checkpoint
  // The stage-2 model (as in its config; frozen here).
  DataOptions data;
  fusion::AggregateOptions fusion;
  fusion::GaussianHeadOptions head;
  SamplingOptions sampling;
  bool enhance = true;
  fusion::CrossModalOptions cross_modal;
  EmbedOptions embed, projection;
  contrastive::ClusterOptions cluster;
  InstanceMapOptions instance_maps;
  // Stage 3.
  bool unified = true;                 // false: the ablation "w/o unified 3D feature space"
  std::string instances = "clusters";  // or "no_scl": the ablation "w/o SCL" at inference
  smpl::PersonPoolingOptions pooling;
  smpl::SmplHeadOptions smpl_head;
  Stage3LossOptions loss;
  CameraRefineOptions refine;
  smpl::PersonFitOptions person_fit;
  TrainOptions train;
  HumanEvalOptions eval;
  std::string eval_split = "test";
  double clip_grad_norm = 1.0;
  // The triangulation baseline's 2D detections: "detections", the views' keypoints2d.json (what person_fit fits
  // to), or "simulated", the ground-truth keypoints with keypoint_noise_px of Gaussian noise drawn at evaluation.
  std::string baseline_keypoints = "detections";
  double keypoint_noise_px = 3.0;
  template <class V>
  void visit(V& v) {
    v("stage", stage, "which training stage this config runs", InRange{3, 3});
    v("name", name, "run name (folder under train.out_dir)",
      Satisfies{[](const std::string& s) { return !s.empty() && s.find('/') == std::string::npos; },
                "is a non-empty name without '/'"});
    v("init_from", init_from, "stage-2 checkpoint to start from",
      Satisfies{[](const std::string& s) { return !s.empty(); }, "is not empty"});
    v.section("data", data, "the dataset");
    v.section("fusion", fusion, "lifting and soft aggregation (as in stage 2)");
    v.section("head", head, "the GaussianHead g_θ (as in stage 2; frozen)");
    v.section("sampling", sampling, "reprojection and map sampling (as in stage 2)");
    v("enhance", enhance, "the stage-2 model has fuse_mlp");
    v.section("cross_modal", cross_modal, "fuse_mlp φ (as in stage 2; frozen)");
    v.section("embed", embed, "embed_mlp (as in stage 2; frozen)");
    v.section("projection", projection, "projection head (as in stage 2; unused here)");
    v.section("cluster", cluster, "instances from embeddings (evaluation)");
    v.section("instance_maps", instance_maps, "per-view instance maps from the clusters (evaluation)");
    v("instances", instances,
      "persons at inference: clusters (of the instance embeddings) | no_scl (the ablation w/o SCL: each view's "
      "2D instance masks, ids shuffled per view, linked across views by the tokens they share)",
      OneOf{"clusters", "no_scl"});
    v("unified", unified,
      "false: the ablation without the unified 3D feature space (each view's own tokens, joints averaged across "
      "views; persons by the 3D labels)");
    v.section("pooling", pooling, "PersonPooling (pool_mlp)");
    v.section("smpl_head", smpl_head, "SmplHead (smpl_mlp and the linear heads)");
    v.section("loss", loss, "stage-3 loss weights");
    v.section("refine", refine, "camera refinement");
    v.section("person_fit", person_fit,
              "test-time fit of each person's rotation, translation and scale to the 2D keypoint detections");
    v.section("train", train, "optimisation");
    v.section("eval", eval, "ground-truth labels for reporting");
    v("eval_split", eval_split, "split of the final evaluation", OneOf{"train", "val", "test"});
    v("clip_grad_norm", clip_grad_norm, "global gradient-norm clip, 0 = off", NonNegative{});
    v("baseline_keypoints", baseline_keypoints,
      "the triangulation baseline's 2D joints: detections (views/<v>/keypoints2d.json, the ones person_fit uses) | "
      "simulated (the ground-truth keypoints with keypoint_noise_px of noise)",
      OneOf{"detections", "simulated"});
    v("keypoint_noise_px", keypoint_noise_px, "baseline_keypoints simulated: 2D detection noise (px)", NonNegative{});
  }
  // The stage-2 options these sections describe.
  Stage2Options stage2() const;
};

struct Stage3Result : RunOutcome {
  // Test-split means (null when nothing was matched).
  std::optional<double> ca_mpjpe, ga_mpjpe, pa_mpjpe, tri_ca_mpjpe, tri_ga_mpjpe, tri_pa_mpjpe;
  std::optional<double> ae_before, ae_after, ste_before, ste_after;
};

// The network-defining sections of a stage-3 config, flattened ("pooling.token_dim" → "64"): saved in stage-3
// checkpoints as meta "model" and compared by run_inference.
std::map<std::string, std::string> model_config(const Stage3Options& options);

struct InferResult {
  std::string out_dir;
  int scenes = 0;
  double mean_total_s = 0;        // per scene, feed-forward + refinement (reading and writing excluded)
  double mean_feedforward_s = 0;  // without the test-time refinement
};

// `mvhr infer`: the model of `options` with the parameters of `checkpoint` (a stage-3 checkpoint whose "model"
// must equal model_config(options), else std::runtime_error listing the differing keys) on each bundle:
// out_dir/<scene>/ predictions.json, views/<v>/instances.png, meshes/person_<id>.obj, gaussians.ply,
// overlays/<v>.png and timing.json. Reads nothing under gt/.
InferResult run_inference(const Stage3Options& options, const std::string& checkpoint,
                          const std::vector<std::string>& bundle_dirs, const std::string& out_dir);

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
