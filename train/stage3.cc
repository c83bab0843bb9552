#include "train/stage3.h"

#include <omp.h>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <memory>
#include <random>
#include <set>
#include <sstream>

#include <yaml-cpp/yaml.h>
#include <opencv2/imgproc.hpp>
#include <optional>
#include "autodiff/checkpoint.h"
#include "autodiff/ops.h"
#include "autodiff/optim.h"
#include "eval/alignment.h"
#include "eval/evaluate.h"
#include "geom/camera_io.h"
#include "geom/plane.h"
#include "geom/projection.h"
#include "geom/rotation.h"
#include "geom/triangulate.h"
#include "scene/exr.h"
#include "smpl/mesh_io.h"
#include "smpl/model_io.h"
#include "splat/ply.h"
#include "splat/rasterize.h"
#include "train/config.h"
#include "train/run_dir.h"
#include "train/stage2_model.h"
#include "train/trainer.h"
#include "util/atomic_file.h"
#include "util/log.h"
#include "util/memory.h"
#include "util/mpi.h"
#include "util/text.h"

#include "train/prepared_cache.h"
#include "train/stage3_eval.h"
#include "train/stage3_loss.h"
#include "train/stage3_scene.h"
#include "util/progress.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

std::string Stage3Options::validate() const {
  if (experimental.camera_corrections && loss.lambda_rgb <= 0)
    return config_violation("experimental.camera_corrections", true,
                            "the corrections learn from the photometric term: loss.lambda_rgb > 0 (it is " +
                                config_detail::compact_double(loss.lambda_rgb) + ")");
  return "";
}

namespace {
// Frees each buffer (a move from an empty one: a copy of an empty vector would keep the old capacity).
template <class... X>
void release(X&... x) {
  ((x = X()), ...);
}
}  // namespace

Stage3Result run_stage3(const Stage3Options& options, const std::string& resolved_yaml, bool resume,
                        std::int64_t stop_after) {
  prepare_stage(options.data, options.train.threads);
  Stage3Options o = options;
  o.model = stage_model_spec(options.model, 3, options.init_from);  // parts 1 and 2 from the stage-2 checkpoint
  StageRun opened = open_stage_run("stage3", o.train, o.name, resolved_yaml, resume, {{"init_from", o.init_from}});
  resume = opened.dir.resuming();  // a run without a checkpoint yet starts afresh
  RunDir& run = opened.dir;
  const std::string& hash = opened.hash;
  const smpl::SmplModelData body_data = smpl::load_smpl_model(o.data.body_model_path());
  const smpl::BodyModel<float> body(body_data);
  MVHR_LOG(INFO) << "stage3: loading " << o.data.dir;
  const std::vector<std::string> train_names = read_split(o.data.dir, "train", o.data.max_train_scenes);
  if (train_names.empty()) throw std::runtime_error(o.data.dir + "/splits.json: the train split is empty");
  // The scenes are read and reduced to what stage 3 keeps in chunks, so that the full bundles of only one chunk
  // are in memory at a time. The frozen stage-2 networks come from init_from, on resume too: the scenes' cached
  // tokens are computed with them before the loop restores the run's own checkpoint (which holds the same values).
  // With prepared.cache each prepared scene goes to the cache on disk (and is read back by the loop); scenes already
  // there are not prepared again. The ablation without the unified space (a scene per view) is held in memory.
  std::unique_ptr<Stage3Model> model;
  ad::Tapef tape;
  std::vector<Stage3Scene> scenes;
  const std::size_t N = train_names.size();
  std::vector<PreparedSummary> summaries(N);
  const bool cached = o.prepared.cache && o.ablation != Stage3Ablation::kNoUnified;
  std::unique_ptr<PreparedCache> cache;
  // Each rank prepares (and, in memory, holds) the scenes of its shard; the summaries of all come to every rank.
  const Sharding sharding = current_sharding(int(N), "stage3");
  std::vector<std::size_t> missing;         // indices into train_names: the scenes this rank prepares
  std::vector<std::size_t> others_missing;  // the ones other ranks prepare (cached)
  std::vector<int> local(N, -1);            // in memory: the position of a held scene in `scenes`
  if (cached) {
    cache = std::make_unique<PreparedCache>(o.prepared.dir.empty() ? o.train.out_dir + "/prepared" : o.prepared.dir,
                                            prepared_cache_key(o, train_names));
    std::size_t absent = 0;
    for (std::size_t k = 0; k < N; ++k)
      if (auto sm = cache->summary(train_names[k], sharding.owns_scene(int(k)))) {  // (the owner removes a bad one)
        summaries[k] = std::move(*sm);
      } else {
        ++absent;
        (sharding.owns_scene(int(k)) ? missing : others_missing).push_back(k);
      }
    MVHR_LOG(INFO) << "stage3: prepared scenes in " << cache->dir() << ": " << N - absent << " of " << N
                   << " read from the cache, " << absent << " to prepare"
                   << (sharding.ranks > 1 ? " (" + std::to_string(missing.size()) + " by rank 0)" : std::string());
  } else {
    for (std::size_t k = 0; k < N; ++k)
      if (sharding.owns_scene(int(k)) || o.ablation == Stage3Ablation::kNoUnified)  // (a scene per view: all)
        local[k] = int(missing.size()), missing.push_back(k);
  }
  auto make_model = [&](Index token_features, Index sample_features) {
    model = std::make_unique<Stage3Model>(o, token_features, sample_features);
    const ad::Checkpoint init = ad::Checkpoint::load(o.init_from);
    const ad::InitFromReport r = ad::init_from(init, model->base.store);
    MVHR_LOG(INFO) << "stage3: init_from " << o.init_from << ": " << r.loaded.size() << " tensors loaded, "
                   << r.new_in_model.size() << " new";
    check_checkpoint_parts(o.model, 2, r.new_in_model, o.init_from);
  };
  // Preparation runs in parallel across the scenes of a chunk, one scene per thread with its own tape (the frozen
  // networks are only read; their gradient buffers are allocated first so that no thread does). Inside the parallel
  // region every kernel runs on its thread alone (ad::parallel_for, and Eigen's products, stay serial there), so a
  // prepared scene does not depend on the thread count or on which thread made it.
  constexpr std::size_t kChunk = 64;
  std::vector<PreparedSummary> held;  // the summaries of the scenes held in memory, in their order
  std::optional<Progress> prep;
  if (!missing.empty())
    prep.emplace(o.ablation != Stage3Ablation::kNoUnified ? "stage3 preparing" : "stage3 preparing bundles",
                 std::int64_t(missing.size()));
  std::vector<ad::Tapef> tapes(std::size_t(std::max(1, omp_get_max_threads())));
  std::size_t done = 0;
  for (std::size_t b = 0; b < missing.size(); b += kChunk) {
    std::vector<std::string> chunk;
    for (std::size_t i = b; i < std::min(b + kChunk, missing.size()); ++i) chunk.push_back(train_names[missing[i]]);
    std::vector<Stage2Scene> raw =
        o.ablation != Stage3Ablation::kNoUnified
            ? load_scenes_parallel<Stage2Scene>(
                  o.data.dir, chunk,
                  [&](const std::string& dir) { return make_stage2_scene(o.model, o.data, dir, nullptr); })
            : load_view_scenes(o, chunk);
    const Index F = raw[0].s1.f.cols(), G = raw[0].samples.g.cols();
    if (!model) {
      make_model(F, G);
      for (ad::Parameter<float>* q : model->base.store.all())
        if (q->grad.shape() != q->value.shape()) q->grad = Tensorf(q->value.shape());
    }
    std::vector<Stage3Scene> made(raw.size());
    std::vector<PreparedSummary> sums(raw.size());
    std::vector<std::exception_ptr> errors(raw.size());
#pragma omp parallel for schedule(dynamic, 1) num_threads(int(tapes.size()))
    for (std::size_t i = 0; i < raw.size(); ++i) {
      try {
        omp_set_num_threads(1);  // this task's kernels serial, whatever team OpenMP gave the loop
        ad::Tapef& t = tapes[std::size_t(omp_get_thread_num())];
        Stage3Scene s = make_training_scene(o, std::move(raw[i]), model->base, t);
        raw[i] = Stage2Scene();
        if (!o.experimental.camera_corrections) {  // only the photometric term reads the images and the Gaussians
          for (ViewData& v : s.views) release(v.image, v.mask, v.valid, v.depth, v.geo, v.pose, v.app, v.orient);
          release(s.means, s.log_scales, s.quats, s.opacity_logits, s.sh);
        }
        release(s.inst.view_maps);   // the predicted instance maps are written for evaluated scenes only
        if (o.loss.lambda_seg <= 0)  // only the silhouette term reads the ground-truth instance maps
          for (ViewData& v : s.views) release(v.instances);
        sums[i] = summarise(s, o.model.sampling.tau_h);
        sums[i].token_features = int(F), sums[i].sample_features = int(G);
        keep_labelled_tokens(s);
        if (cached) cache->store(train_names[missing[b + i]], s, sums[i]);
        if (!cached) made[i] = std::move(s);
        if (o.ablation != Stage3Ablation::kNoUnified) {
#pragma omp critical(mvhr_stage3_progress)
          prep->update(std::int64_t(++done));
        }
      } catch (...) {
        errors[i] = std::current_exception();
      }
    }
    for (const std::exception_ptr& e : errors)  // the first failing scene in the order given
      if (e) std::rethrow_exception(e);
    for (std::size_t i = 0; i < raw.size(); ++i)
      if (cached) {
        summaries[missing[b + i]] = std::move(sums[i]);
      } else {
        scenes.push_back(std::move(made[i]));
        held.push_back(std::move(sums[i]));
      }
    if (o.ablation == Stage3Ablation::kNoUnified) prep->update(std::int64_t(b + chunk.size()));
  }
  if (prep) prep->finish();
  tapes.clear();
  if (cached) {
    mpi::barrier();  // every rank's scenes are in the cache
    for (std::size_t k : others_missing) {
      std::optional<PreparedSummary> sm = cache->summary(train_names[k]);
      if (!sm)
        throw std::runtime_error(cache->dir() + ": " + train_names[k] + " is missing after the rank of its shard (" +
                                 std::to_string(int(k) % sharding.shards) + ") prepared it; was it removed?");
      summaries[k] = std::move(*sm);
    }
  } else if (sharding.ranks == 1 || o.ablation == Stage3Ablation::kNoUnified) {
    summaries = std::move(held);
  } else {  // the other ranks' summaries, in the scenes' order
    nlohmann::json mine = nlohmann::json::array();
    for (std::size_t i = 0; i < held.size(); ++i) mine.push_back({missing[i], prepared_summary_json(held[i])});
    for (const std::string& t : mpi::allgather(mine.dump()))
      for (const nlohmann::json& e : nlohmann::json::parse(t))
        summaries[e.at(0).get<std::size_t>()] = prepared_summary_from_json(e.at(1));
  }
  for (const PreparedSummary& sm : summaries)  // every rank sees every summary: the same verdict on each
    if (sm.token_features != summaries[0].token_features || sm.sample_features != summaries[0].sample_features)
      throw std::runtime_error(o.data.dir + "/" + sm.name + ": " + std::to_string(sm.token_features) + " token and " +
                               std::to_string(sm.sample_features) + " sampled feature channels, " + summaries[0].name +
                               " " + std::to_string(summaries[0].token_features) + " and " +
                               std::to_string(summaries[0].sample_features) +
                               " (all training scenes need the same maps)");
  if (!model) make_model(summaries[0].token_features, summaries[0].sample_features);
  Stage3Model& m = *model;
  {  // how many tokens a person is pooled over: the 3D labels (training) vs the human tokens (h > τ_h)
    double labelled = 0, human = 0, persons = 0;
    for (const PreparedSummary& sm : summaries)
      labelled += sm.labelled_tokens, human += sm.human_tokens, persons += sm.persons;
    if (persons > 0)
      MVHR_LOG(INFO) << "stage3: " << labelled / persons << " labelled tokens per training person; " << human / persons
                     << " human tokens (h > tau_h) per person";
  }
  {  // the terms against ground-truth SMPL parameters need some training person that has them
    std::vector<std::string> need;
    for (const LossTermInfo& t : stage3_loss_terms(o.loss))
      if (t.needs == LossNeeds::kSmpl && t.weight > 0) need.push_back(t.weight_key);
    const bool any =
        std::any_of(summaries.begin(), summaries.end(), [](const PreparedSummary& sm) { return sm.has_smpl; });
    if (!need.empty() && !any) {
      std::string keys;
      for (const std::string& k : need) keys += (keys.empty() ? "" : ", ") + k;
      throw std::runtime_error(o.data.dir + ": " + keys +
                               " > 0 needs ground-truth SMPL parameters (\"smpl\" in gt/persons.json), which no "
                               "training person has; set the weight to 0 or use data with SMPL fits");
    }
  }
  // The frame's metric scale: 1 m is 1/s estimated units; the scale head starts there.
  double inv_s = 0;
  for (const PreparedSummary& sm : summaries) inv_s += sm.inv_frame_scale;
  inv_s /= double(summaries.size());
  if (!resume) m.set_initial_scale(inv_s, o.model.smpl_head.scale_eps);
  if (!resume && o.model.smpl_head.root == smpl::RootSource::kRegressed) {  // else it starts at the measurement
    // The root starts at the training bodies' mean orientation in the estimated frame (its up direction: the
    // backbone frame is the first camera's, y down), projected onto SO(3).
    Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
    for (const PreparedSummary& sm : summaries) sum += sm.root_sum;
    if (sum.norm() > 0) m.set_initial_root(geom::nearest_rotation(sum));
  }
  // The loop's scenes: held in memory, or read from the cache a few ahead of the loop.
  std::unique_ptr<StreamedScenes> streamed;
  if (cached)
    streamed = std::make_unique<StreamedScenes>(*cache, train_names,
                                                std::size_t(o.prepared.read_ahead + o.train.batch_size + 1));
  // Per-scene camera corrections (created before the loop so checkpoints and resume hold them).
  std::vector<ad::Parameter<float>*> corr(summaries.size(), nullptr);
  std::vector<ad::Parameter<float>*> trainable = m.base.store.with_prefix("pool_mlp.");
  for (ad::Parameter<float>* q : m.base.store.with_prefix("smpl_head.")) trainable.push_back(q);
  if (o.experimental.camera_corrections)
    for (std::size_t k = 0; k < summaries.size(); ++k)
      if (summaries[k].views > 1) {
        corr[k] =
            &m.base.store.create("camera_refine." + summaries[k].name, ad::Shape{Index(summaries[k].views) - 1, 6});
        trainable.push_back(corr[k]);
      }
  // A scene's step costs about as its persons do (pooling, the SMPL head and body, the losses are per person;
  // then, more weakly, as its labelled tokens). Read from the cache, any rank can step any scene: the shards are
  // balanced by persons, then by labelled tokens, so that no rank's share of a step waits for a heavier one. Held
  // in memory, a rank steps the scenes it prepared (k mod S).
  std::vector<double> costs;
  if (cached) {
    double most = 0;
    for (const PreparedSummary& sm : summaries) most = std::max(most, sm.labelled_tokens);
    for (const PreparedSummary& sm : summaries) costs.push_back(sm.persons + sm.labelled_tokens / (most + 1));
  }
  TrainLoop loop("stage3", o.train, run, m.base.store, trainable, hash, int(summaries.size()), resume, o.clip_grad_norm,
                 costs);
  loop.set_meta("model_spec", model_spec_json(o.model));
  auto scene_at = [&](int k) -> std::shared_ptr<const Stage3Scene> {
    if (!streamed) {
      const std::size_t at = sharding.ranks == 1 || o.ablation == Stage3Ablation::kNoUnified
                                 ? std::size_t(k)
                                 : std::size_t(local[std::size_t(k)]);
      return std::shared_ptr<const Stage3Scene>(std::shared_ptr<void>(), &scenes[at]);
    }
    return streamed->get(k);
  };
  auto step_fn = [&](int k, std::int64_t) {
    if (streamed) {  // this scene first (it must not be dropped before it is used), then the next ones
      std::vector<int> ahead = {k};
      for (int j : loop.upcoming(std::size_t(o.prepared.read_ahead))) ahead.push_back(j);
      streamed->read_ahead(ahead);
    }
    const std::shared_ptr<const Stage3Scene> sc = scene_at(k);
    tape.reset();
    const Varf c = corr[std::size_t(k)] ? tape.param(*corr[std::size_t(k)]) : Varf();
    StepLosses L = stage3_loss(tape, m, body, *sc, o, c);
    if (L.total.valid()) tape.backward(L.total);
    return L.values;
  };
  const LoopResult lr = loop.run(step_fn, {}, 0, stop_after);
  if (streamed)
    MVHR_LOG(INFO) << "stage3: " << streamed->reads() << " scene reads from the cache, at most "
                   << streamed->peak_resident() << " scenes in memory at once";
  Stage3Result res;
  res.take(run, lr);
  if (lr.interrupted) return res;
  // Training-time camera corrections against the ground truth of the training scenes (reported, not trained on).
  if (mpi::is_root()) {
    double ae0 = 0, ae1 = 0, te0 = 0, te1 = 0;
    int n = 0;
    for (std::size_t k = 0; k < summaries.size(); ++k) {
      if (!corr[k]) continue;
      if (!streamed && sharding.ranks > 1 && o.ablation != Stage3Ablation::kNoUnified && local[k] < 0)
        continue;  // held by another rank
      const std::shared_ptr<const Stage3Scene> sc = scene_at(int(k));
      if (sc->gt_cameras.size() != sc->views.size()) continue;
      std::vector<geom::Camera> est, fixed;
      for (std::size_t v = 0; v < sc->views.size(); ++v) {
        est.push_back(sc->views[v].camera);
        geom::Vector6d d = geom::Vector6d::Zero();
        if (v > 0)
          for (int a = 0; a < 6; ++a) d[a] = corr[k]->value[Index(v - 1) * 6 + a];
        fixed.push_back(geom::perturb_camera(est.back(), d));
      }
      const eval::CameraMetrics b = eval::camera_metrics(est, sc->gt_cameras, eval::align_cameras(est, sc->gt_cameras));
      const eval::CameraMetrics a =
          eval::camera_metrics(fixed, sc->gt_cameras, eval::align_cameras(fixed, sc->gt_cameras));
      ae0 += b.AE, ae1 += a.AE, te0 += b.sTE, te1 += a.sTE, ++n;
    }
    if (n > 0)
      MVHR_LOG(INFO) << "stage3: training-time camera corrections on " << n << " training scenes: AE " << ae0 / n
                     << " -> " << ae1 / n << " deg, s-TE " << te0 / n << " -> " << te1 / n << " m";
  }
  scenes.clear();
  streamed.reset();
  // Every rank runs its share of the evaluation's scenes; rank 0 scores them and writes the stage's record while
  // the others wait.
  evaluate_stage3(o, m, body, body_data, run, lr.steps_done, tape, res);
  mpi::barrier();
  return res;
}

}  // namespace mvhr::train
