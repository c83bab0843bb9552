// mvhr train: run a training stage from a YAML config (the config's `stage:` key picks it; 1 by default), or the
// stages of a pipeline config (`stages: [1, 2, 3]`) in a row (train/pipeline.h).
#include <filesystem>
#include <iostream>

#include "apps/args.h"
#include "apps/commands.h"
#include "train/config.h"
#include "train/pipeline.h"
#include "train/sharding.h"
#include "util/mpi.h"

namespace mvhr::cli {

namespace {

// One stage from its config tree; the exit status (130 when interrupted).
int run_stage(int stage, const ConfigTree& tree, bool resume, long long stop_after) {
  const train::StageOutcome r = train::stage_info(stage).run(tree, resume, stop_after);
  if (r.run.interrupted) {
    if (mpi::is_root())
      std::cout << "interrupted after step " << r.run.steps_done << "; resume with: mvhr train --config ... --resume\n";
    return 130;
  }
  if (mpi::is_root()) std::cout << r.summary;
  return 0;
}

// With --resume, finished stages are skipped and an unfinished one continues.
int run_pipeline(const ConfigTree& tree, std::span<const std::string> overrides, bool resume) {
  for (const train::ChainedStage& c : train::chain_pipeline(tree, overrides)) {
    const std::string& dir = c.resolved.run_dir;
    if (resume && std::filesystem::exists(dir + "/" + std::string(train::stage_info(c.stage).done_marker))) {
      if (mpi::is_root()) std::cout << "pipeline: stage " << c.stage << " already finished in " << dir << "\n";
      continue;
    }
    const bool continue_run = resume && std::filesystem::exists(dir + "/checkpoint.ckpt");
    if (mpi::is_root())
      std::cout << "pipeline: stage " << c.stage << (continue_run ? " (resumed)" : "") << " -> " << dir << "\n";
    const int rc = run_stage(c.stage, c.tree, continue_run, -1);
    if (rc != 0) return rc;
  }
  return 0;
}

}  // namespace

int cmd_train(std::span<const std::string> args) {
  ArgParser p("mvhr train",
              "Trains one stage of the method from a YAML config (configs/stage1.yaml, ...): seeded scene order,\n"
              "Adam with the schedule, checkpoints, a JSONL log of every loss term, validation on the val split,\n"
              "then the stage's evaluation on eval_split. Run folder: <train.out_dir>/<name>/. Ctrl-C writes a\n"
              "checkpoint; --resume continues exactly (same config, seed and thread count).\n"
              "A pipeline config (`stages: [1, 2, 3]` with a section or config path per stage, stage1: ...) runs\n"
              "the stages in a row, each starting from the previous one's checkpoint; overrides are stageK.key=value;\n"
              "--resume skips finished stages and continues an unfinished one.\n"
              "Data parallel: mpirun -np N mvhr train --config X.yaml (or srun -n N): each rank trains its shard of\n"
              "every global batch of N × train.batch_size scenes; rank 0 logs and writes the run folder.");
  p.required_option("config", "FILE", "YAML config: a stage's or a pipeline's")
      .flag("resume", "continue the run in its folder from its checkpoint")
      .option("stop-after", "N", "stop after N steps as Ctrl-C does (checkpoint, exit 130); for testing resume")
      .option("shards", "N",
              "data shards (default: one per MPI rank, 1 in one process); one process with --shards N draws the "
              "batches an N-rank job draws (mpirun -np N mvhr train ...: train.batch_size scenes per rank and step)")
      .overrides(
          "override a config key (dotted path), e.g. train.lr=3e-4 train.steps=2000; in a pipeline "
          "stageK.key=value, e.g. stage3.train.steps=2000");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  if (!a.has("config")) throw UsageError("--config FILE is required");
  if (a.has("shards")) {
    const long long n = a.get_int("shards");
    if (n < 1 || n > 4096) throw UsageError("--shards " + a.get("shards") + ": expected an integer in 1..4096");
    train::set_data_shards(int(n));
  }
  ConfigTree tree = load_config_file(a.get("config"));
  if (tree.root.IsMap() && tree.root["stages"]) {
    if (a.has("stop-after")) throw UsageError("--stop-after is for single-stage configs");
    return run_pipeline(tree, a.overrides(), a.flag("resume"));
  }
  apply_overrides(tree, a.overrides());
  const long long stop_after = a.has("stop-after") ? a.get_int("stop-after") : -1;
  return run_stage(train::stage_of(tree), tree, a.flag("resume"), stop_after);
}

}  // namespace mvhr::cli
