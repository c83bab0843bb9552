// Stage 3's evaluation after training: the method on eval_split through the inference path beside its baselines
// (backbone cameras, feed-forward without the person fit, the association oracle, the triangulation of the same
// detections), scored by eval (metrics.json per folder) and summed up in metrics.md. Internal to stage 3.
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

#include "smpl/model_io.h"
#include "train/run_dir.h"
#include "train/stage3_model.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

// Baseline (a): DLT per joint over the estimated cameras of 2D detections, dropped where occluded (confidence
// below 1/2); joints seen in fewer than two views take the mean of the triangulated ones. The detections are the
// views' keypoints2d.json (`simulated` false: the instance id of a ground-truth person is its id) or the
// ground-truth keypoints with Gaussian noise of noise_px drawn here.
std::vector<scene::PredictedPerson> triangulation_persons(const Stage3Scene& s, bool simulated, double noise_px,
                                                          std::mt19937_64& rng);

// After training: writes predictions/ and baselines/<name>/ (each with metrics.json), metrics.json and metrics.md in
// the run folder and fills res's figures. The ablation without the unified space is evaluated on per-view tokens.
void evaluate_stage3(const Stage3Options& o, const Stage3Model& m, const smpl::BodyModel<float>& body,
                     const smpl::SmplModelData& body_data, const RunDir& run, std::int64_t steps_done, ad::Tapef& tape,
                     Stage3Result& res);

}  // namespace mvhr::train
