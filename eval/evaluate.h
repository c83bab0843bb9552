// `mvhr eval`: predictions.json files against scene bundles → metrics.json (per scene, means, occlusion subsets).
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "eval/metrics.h"
#include "geom/camera.h"

namespace mvhr::eval {

struct PredictedPerson {
  int id = 0;
  Joints joints3d;
};

// predictions.json (DESIGN.md). view_instances paths are resolved relative to the file.
struct Predictions {
  std::string path, scene, joint_set = "smpl24";
  std::vector<geom::Camera> cameras;
  std::optional<std::vector<PredictedPerson>> persons;  // absent: a stage that does not regress bodies yet
  std::optional<ViewIdentities> view_identities;
  std::map<std::string, std::string> view_instances;  // view → absolute path of the 16-bit instance PNG
};

// Throws std::runtime_error naming the file and the field on any problem.
Predictions read_predictions(const std::string& path);
// A predictions.json, or a folder searched recursively for predictions.json files (sorted).
std::vector<std::string> find_predictions(const std::string& path);

// The metrics of one scene as JSON (keys: AE, RRA@10, s-TE, s-CCA@10, AUC@10, CA-MPJPE, GA-MPJPE, PA-MPJPE,
// persons_matched, persons_missed, persons_extra, AIDP, id_coverage, cameras, joint_set); person metrics are null
// without persons, AIDP/id_coverage null without identities.
nlohmann::json evaluate_scene(const Predictions& pred, const std::string& bundle_dir);

// Pairs predictions and bundles by scene name and returns the whole metrics.json: {"scenes", "mean",
// "mean_non_severe", "mean_severe", "joint_set", "provenance"}. A prediction whose scene has no bundle is an error
// naming the file; bundles without predictions (other splits of a dataset folder) are listed in
// provenance.unevaluated. Means skip null values; the occlusion subsets use gt/occlusion.json "severe".
nlohmann::json evaluate(const std::string& pred_path, const std::string& gt_path);

}  // namespace mvhr::eval
