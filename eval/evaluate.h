// `mvhr eval`: predictions.json files against scene bundles → metrics.json (per scene, means, occlusion subsets).
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "eval/metrics.h"
#include "geom/camera.h"
#include "scene/predictions.h"

namespace mvhr::eval {

// The metrics of one scene as JSON (keys: AE, RRA@10, s-TE, s-CCA@10, AUC@10, CA-MPJPE, GA-MPJPE, PA-MPJPE,
// persons_matched, persons_missed, persons_extra, AIDP, id_coverage, cameras, joint_set); person metrics are null
// without persons, AIDP/id_coverage null without identities.
nlohmann::json evaluate_scene(const scene::Predictions& pred, const std::string& bundle_dir);

// Pairs predictions and bundles by scene name and returns the whole metrics.json: {"scenes", "mean",
// "mean_non_severe", "mean_severe", "joint_set", "provenance"}. A prediction whose scene has no bundle is an error
// naming the file; bundles without predictions (other splits of a dataset folder) are listed in
// provenance.unevaluated. Means skip null values; the occlusion subsets use gt/occlusion.json "severe".
nlohmann::json evaluate(const std::string& pred_path, const std::string& gt_path);

}  // namespace mvhr::eval
