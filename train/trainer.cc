#include "train/trainer.h"

#include <omp.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <numeric>
#include <optional>

#include "train/config.h"
#include "train/training.h"
#include "util/log.h"
#include "util/memory.h"
#include "util/mpi.h"
#include "util/progress.h"

namespace mvhr::train {

namespace {

// The scene after `cursor` in `order`; at the end of an epoch a fresh permutation of num_scenes drawn from rng.
int next_in_order(std::vector<std::int64_t>& order, std::int64_t& cursor, std::mt19937_64& rng, int num_scenes) {
  if (cursor >= std::int64_t(order.size())) {
    order.resize(std::size_t(num_scenes));
    std::iota(order.begin(), order.end(), 0);
    for (std::size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[rng() % i]);
    cursor = 0;
  }
  return int(order[std::size_t(cursor++)]);
}

// Resume needs the checkpoint and the config it was written with; `c`: the loaded checkpoint.
void check_resumable(const ad::Checkpoint& c, const std::string& ck, const std::string& hash, const RunDir& run) {
  const std::string written = c.meta.contains("config_hash") && c.meta["config_hash"].is_string()
                                  ? c.meta["config_hash"].get<std::string>()
                                  : std::string("?");
  if (written != hash)
    throw std::runtime_error(ck + ": was written with config hash " + written + ", this config hashes to " + hash +
                             " (see " + run.file("config.yaml") + "); resume needs the same config");
}

}  // namespace

StageRun open_stage_run(const std::string& task, const TrainOptions& train, const std::string& name,
                        const std::string& resolved_yaml, bool resume, const nlohmann::json& extra) {
  StageRun r{RunDir(train.out_dir + "/" + name, resume), fnv1a64_hex(resolved_yaml)};
  if (r.dir.resuming()) {  // before anything is written or loaded: config.yaml stays the one its checkpoint names
    const std::string ck = r.dir.checkpoint_path();
    check_resumable(ad::Checkpoint::load(ck), ck, r.hash, r.dir);
  }
  r.dir.write_config(resolved_yaml, r.hash);
  nlohmann::json prov = extra.is_object() ? extra : nlohmann::json::object();
  prov["task"] = task;
  r.dir.write_provenance(train.seed, omp_get_max_threads(), prov);
  return r;
}

TrainLoop::TrainLoop(std::string task, const TrainOptions& o, RunDir& run, ad::ParameterStore<float>& store,
                     std::vector<ad::Parameter<float>*> trainable, const std::string& hash, int num_scenes, bool resume,
                     double clip, const std::vector<double>& scene_costs)
    : task_(std::move(task)),
      o_(o),
      run_(run),
      store_(store),
      adam_(trainable, make_adam_options(o)),
      schedule_(make_schedule(o)),
      hash_(hash),
      num_scenes_(num_scenes),
      clip_(clip),
      trainable_(std::move(trainable)) {
  if (num_scenes < 1) throw std::invalid_argument(task_ + ": no training scenes");
  if (std::string e = schedule_.validate(); !e.empty()) throw ConfigError("train: " + e);
  if (!scene_costs.empty() && scene_costs.size() != std::size_t(num_scenes))
    throw std::invalid_argument(task_ + ": " + std::to_string(scene_costs.size()) + " scene costs for " +
                                std::to_string(num_scenes) + " scenes");
  sharding_ = current_sharding(num_scenes, task_);
  const ShardLayout layout = !scene_costs.empty() && sharding_.shards > 1
                                 ? balanced_layout(scene_costs, sharding_.shards)
                                 : modulo_layout(num_scenes, sharding_.shards);
  layout_ = layout.kind;
  // Shard 0's seeds are the single process's of old, so a run of one shard draws what it always drew. Shards that
  // share one order draw it from the same seed.
  for (int shard : sharding_.owned()) {
    Stream st;
    st.shard = shard;
    st.scenes = layout.scenes[std::size_t(shard)];
    const std::uint64_t order_seed = layout.shared_order ? 0 : std::uint64_t(shard);
    st.data_rng.seed(std::uint64_t(o.seed) * 0x9e3779b97f4a7c15ull + 11 + order_seed * 0xd1b54a32d192ed03ull);
    st.rng.seed(std::uint64_t(o.seed) * 104729 + 5 + std::uint64_t(shard) * 0x94d049bb133111ebull);
    streams_.push_back(std::move(st));
  }
  if (!resume) return;
  const std::string ck = run.checkpoint_path();
  if (!std::filesystem::exists(ck)) throw std::runtime_error(ck + ": no checkpoint to resume from");
  const ad::Checkpoint c = ad::Checkpoint::load(ck);
  check_resumable(c, ck, hash, run);
  ad::load_parameters_strict(c, store_);
  ad::load_optimizer(c, adam_);
  const ad::TrainerState st = ad::load_trainer_state(c);
  step_ = st.step;
  if (step_ > o.steps)
    throw std::runtime_error(ck + ": meta.trainer.step = " + std::to_string(step_) + " is beyond train.steps (" +
                             std::to_string(o.steps) + ") of the config it was written with");
  const int written_shards = st.extra.contains("data_shards") && st.extra["data_shards"].is_number_integer()
                                 ? st.extra["data_shards"].get<int>()
                                 : 1;
  if (written_shards != sharding_.shards)
    throw std::runtime_error(ck + ": was written by a run of " + std::to_string(written_shards) +
                             " data shard(s) (ranks), this one has " + std::to_string(sharding_.shards) +
                             "; resume it with the same rank count (mpirun -np " + std::to_string(written_shards) +
                             "), or with --shards " + std::to_string(written_shards) + " in one process");
  // (checkpoints of one shard, and those from before layouts were recorded, lay the scenes out modulo)
  const std::string written_layout = st.extra.contains("data_layout") && st.extra["data_layout"].is_string()
                                         ? st.extra["data_layout"].get<std::string>()
                                         : std::string("modulo");
  if (sharding_.shards > 1 && written_layout != layout_)
    throw std::runtime_error(ck + ": its " + std::to_string(written_shards) + " data shards lay the scenes out '" +
                             written_layout + "', this run lays them out '" + layout_ +
                             "' (a stage-3 run balances its shards by persons when it reads the prepared cache: "
                             "resume it with the same prepared.cache)");
  for (Stream& s : streams_) {
    nlohmann::json j;
    if (s.shard == 0) {
      for (const char* name : {"data", "stage"})
        if (!st.rng.count(name))
          throw std::runtime_error(ck + ": trainer state has no '" + std::string(name) + "' RNG");
      j = {{"data_rng", st.rng.at("data")},
           {"stage_rng", st.rng.at("stage")},
           {"order", st.data_order},
           {"cursor", st.data_cursor}};
    } else {
      const nlohmann::json& all = st.extra.contains("shards") ? st.extra["shards"] : nlohmann::json();
      if (!all.is_array() || all.size() < std::size_t(s.shard))
        throw std::runtime_error(ck + ": meta.trainer.extra.shards has no state for shard " + std::to_string(s.shard));
      j = all[std::size_t(s.shard - 1)];
    }
    load_stream_state(s, j, ck + ": shard " + std::to_string(s.shard));
  }
  run_.truncate_log(step_);
  MVHR_LOG(INFO) << "resumed " << run.path() << " at step " << step_;
}

nlohmann::json TrainLoop::stream_state(const Stream& s) const {
  return {{"shard", s.shard},
          {"data_rng", ad::rng_state(s.data_rng)},
          {"stage_rng", ad::rng_state(s.rng)},
          {"order", s.order},
          {"cursor", s.cursor}};
}

void TrainLoop::load_stream_state(Stream& s, const nlohmann::json& j, const std::string& where) {
  try {
    s.data_rng = ad::rng_from_state(j.at("data_rng").get<std::string>());
    s.rng = ad::rng_from_state(j.at("stage_rng").get<std::string>());
    s.order = j.at("order").get<std::vector<std::int64_t>>();
    s.cursor = j.at("cursor").get<std::int64_t>();
  } catch (const std::exception& e) {
    throw std::runtime_error(where + ": malformed trainer state: " + e.what());
  }
  for (std::int64_t k : s.order)
    if (k < 0 || k >= std::int64_t(s.scenes.size()))
      throw std::runtime_error(where + ": data order holds scene " + std::to_string(k) + " but the shard has " +
                               std::to_string(s.scenes.size()) + " training scenes");
  if (s.cursor < 0 || s.cursor > std::int64_t(s.order.size()))
    throw std::runtime_error(where + ": data cursor " + std::to_string(s.cursor) + " is outside its order");
}

void TrainLoop::save_checkpoint() {
  // Every shard's state, at rank 0 (each rank holds its own).
  std::vector<nlohmann::json> states;
  if (sharding_.ranks == 1) {
    for (const Stream& s : streams_) states.push_back(stream_state(s));
  } else {
    for (const std::string& t : mpi::gather(stream_state(streams_[0]).dump()))
      states.push_back(nlohmann::json::parse(t));
    // The ranks must hold the same parameters: they took the same steps from the same start.
    std::uint64_t h = 1469598103934665603ull;
    for (const ad::Parameter<float>* p : store_.all())
      for (float v : p->value.span()) {
        std::uint32_t b;
        std::memcpy(&b, &v, 4);
        h = (h ^ b) * 1099511628211ull;
      }
    const std::vector<std::string> hashes = mpi::allgather(std::to_string(h));
    for (std::size_t r = 1; r < hashes.size(); ++r)
      if (hashes[r] != hashes[0])
        throw std::logic_error(task_ + ": the parameters of rank " + std::to_string(r) +
                               " differ from rank 0's at step " + std::to_string(step_) + " (the ranks diverged)");
  }
  if (mpi::is_root()) {
    ad::Checkpoint c;
    ad::save_parameters(c, store_);
    ad::save_optimizer(c, adam_);
    c.meta["config_hash"] = hash_;
    c.meta["task"] = task_;
    for (const auto& [k, v] : meta_.items()) c.meta[k] = v;
    ad::TrainerState st;
    st.step = step_;
    const nlohmann::json& first = states.at(0);
    st.rng["data"] = first.at("data_rng").get<std::string>();
    st.rng["stage"] = first.at("stage_rng").get<std::string>();
    st.data_order = first.at("order").get<std::vector<std::int64_t>>();
    st.data_cursor = first.at("cursor").get<std::int64_t>();
    if (sharding_.shards > 1) {
      st.extra["data_shards"] = sharding_.shards;
      st.extra["data_layout"] = layout_;
      st.extra["shards"] = nlohmann::json::array();
      for (std::size_t k = 1; k < states.size(); ++k) st.extra["shards"].push_back(states[k]);
    }
    st.schedule = {{"kind", ad::to_string(schedule_.kind)},
                   {"base_lr", schedule_.base_lr},
                   {"warmup_steps", schedule_.warmup_steps},
                   {"total_steps", schedule_.total_steps}};
    ad::save_trainer_state(c, st);
    c.save(run_.checkpoint_path());
  }
  mpi::barrier();  // the checkpoint exists for every rank once this returns
}

int TrainLoop::next_scene(Stream& s) {
  return s.scenes[std::size_t(next_in_order(s.order, s.cursor, s.data_rng, int(s.scenes.size())))];
}

std::vector<int> TrainLoop::upcoming(std::size_t n) const {
  // In the loop's order: the streams after the one being stepped, then round again from the first.
  std::vector<Stream> copy = streams_;
  std::vector<int> out;
  for (std::size_t i = current_ + 1; i < copy.size() && out.size() < n; ++i) out.push_back(next_scene(copy[i]));
  while (out.size() < n)
    for (Stream& s : copy)
      if (out.size() < n) out.push_back(next_scene(s));
  return out;
}

bool TrainLoop::reduce_over_ranks(std::map<std::string, double>& losses, bool stop) {
  if (sharding_.ranks == 1) return stop;
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<float>& flat = flat_grads_;
  flat.clear();
  for (const ad::Parameter<float>* p : trainable_) {
    const auto g = p->grad.span();
    flat.insert(flat.end(), g.begin(), g.end());
  }
  mpi::sum_in_rank_order(std::span<float>(flat));
  std::size_t at = 0;
  for (ad::Parameter<float>* p : trainable_)
    for (float& g : p->grad.span()) g = flat[at++];
  // The loss terms by name (a rank may lack a term its scenes did not have) and the stop requests, gathered at every
  // rank and summed there in rank order: the same sums on every rank. JSON has no NaN or infinity: those travel as
  // text, so that the check after the reduction names the term.
  nlohmann::json mine = {{"stop", stop}, {"losses", nlohmann::json::object()}};
  for (const auto& [k, v] : losses)
    mine["losses"][k] = std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(std::to_string(v));
  std::map<std::string, double> sum;
  bool any_stop = false;
  for (const std::string& text : mpi::allgather(mine.dump())) {
    const nlohmann::json j = nlohmann::json::parse(text);  // (a temporary would end before the loop's body)
    any_stop = any_stop || j.at("stop").get<bool>();
    for (const auto& [k, v] : j.at("losses").items())
      sum[k] += v.is_string() ? std::stod(v.get<std::string>()) : v.get<double>();
  }
  losses = std::move(sum);
  reduce_s_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return any_stop;
}

LoopResult TrainLoop::run(const StepFn& step_fn, const ValidateFn& validate, int val_every, std::int64_t stop_after) {
  LoopResult res;
  StopSignal stop;
  ProgressOptions po;
  po.start_step = step_;
  Progress progress(task_, o_.steps, po);
  double loss_avg = 0, loss_weight = 0;
  std::string val_name;
  std::optional<double> val_value;
  const auto t0 = std::chrono::steady_clock::now();
  const std::int64_t first = step_;
  // One rank's Ctrl-C stops all at one step: the requests travel with each step's reduction (and, before the first
  // step, on their own), so every rank learns of them at the same step.
  bool stop_seen = sharding_.ranks > 1 ? mpi::max(stop.requested() ? 1.0 : 0.0) > 0 : false;
  while (step_ < o_.steps) {
    const bool stop_now =
        (sharding_.ranks > 1 ? stop_seen : stop.requested()) || (stop_after >= 0 && step_ >= stop_after);
    if (stop_now) {
      save_checkpoint();
      res.interrupted = true;
      if (mpi::is_root())
        MVHR_LOG(WARN) << task_ << ": interrupted at step " << step_ << "; checkpoint written to "
                       << run_.checkpoint_path() << "; continue with --resume";
      break;
    }
    // batch_size scenes per step from every shard: gradients accumulate over the scenes (and the ranks) and are
    // averaged, as the losses are.
    store_.zero_grad();
    std::map<std::string, double> losses;
    int scene = -1;
    const int global_batch = o_.batch_size * sharding_.shards;
    const auto c0 = std::chrono::steady_clock::now();
    for (int b = 0; b < o_.batch_size; ++b)
      for (current_ = 0; current_ < streams_.size(); ++current_) {
        scene = next_scene(streams_[current_]);
        for (const auto& [name, value] : step_fn(scene, step_)) losses[name] += value / global_batch;
      }
    current_ = 0;
    compute_s_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - c0).count();
    stop_seen = reduce_over_ranks(losses, stop.requested());
    if (global_batch > 1)
      for (ad::Parameter<float>* p : trainable_)
        for (float& g : p->grad.span()) g /= float(global_batch);
    for (const auto& [name, value] : losses)
      if (!std::isfinite(value))
        throw std::runtime_error(task_ + ": loss term '" + name + "' is " + std::to_string(value) + " at step " +
                                 std::to_string(step_) + "; stopped, " + run_.last_checkpoint_note());
    const double gnorm = clip_ > 0 ? ad::clip_grad_norm(trainable_, clip_) : 0.0;
    if (!std::isfinite(gnorm))
      throw std::runtime_error(task_ + ": gradient norm is not finite at step " + std::to_string(step_) +
                               "; stopped, " + run_.last_checkpoint_note());
    const double lr = schedule_.at(step_);
    adam_.step(lr);
    ++step_;
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (step_ % o_.log_every == 0 || step_ == o_.steps) {
      nlohmann::json rec = {{"step", step_},
                            {"lr", lr},
                            {"grad_norm", gnorm},
                            {"time_s", secs},
                            {"scenes_per_s", secs > 0 ? double(step_ - first) * global_batch / secs : 0.0},
                            {"scene", scene}};
      for (const auto& [name, value] : losses) rec[name] = value;
      run_.log(rec);
    }
    if (validate && val_every > 0 && step_ % val_every == 0 && step_ < o_.steps && mpi::is_root()) {
      nlohmann::json rec = {{"step", step_}, {"val", validate(step_)}};
      run_.log(rec);
      // The progress line shows the validation's first figure until the next one.
      for (const auto& [k, v] : rec["val"].items())
        if (v.is_number()) {
          val_name = "val_" + k;
          val_value = v.get<double>();
          break;
        }
    }
    // The progress line's loss is a moving average over about 50 steps (bias-corrected, so the first steps show
    // their own mean); log.jsonl keeps every step's own value.
    const double raw = losses.count("loss") ? losses.at("loss") : 0.0;
    loss_avg = 0.98 * loss_avg + 0.02 * raw;
    loss_weight = 0.98 * loss_weight + 0.02;
    std::vector<ProgressScalar> shown = {{"avg_loss", loss_avg / loss_weight}, {"lr", lr}};
    if (val_value) shown.push_back({val_name, *val_value});
    progress.update(step_, shown);
    if (o_.checkpoint_every > 0 && step_ % o_.checkpoint_every == 0) save_checkpoint();
    res.last_losses = std::move(losses);
  }
  progress.finish();
  {  // the peak memory of every rank, for the log (what a rank holds falls with the ranks), and the time each
     // spent in the steps' reductions: mostly waiting for the slowest rank, so it shows how even the shares are
    nlohmann::json rss = nlohmann::json::array(), wait = nlohmann::json::array(), work = nlohmann::json::array();
    for (const std::string& t : mpi::gather(nlohmann::json::array({peak_rss_mb(), reduce_s_, compute_s_}).dump())) {
      const nlohmann::json j = nlohmann::json::parse(t);
      rss.push_back(j[0]), wait.push_back(j[1]), work.push_back(j[2]);
    }
    if (mpi::is_root()) {
      nlohmann::json rec = {{"step", step_},
                            {"ranks", sharding_.ranks},
                            {"data_layout", layout_},
                            {"peak_rss_mb_per_rank", rss},
                            {"compute_s_per_rank", work}};
      if (sharding_.ranks > 1) rec["reduce_s_per_rank"] = wait;
      run_.log(rec);
    }
  }
  res.steps_done = step_;
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!res.interrupted) save_checkpoint();
  return res;
}

}  // namespace mvhr::train
