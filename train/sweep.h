// Ablation sweeps: named variants (config overrides) × seeds over one base pipeline config, planned as a graph of
// tasks that are each run once and cached by the hash of their config:
//   data:<hash>    a generated dataset (mvhr synth), keyed by its synth section
//   stageK:<hash>  a training stage (mvhr train), keyed by its resolved config, which names the dataset and the
//                  previous stage's checkpoint — so variants that agree up to stage K share stages 1..K
//   run:<name>     one variant and seed: feed-forward inference on the (evaluation) test split, eval, and the
//                  stages' reports gathered in <out>/<variant>_seed<S>/ for `mvhr report`
// Finished tasks leave a marker and are skipped, so a killed sweep resumes where it stopped.
//
// Sweep file:
//   base: configs/sweeps/base.yaml     # a pipeline config (stages, stage1.., stage sections or paths) + synth:
//   out: runs/sweeps/ablation          # run folders; the cache defaults to <out>/cache
//   threads: 2                         # OpenMP threads of every task (fixed, so results do not depend on --jobs)
//   seeds: [0, 1]                      # training seeds (train.seed of every stage); default [0]
//   variants:
//     full: {}
//     no_unified: {stage3.ablation: no_unified}
//     views2: {eval.synth.min_views: 2, eval.synth.max_views: 2}   # evaluation dataset only
// Override keys start with synth., stage1., stage2., stage3. or eval.synth.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace mvhr::train {

struct SweepVariant {
  std::string name;
  std::vector<std::string> overrides;       // "synth.x=v", "stageK.x=v": the dataset and the training stages
  std::vector<std::string> eval_overrides;  // "synth.x=v": the evaluation dataset (default: the training one)
};

struct SweepSpec {
  std::string source;  // the sweep file
  std::string base;    // the base pipeline config (path as written, resolved against the working directory)
  std::string out;     // run folders
  std::string cache;   // datasets, stages, task configs and logs ("": <out>/cache)
  int threads = 2;
  std::vector<std::int64_t> seeds = {0};
  std::vector<SweepVariant> variants;
  std::vector<std::string> cli_args;  // --base/--out given to mvhr sweep: repeated in the commands it writes
};

// Reads a sweep file. ConfigError naming the file (and line) and the key on anything malformed.
SweepSpec load_sweep(const std::string& path);

enum class SweepTaskKind { kData, kStage, kRun };

struct SweepTask {
  std::string id;  // "data:<hash>", "stage2:<hash>", "run:<name>"
  SweepTaskKind kind = SweepTaskKind::kData;
  int stage = 0;
  std::string dir;                                 // what the task writes
  std::string config_path;                         // its config file (data and stage tasks)
  std::string config_yaml;                         // that file's text
  std::vector<std::vector<std::string>> commands;  // mvhr commands (without the program name), in order
  std::vector<std::string> deps;                   // ids of the tasks it needs
  std::vector<std::string> runs;                   // the runs that need it
};

struct SweepRun {
  std::string name;  // <variant>_seed<S>
  std::string variant;
  std::int64_t seed = 0;
  std::string dir;                      // <out>/<name>
  std::string data;                     // training dataset folder
  std::string eval_data;                // evaluation dataset folder
  std::vector<std::string> stage_dirs;  // per listed stage, in order
  std::vector<int> stages;
  std::vector<std::string> overrides, eval_overrides;
  // The run takes stage 3's own evaluation (its metrics.json and baselines) instead of infer + eval when stage 3
  // evaluates all of the split the run is scored on (its eval_split, test or val, of the training dataset), and
  // always for ablation: no_unified (the ablation without the unified 3D feature space has no feed-forward inference).
  bool stage3_metrics = false;
  std::string split = "test";  // the split the run is scored on: stage 3's eval_split when stage3_metrics
};

struct SweepPlan {
  SweepSpec spec;
  std::vector<SweepTask> tasks;  // dependencies first
  std::vector<SweepRun> runs;
  const SweepTask& task(const std::string& id) const;  // std::out_of_range if unknown
  const SweepRun& run(const std::string& name) const;  // std::invalid_argument listing the names if unknown
};

// Resolves every run's dataset and stage configs (binding them, so a bad override is a ConfigError naming the
// sweep file and variant) and dedupes the tasks. Writes nothing.
SweepPlan plan_sweep(const SweepSpec& spec);

// Writes the task config files that are missing (atomic). Task configs are named by their hash, so an existing
// file already holds the same text.
void write_task_configs(const SweepPlan& plan);

// Whether a task finished (its marker exists and, for a run, names the same stages and datasets).
bool task_done(const SweepPlan& plan, const SweepTask& task);

// The commands of a task as they should run now: a stage whose folder holds a checkpoint continues with --resume;
// a stage folder without one (a run killed before its first checkpoint) is removed first.
std::vector<std::vector<std::string>> task_commands(const SweepTask& task);

// After a task's commands succeeded: a run gathers the stages' reports (human_confidence.json, association.json)
// into its folder and writes sweep_run.json; data and stage tasks write their marker.
void finish_task(const SweepPlan& plan, const SweepTask& task, double seconds);

// --emit-jobs: FILE (one `mvhr sweep --config S --run NAME` per line, for GNU parallel) and FILE.slurm (a Slurm
// array script running line $SLURM_ARRAY_TASK_ID + 1). Runs that share stages coordinate through lock files.
// ranks > 1: every run on that many MPI ranks (mpirun -np N in FILE; --ntasks=N and srun -n N in FILE.slurm).
void emit_jobs(const SweepPlan& plan, const std::string& file, const std::string& program, int ranks = 1);

// A plan's summary for --dry-run and the log: runs, tasks by kind, which are done.
nlohmann::json describe_plan(const SweepPlan& plan);

}  // namespace mvhr::train
