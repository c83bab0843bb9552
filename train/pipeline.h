// The training stages as one registry — {stage, options, run, done marker} — and the chaining of stages in a row
// (each from the previous one's checkpoint), shared by `mvhr train` (pipeline configs) and `mvhr sweep`.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "train/config.h"
#include "train/trainer.h"

namespace mvhr::train {

// A stage config bound to its options.
struct ResolvedStage {
  int stage = 1;
  std::string yaml;     // to_yaml of the options (every key, defaults included)
  std::string hash;     // config_hash of the options
  std::string run_dir;  // <train.out_dir>/<name>
};

// What a finished (or interrupted) stage run reports.
struct StageOutcome {
  RunOutcome run;
  std::string summary;  // lines for the terminal: the stage's headline figures and its report file
};

struct StageInfo {
  int stage = 1;
  std::string_view name;         // "stage1"
  std::string_view done_marker;  // the file a stage run writes last (run.json): its run is finished when it exists
  // Binds `tree` (ConfigError on any problem).
  ResolvedStage (*resolve)(const ConfigTree& tree);
  // Binds and runs; stop_after >= 0 stops after that many steps as Ctrl-C does.
  StageOutcome (*run)(const ConfigTree& tree, bool resume, std::int64_t stop_after);
};

// Stages 1, 2 and 3 in order.
std::span<const StageInfo> stages();
// ConfigError naming the stage for one that is not 1..3.
const StageInfo& stage_info(int stage);

// The `stage:` key of a stage config (1 when absent). ConfigError naming the file and line for another value.
int stage_of(const ConfigTree& tree);

// The stage-k config of a chain: `stage: k` set (a different `stage:` in it is a ConfigError naming its source),
// and `init_from` the previous stage's checkpoint when there is one (`mvhr train`: only when the config names none;
// `mvhr sweep`, replace_init_from: always, the sweep's cache decides where each stage is).
void chain_stage(ConfigTree& tree, int stage, const std::string& previous_checkpoint, bool replace_init_from = false);

// A pipeline config (`stages: [1, 2, 3]` and per stage a section or the path of a stage config, `stage1:` ...):
// its stages in order, each tree chained (chain_stage) to the one before it and given its `stageK.key=value`
// overrides. ConfigError for a bad pipeline config (unknown key, stages not increasing, a stage without its
// section, an override without its stage) naming the file and key.
struct ChainedStage {
  int stage = 1;
  ConfigTree tree;
  ResolvedStage resolved;
};
std::vector<ChainedStage> chain_pipeline(const ConfigTree& pipeline, std::span<const std::string> overrides);

}  // namespace mvhr::train
