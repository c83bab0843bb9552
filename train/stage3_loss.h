// Stage 3's training loss: a table of terms {key, weight, needs} — the joint, pose, shape and silhouette terms
// against the ground truth and the photometric term of the per-scene camera corrections. Internal to stage 3.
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

#include "train/stage3_model.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

// What a loss term reads besides the predicted bodies.
enum class LossNeeds { kJoints3d, kSmpl, kKeypoints2d, kMasks, kImages, kNothing };

// One term of the stage-3 loss, as the table in stage3_loss.cc lists them in the order they are summed.
struct LossTermInfo {
  std::string key;         // its name in log.jsonl ("j3d", ...)
  std::string weight_key;  // its weight's config key ("loss.lambda_j3d", ...)
  double weight = 0;       // that weight in the options given
  LossNeeds needs = LossNeeds::kNothing;
};
std::vector<LossTermInfo> stage3_loss_terms(const Stage3LossOptions& options);

// The camera correction of view v (an empty Var for the first view or when there is none).
Varf view_delta(const Varf& corr, std::size_t v);

// Photometric term: the scene's Gaussians rendered with the corrected cameras vs the images (valid pixels).
Varf photometric(ad::Tapef& tape, const Stage3Scene& s, const Varf& corr);

struct StepLosses {
  Varf total;
  std::map<std::string, double> values;
};

void add_term(StepLosses& L, const std::string& name, const Varf& term, double weight);

StepLosses stage3_loss(ad::Tapef& tape, const Stage3Model& m, const smpl::BodyModel<float>& body, const Stage3Scene& s,
                       const Stage3Options& o, const Varf& corr);

}  // namespace mvhr::train
