// The loop every training stage shares: seeded scene order (reshuffled each epoch), Adam with the schedule,
// gradient clipping, checkpoints every N steps and at the end (atomic), exact --resume (parameters, optimiser,
// step, data order and cursor, RNG states), a JSONL log line of every loss term, progress, Ctrl-C and
// non-finite-loss handling. A stage supplies the step (forward + backward) and optional validation.
// Data parallel (train/sharding.h): each rank steps the scenes of its shard, the gradients and loss terms are
// summed over the ranks in rank order every step, and every rank takes the same optimiser step; rank 0 logs,
// validates and writes the checkpoints.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "autodiff/checkpoint.h"
#include "autodiff/nn.h"
#include "autodiff/optim.h"
#include "train/options.h"
#include "train/run_dir.h"
#include "train/sharding.h"

namespace mvhr::train {

struct LoopResult {
  std::int64_t steps_done = 0;
  bool interrupted = false;
  std::map<std::string, double> last_losses;
  double seconds = 0;
};

// A stage's run folder, opened: <train.out_dir>/<name>/ with config.yaml (the resolved config and its hash) and
// provenance.json (seed, threads, {"task": task} plus `extra`).
struct StageRun {
  RunDir dir;
  std::string hash;  // of the resolved config
};
StageRun open_stage_run(const std::string& task, const TrainOptions& train, const std::string& name,
                        const std::string& resolved_yaml, bool resume, const nlohmann::json& extra);

// What every stage's result starts with: its run folder and how its loop ended.
struct RunOutcome {
  std::string run_dir;
  std::int64_t steps_done = 0;
  bool interrupted = false;
  double seconds = 0;
  void take(const RunDir& dir, const LoopResult& loop) {
    run_dir = dir.path();
    steps_done = loop.steps_done;
    interrupted = loop.interrupted;
    seconds = loop.seconds;
  }
};

class TrainLoop {
 public:
  // Loss terms by name; "loss" is the total that was backpropagated. The step function has filled the gradients
  // of the store's parameters (the loop clears them before calling it).
  using StepFn = std::function<std::map<std::string, double>(int scene_index, std::int64_t step)>;
  // Extra values for the log (e.g. validation metrics), called every val_every steps and at the end.
  using ValidateFn = std::function<nlohmann::json(std::int64_t step)>;

  // `trainable`: the parameters the optimiser updates (frozen ones are left out; their gradients are neither
  // reduced over the ranks nor clipped). Resume: loads <run>/checkpoint.ckpt and checks it was written with the
  // same config hash and data layout. `scene_costs` (one per scene, e.g. its persons): with several shards, lay
  // the scenes out by cost (balanced_layout) so that the ranks' shares of a step cost the same; empty: scene k in
  // shard k mod S. Only a stage any rank of which can read any scene may pass costs.
  TrainLoop(std::string task, const TrainOptions& options, RunDir& run, ad::ParameterStore<float>& store,
            std::vector<ad::Parameter<float>*> trainable, const std::string& config_hash, int num_scenes, bool resume,
            double clip_grad_norm, const std::vector<double>& scene_costs = {});

  // Runs to options.steps (or stop_after steps, as Ctrl-C does: checkpoint, interrupted = true).
  LoopResult run(const StepFn& step, const ValidateFn& validate = {}, int val_every = 0, std::int64_t stop_after = -1);

  std::int64_t step() const { return step_; }
  // The next n scene indices this process will ask the step function for, in order (the state is unchanged).
  std::vector<int> upcoming(std::size_t n) const;
  // For the stage's own sampling inside the step function: the RNG of the shard of the scene being stepped
  // (saved in checkpoints).
  std::mt19937_64& rng() { return streams_[current_].rng; }
  const Sharding& sharding() const { return sharding_; }
  // Collective in a job of several ranks (rank 0 writes; the others send it their shard's state and wait).
  void save_checkpoint();
  // Extra checkpoint metadata (e.g. "model_spec": the networks the checkpoint holds, checked by mvhr infer).
  void set_meta(const std::string& key, nlohmann::json value) { meta_[key] = std::move(value); }

 private:
  // One data shard's scene order and RNGs.
  struct Stream {
    int shard = 0;
    std::vector<int> scenes;  // the shard's scenes (indices into the training list)
    std::vector<std::int64_t> order;
    std::int64_t cursor = 0;
    std::mt19937_64 data_rng, rng;
  };
  static int next_scene(Stream& s);
  nlohmann::json stream_state(const Stream& s) const;
  void load_stream_state(Stream& s, const nlohmann::json& j, const std::string& where);
  // The gradients and the loss terms summed over the ranks; returns whether any rank was asked to stop (`stop`:
  // this one was).
  bool reduce_over_ranks(std::map<std::string, double>& losses, bool stop);

  std::string task_;
  TrainOptions o_;
  RunDir& run_;
  ad::ParameterStore<float>& store_;
  ad::Adam<float> adam_;
  ad::LrSchedule schedule_;
  std::string hash_;
  int num_scenes_;
  double clip_;
  std::int64_t step_ = 0;
  Sharding sharding_;
  std::vector<ad::Parameter<float>*> trainable_;
  std::string layout_;             // the data layout's kind (train/sharding.h)
  std::vector<float> flat_grads_;  // reduce_over_ranks' buffer, kept across steps
  double reduce_s_ = 0;            // time in reduce_over_ranks (most of it waiting for the slowest rank)
  double compute_s_ = 0;           // time in the step function (this process's scenes)
  std::vector<Stream> streams_;    // the owned shards'
  std::size_t current_ = 0;        // the stream of the scene being stepped
  nlohmann::json meta_ = nlohmann::json::object();
};

}  // namespace mvhr::train
