// The registration benchmark of `mvhr bench register`: every scene of a dataset split registered before fusion
// (fusion/register.h, no ground truth) and its cameras scored against gt/cameras.json before and after.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "eval/metrics.h"
#include "fusion/register.h"

namespace mvhr::bench {

struct RegisterBenchOptions {
  std::string dataset;  // a dataset folder (mvhr synth)
  std::string split = "test";
  int max_scenes = 0;                    // at most this many scenes of the split, 0 = all
  int threads = 2;                       // scenes in parallel (OpenMP)
  fusion::RegisterOptions registration;  // its threads are set to 1: the scenes run in parallel instead
};

struct RegisterBenchResult {
  // {"dataset", "split", "scenes": [{"scene", "before", "after": {AE, sTE, sCCA10, AUC10}, "seconds",
  // "iterations", "residuals", "accepted", "view_rotation_error_deg": {"before", "after"}, "check"}],
  // "mean_before", "mean_after", "AE_change", "sTE_change", "mean_seconds"}
  nlohmann::json json;
  eval::CameraMetrics mean_before, mean_after;  // over the scenes
  double mean_seconds = 0;                      // registration time per scene
};

// Throws as the dataset readers do (naming the file) for a bad dataset or split.
RegisterBenchResult run_register_bench(const RegisterBenchOptions& options);

}  // namespace mvhr::bench
