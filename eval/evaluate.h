// `mvhr eval`: predictions.json files against scene bundles → metrics.json (per scene, means, occlusion subsets).
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "eval/alignment.h"
#include "eval/metrics.h"
#include "geom/camera.h"
#include "scene/ground_truth.h"
#include "scene/predictions.h"
#include "util/options.h"

namespace mvhr::eval {

// How predictions are scored; every choice is named in metrics.json's provenance.
struct ScoreOptions {
  CameraProtocol camera_alignment = CameraProtocol::kCentres;  // the frame of s-TE, s-CCA@10 and CA-MPJPE
  double match_gate = kDefaultMatchGate;                       // metres (eval/metrics.h)
  template <class V>
  void visit(V& v) {
    v("camera_alignment", camera_alignment,
      "the similarity behind s-TE, s-CCA@10 and CA-MPJPE: centres (the Umeyama fit of the camera centres, the "
      "published protocol) | joint (centres and rotations fitted together with Ceres)");
    v("match_gate", match_gate,
      "a predicted and a true person further apart than this (mean joint distance after the alignment, m) are not "
      "a match: a miss and an extra",
      Positive{});
  }
};

// metrics.json's provenance.protocol: the scoring choices by name.
nlohmann::json protocol_json(const ScoreOptions& options);

// One scene scored the way `mvhr eval` scores it: the cameras paired by name (in the ground truth's order), the
// similarity taking the predicted frame to the true one, and the person matching in that frame.
struct SceneScore {
  scene::SceneGroundTruth gt;
  std::vector<geom::Camera> pred_cameras, gt_cameras;  // paired by index
  CameraAlignment align;                               // x_gt ≈ align.sim(x_pred)
  CameraMetrics cameras;
  std::optional<PersonMetrics> persons;  // when the predictions have persons
};
// Throws std::runtime_error naming the file when the joint sets differ or a true camera has no predicted one.
SceneScore score_scene(const scene::Predictions& pred, const std::string& bundle_dir, const ScoreOptions& options = {});

// The metrics of one scene as JSON (keys: AE, RRA@10, s-TE, s-CCA@10, AUC@10, CA-MPJPE, GA-MPJPE, PA-MPJPE,
// persons_matched, persons_missed, persons_extra, AIDP, AIDR, AIDP_strict, id_coverage, cameras, joint_set); person
// metrics are null without persons, the association ones null without identities.
nlohmann::json evaluate_scene(const scene::Predictions& pred, const std::string& bundle_dir,
                              const ScoreOptions& options = {});

// Pairs predictions and bundles by scene name and returns the whole metrics.json: {"scenes", "mean",
// "mean_non_severe", "mean_severe", "joint_set", "provenance"}. A prediction whose scene has no bundle is an error
// naming the file; bundles without predictions (other splits of a dataset folder) are listed in
// provenance.unevaluated; provenance.protocol names the scoring choices. Means skip null values; the occlusion subsets
// use gt/occlusion.json "severe".
// across_ranks: called by every rank of an MPI job, which divide the scenes among them (each rank returns the
// whole result); otherwise this process scores every scene. scenes (optional): the bundle folders under gt_path to
// read (e.g. the evaluated split's), instead of every bundle found there; those without a prediction are the
// unevaluated ones.
nlohmann::json evaluate(const std::string& pred_path, const std::string& gt_path, const ScoreOptions& options = {},
                        bool across_ranks = false, std::span<const std::string> scenes = {});

}  // namespace mvhr::eval
