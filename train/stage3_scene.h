// Stage 3's scenes: what stage 3 keeps of a bundle (the frozen stage-2 outputs: enhanced tokens, human
// confidences, clusters and instance maps, the decoded Gaussians) and the ground truth its losses and evaluation
// read. Internal to stage 3 (train/stage3*.cc); the public entry points are in train/stage3.h.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <random>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "autodiff/tensor.h"
#include "geom/se3.h"
#include "scene/bundle.h"
#include "train/stage2_model.h"
#include "train/stage3.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

Tensorf copy_of(const ad::TensorRef<float>& r);

// The w/o-SCL ablation's shuffles, as stage 2's baseline seeds them.
std::uint64_t no_scl_seed(const Stage3Options& o);

// One scene as stage 3 sees it: the frozen stage-2 outputs and the ground truth its losses read.
struct Stage3Scene {
  std::string name, dir;
  std::vector<ViewData> views;  // estimated cameras, images, instance masks
  Tensorf ft, p, h;             // [T, F] enhanced features (+ [T, G] mean samples: sampled_maps), [T, 3], [T, 1] h
  Tensorf orient;               // [T, 9] smpl_head.root maps: each token's mean measured orientation (shared frame)
  std::vector<fusion::CentreSample> centres;  // smpl_head.pelvis maps: the 2D body centres at the samples
  std::optional<Eigen::Vector3d> up;          // root maps_upright: the ground plane's normal (estimated frame)
  // The decoded Gaussians (values), for photometric camera refinement.
  Tensorf means, log_scales, quats, opacity_logits, sh;
  std::vector<std::int32_t> labels3d;  // training persons: 3D labels (ground-truth person ids), 0 none
  int num_gt_labels = 0;               // max id in labels3d
  SceneInstances inst;                 // clusters ℓ and the predicted instance maps
  int num_clusters = 0;
  geom::Sim3 frame;                          // estimated → true world
  std::map<int, Eigen::MatrixX3d> joints;    // ground-truth person id → joints in the estimated frame
  std::map<int, Eigen::MatrixX3d> joints_w;  // … in the true world (m)
  std::map<std::string, std::map<int, std::vector<scene::Keypoint2d>>> keypoints2d;
  std::vector<geom::Camera> gt_cameras;
  std::vector<Eigen::Matrix3d> gt_root;  // ground-truth root rotations (true world), persons with SMPL
  std::map<int, Eigen::Matrix3d> root;   // ground-truth person id → root rotation in the estimated frame
  struct SmplTarget {
    std::vector<float> body_rot;  // [23 · 9] body joint rotations, row-major (frame-independent)
    std::vector<float> betas;
  };
  std::map<int, SmplTarget> smpl;  // ground-truth person id → SMPL parameters, persons with SMPL
};

// The frozen stage-2 outputs of a scene (instances included); no ground truth is read.
// instances "no_scl": the persons come from the shuffled-and-linked 2D masks instead of the clusters.
Stage3Scene make_stage3_scene(const Stage3Options& o, Stage2Scene&& c, const Stage2Model& m, ad::Tapef& tape);

// What the losses and the evaluation read: ground-truth joints (true world and estimated frame), 2D keypoints. The
// estimated frame is gt/frame.json's, or the camera alignment where that is absent or align_by_cameras asks for it.
void attach_ground_truth(Stage3Scene& s, const std::vector<scene::GtPerson>& persons,
                         const std::map<std::string, std::map<int, std::vector<scene::Keypoint2d>>>& keypoints2d,
                         const std::vector<geom::Camera>& gt_cameras, const std::optional<geom::Sim3>& frame,
                         bool align_by_cameras);

Stage3Scene make_training_scene(const Stage3Options& o, Stage2Scene&& c, const Stage2Model& m, ad::Tapef& tape);

// A training scene reduced to what the loop reads: the tokens with a 3D label (ft, p, h, orient rows and labels3d,
// in their order; the clusters ℓ likewise), the centre samples at those tokens (renumbered). The losses read no
// other token, and they see the same rows in the same order, so a step on the reduced scene is bit-identical to one
// on the whole (tests/train). The Gaussians, the views and the ground truth are kept as they are.
void keep_labelled_tokens(Stage3Scene& s);

// The ablation without the unified 3D feature space: each view of each bundle as a scene of its own (its own
// lifted tokens, sampling and 3D labels from that view only).
std::vector<Stage2Scene> load_view_scenes(const Stage3Options& o, const std::vector<std::string>& names);

}  // namespace mvhr::train
