#include "train/stage2.h"
#include "train/stage2_model.h"

#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <numeric>
#include <random>
#include <set>

#include "autodiff/checkpoint.h"
#include "autodiff/ops.h"
#include "contrastive/association.h"
#include "contrastive/prototype_loss.h"
#include "eval/metrics.h"
#include "fusion/reproject.h"
#include "smpl/model_io.h"
#include "splat/rasterize.h"
#include "train/loop_scenes.h"
#include "train/run_dir.h"
#include "train/run_record.h"
#include "train/trainer.h"
#include "util/atomic_file.h"
#include "util/hungarian.h"
#include "util/log.h"
#include "util/mpi.h"
#include "util/text.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

static std::vector<const fusion::RowMatrixXf*> maps_of(const ViewData& v, const SamplingOptions& o,
                                                       const std::string& where) {
  std::vector<const fusion::RowMatrixXf*> m;
  if (o.use_pose) {
    if (v.pose.cols() == 0)
      throw std::runtime_error(where +
                               ": no pose.NNN channels but sampling.use_pose is true (set it false to leave "
                               "the pose maps out)");
    m.push_back(&v.pose);
  }
  if (o.use_app) {
    if (v.app.cols() == 0)
      throw std::runtime_error(where +
                               ": no app.NNN channels but sampling.use_app is true (set it false to leave "
                               "the appearance maps out)");
    m.push_back(&v.app);
  }
  if (o.use_geo) m.push_back(&v.geo);
  return m;
}

std::vector<std::int32_t> instance_pixels_of(const ViewData& v) {
  std::vector<std::int32_t> px;
  for (int i = 0; i < v.camera.height; ++i)
    for (int j = 0; j < v.camera.width; ++j)
      if (v.instances(i, j) > 0) px.push_back(i * v.camera.width + j);
  return px;
}

Stage2Scene make_stage2_scene(const ModelSpec& spec, const DataOptions& data, const std::string& dir,
                              const smpl::BodyModel<double>* model, double person_distance) {
  return make_stage2_scene(spec, load_scene_sample(dir, data, spec.fusion), model, person_distance);
}

Stage2Scene make_stage2_scene(const ModelSpec& spec, SceneSample sample, const smpl::BodyModel<double>* model,
                              double person_distance) {
  Stage2Scene c;
  const std::string dir = sample.dir;
  c.s1 = make_stage1_scene(std::move(sample));
  const SceneSample& s = c.s1.sample;
  std::vector<fusion::SampleView> views;
  for (const ViewData& v : s.views) {
    fusion::SampleView sv;
    sv.camera = v.camera;
    sv.width = v.feature_width;
    sv.height = v.feature_height;
    sv.depth = v.depth;
    sv.maps = maps_of(v, spec.sampling, dir + "/views/" + v.camera.name + "/backbone.exr");
    views.push_back(sv);
  }
  std::vector<std::int32_t> all(std::size_t(s.tokens.size()));
  std::iota(all.begin(), all.end(), 0);
  c.samples = fusion::sample_views(s.tokens.p, all, views, spec.sampling.epsilon);
  if (c.samples.g.cols() == 0)
    throw std::runtime_error(dir + ": sampling reads no maps (sampling.use_pose, use_app and use_geo are all false)");
  // 3D labels: the majority of the instance ids at the visible projections (0 votes count).
  c.labels3d.assign(all.size(), 0);
  std::vector<std::map<int, int>> votes(all.size());
  for (std::size_t k = 0; k < c.samples.size(); ++k) {
    const ViewData& v = s.views[std::size_t(c.samples.view[k])];
    const int j = std::min(v.camera.width - 1, int(c.samples.uv[k].x()));
    const int i = std::min(v.camera.height - 1, int(c.samples.uv[k].y()));
    ++votes[std::size_t(c.samples.token[k])][v.instances(i, j)];
  }
  for (std::size_t t = 0; t < all.size(); ++t) {
    int best = 0, count = -1;
    for (const auto& [id, n] : votes[t])
      if (n > count) best = id, count = n;
    c.labels3d[t] = best;
  }
  for (const ViewData& v : s.views) c.instance_pixels.push_back(instance_pixels_of(v));
  if (model) {
    const scene::SceneGroundTruth gt = scene::read_scene_ground_truth(dir);
    c.person3d = token_person_labels(s, gt, *model, person_distance);
  }
  return c;
}

std::vector<Stage2Scene> load_stage2_scenes(const ModelSpec& spec, const DataOptions& data, const std::string& split,
                                            int max, const smpl::BodyModel<double>* model, double person_distance) {
  return load_stage2_names(spec, data, read_split(data.dir, split, max), model, person_distance);
}

std::vector<Stage2Scene> load_stage2_names(const ModelSpec& spec, const DataOptions& data,
                                           const std::vector<std::string>& names, const smpl::BodyModel<double>* model,
                                           double person_distance) {
  return load_scenes_parallel<Stage2Scene>(data.dir, names, [&](const std::string& dir) {
    return make_stage2_scene(spec, data, dir, model, person_distance);
  });
}

Stage2Model::Stage2Model(const ModelSpec& model_spec, Index F, Index G, std::uint64_t seed) : spec(model_spec) {
  const ModelSpec& o = spec;
  head = fusion::GaussianHead<float>(store, "gaussian_head", F, o.head, o.fusion.sigma, seed);
  if (o.enhance) fuse = fusion::CrossModalFusion<float>(store, "fuse_mlp", F, G, o.cross_modal, seed + 1);
  auto mlp_spec = [](Index in, const EmbedOptions& e) {
    ad::MlpSpec s;
    s.dims.push_back(in);
    for (int h : e.hidden) s.dims.push_back(h);
    s.dims.push_back(e.dim);
    return s;
  };
  embed = ad::Mlp<float>(store, "embed_mlp", mlp_spec(F, o.embed), seed + 2);
  proj = ad::Mlp<float>(store, "proj_mlp", mlp_spec(G, o.projection), seed + 3);
}

Stage2Forward stage2_forward(ad::Tapef& tape, const Stage2Model& m, const Stage2Scene& c) {
  const ModelSpec& o = m.spec;
  Stage2Forward out;
  const Varf f = tape.constant(c.s1.f), p = tape.constant(c.s1.p);
  {  // H from the current head on the un-enhanced features (a decision, no gradient)
    auto guard = tape.no_grad();
    const fusion::GaussianParams<float> g0 = m.head.forward(tape, f, p);
    for (Index t = 0; t < c.s1.f.rows(); ++t)
      if (g0.human.value()[t] > o.sampling.tau_h) out.human.push_back(std::int32_t(t));
  }
  std::vector<char> is_human(std::size_t(c.s1.f.rows()), 0);
  for (std::int32_t t : out.human) is_human[std::size_t(t)] = 1;
  for (std::size_t k = 0; k < c.samples.size(); ++k)
    if (is_human[std::size_t(c.samples.token[k])]) out.samples.push_back(std::int32_t(k));
  Varf ft = f;
  if (o.enhance && !out.samples.empty()) {
    Tensorf gs(ad::Shape{Index(out.samples.size()), c.samples.g.cols()});
    std::vector<std::int32_t> tok;
    for (std::size_t k = 0; k < out.samples.size(); ++k) {
      std::copy_n(c.samples.g.row(out.samples[k]).data(), c.samples.g.cols(), gs.data() + Index(k) * gs.cols());
      tok.push_back(c.samples.token[std::size_t(out.samples[k])]);
    }
    ft = m.fuse.forward(tape, f, tape.constant_copy(gs.ref()), tok);
  }
  out.ft = ft;
  out.g = m.head.forward(tape, ft, p);
  out.e = ad::l2_normalize_rows(m.embed.forward(tape, ft));
  return out;
}

namespace {

struct Losses {
  Varf total;
  std::map<std::string, double> values;
};

Losses stage2_loss(ad::Tapef& tape, const Stage2Model& m, const Stage2Scene& c, const Stage2Options& o, double ramp,
                   std::mt19937_64& rng) {
  const Stage2Forward F = stage2_forward(tape, m, c);
  const fusion::GaussianParams<float>& g = F.g;
  const SceneSample& s = c.s1.sample;
  splat::RasterizeOptions ro, re;
  re.detach_geometry = true;  // embedding maps: gradients reach e only
  const float inv_views = 1.f / float(s.views.size());
  Varf l_rgb, l_mask;
  std::vector<Varf> pix_e;
  std::vector<std::int32_t> pix_label;
  std::vector<Varf> iv_terms;
  const Index D = F.e.shape()[1];
  for (std::size_t v = 0; v < s.views.size(); ++v) {
    const ViewData& vd = s.views[v];
    const Index HW = Index(vd.camera.width) * vd.camera.height;
    const Varf out = splat::rasterize<float>({g.means, g.log_scales, g.quats, g.opacity_logits, g.sh, g.human},
                                             vd.camera, Varf(), ro);
    const Varf flat = ad::reshape(out, ad::Shape{HW, 6});
    const float rgb_norm = vd.valid_fraction > 0 ? float(1.0 / (3.0 * double(HW) * vd.valid_fraction)) : 0.f;
    const Varf lr = ad::sum(ad::abs(ad::slice(flat, 1, 0, 3) - tape.constant(vd.image)) * tape.constant(vd.valid)) *
                    (rgb_norm * inv_views);
    const Varf lm = ad::bce(ad::slice(flat, 1, 3, 4), tape.constant(vd.mask)) * inv_views;
    l_rgb = l_rgb.valid() ? l_rgb + lr : lr;
    l_mask = l_mask.valid() ? l_mask + lm : lm;
    // Rendered embeddings at sampled instance pixels.
    const std::vector<std::int32_t>& px = c.instance_pixels[v];
    if (px.empty() || ramp <= 0) continue;
    std::vector<std::int32_t> pick;
    std::vector<std::int32_t> lab;
    for (int k = 0; k < o.loss.pixels_per_view; ++k) {
      const std::int32_t q = px[std::size_t(rng() % px.size())];
      pick.push_back(q);
      lab.push_back(vd.instances(q / vd.camera.width, q % vd.camera.width));
    }
    const Varf emap =
        splat::rasterize<float>({g.means, g.log_scales, g.quats, g.opacity_logits, g.sh, F.e}, vd.camera, Varf(), re);
    const Varf ev = ad::slice(ad::gather_rows(ad::reshape(emap, ad::Shape{HW, 3 + D + 2}), pick), 1, 3, 3 + D);
    if (Varf l = contrastive::prototype_contrastive_loss(ev, lab, o.loss.temperature); l.valid()) iv_terms.push_back(l);
    pix_e.push_back(ev);
    pix_label.insert(pix_label.end(), lab.begin(), lab.end());
  }
  Losses L;
  L.total = l_rgb + l_mask * float(o.loss.lambda_mask);
  L.values["rgb"] = l_rgb.item();
  L.values["mask"] = l_mask.item();
  const float w = float(ramp);
  if (!iv_terms.empty() && o.loss.lambda_iv > 0) {
    Varf iv = iv_terms[0];
    for (std::size_t k = 1; k < iv_terms.size(); ++k) iv = iv + iv_terms[k];
    iv = iv * (1.f / float(iv_terms.size()));
    L.total = L.total + iv * float(o.loss.lambda_iv * w);
    L.values["iv"] = iv.item();
  }
  if (!pix_e.empty() && o.loss.lambda_cv > 0)
    if (Varf cv = contrastive::prototype_contrastive_loss(ad::concat(std::span<const Varf>(pix_e), 0), pix_label,
                                                          o.loss.temperature);
        cv.valid()) {
      L.total = L.total + cv * float(o.loss.lambda_cv * w);
      L.values["cv"] = cv.item();
    }
  if (!F.human.empty() && o.loss.lambda_3d > 0 && ramp > 0) {
    std::vector<std::int32_t> lab;
    for (std::int32_t t : F.human) lab.push_back(c.labels3d[std::size_t(t)]);
    if (Varf l3 = contrastive::prototype_contrastive_loss(ad::gather_rows(F.e, F.human), lab, o.loss.temperature);
        l3.valid()) {
      L.total = L.total + l3 * float(o.loss.lambda_3d * w);
      L.values["3d"] = l3.item();
    }
  }
  if (!F.samples.empty() && o.loss.lambda_sem > 0 && ramp > 0) {
    Tensorf gs(ad::Shape{Index(F.samples.size()), c.samples.g.cols()});
    std::vector<std::int32_t> lab;
    for (std::size_t k = 0; k < F.samples.size(); ++k) {
      std::copy_n(c.samples.g.row(F.samples[k]).data(), c.samples.g.cols(), gs.data() + Index(k) * gs.cols());
      lab.push_back(c.labels3d[std::size_t(c.samples.token[std::size_t(F.samples[k])])]);
    }
    const Varf z = m.proj.forward(tape, tape.constant_copy(gs.ref()));
    if (Varf ls = contrastive::prototype_contrastive_loss(z, lab, o.loss.temperature); ls.valid()) {
      L.total = L.total + ls * float(o.loss.lambda_sem * w);
      L.values["sem"] = ls.item();
    }
  }
  L.values["loss"] = L.total.item();
  L.values["human_tokens"] = double(F.human.size());
  return L;
}

}  // namespace

std::map<std::string, double> stage2_step(ad::Tapef& tape, const Stage2Model& m, const Stage2Scene& scene,
                                          const Stage2Options& o, double ramp, std::mt19937_64& rng, bool backward) {
  tape.reset();
  Losses L = stage2_loss(tape, m, scene, o, ramp, rng);
  if (backward) tape.backward(L.total);
  return L.values;
}

namespace {

// ---- instances and association --------------------------------------------------------------------------------

double purity(const std::vector<std::int32_t>& labels, const std::vector<std::int32_t>& person3d) {
  std::map<int, std::map<int, int>> counts;
  for (std::size_t t = 0; t < labels.size(); ++t)
    if (labels[t] > 0) ++counts[labels[t]][person3d[t]];
  double agree = 0, total = 0;
  for (const auto& [cl, by] : counts) {
    int best = 0, n = 0;
    for (const auto& [p, k] : by) best = std::max(best, k), n += k;
    agree += best;
    total += n;
  }
  return total > 0 ? agree / total : 0.0;
}

// Baseline (a) "pose-aware ReID": per view and ground-truth mask a descriptor pooled from the pose.* maps;
// each view matched to the view with the most persons by Hungarian on cosine distance.
eval::ViewIdentities pose_reid(const Stage2Scene& c) {
  const SceneSample& s = c.s1.sample;
  std::vector<std::map<int, Eigen::VectorXf>> desc(s.views.size());
  for (std::size_t v = 0; v < s.views.size(); ++v) {
    const ViewData& vd = s.views[v];
    const fusion::RowMatrixXf& P = vd.pose.cols() ? vd.pose : vd.geo;
    for (int fi = 0; fi < vd.feature_height; ++fi)
      for (int fj = 0; fj < vd.feature_width; ++fj) {
        const int i = std::min(vd.camera.height - 1, int((fi + 0.5) * vd.camera.height / vd.feature_height));
        const int j = std::min(vd.camera.width - 1, int((fj + 0.5) * vd.camera.width / vd.feature_width));
        const int id = vd.instances(i, j);
        if (id == 0) continue;
        auto& d = desc[v][id];
        if (d.size() == 0) d = Eigen::VectorXf::Zero(P.cols());
        d += P.row(fi * vd.feature_width + fj).transpose();
      }
    for (auto& [id, d] : desc[v]) d = d.normalized();
  }
  std::size_t ref = 0;
  for (std::size_t v = 1; v < s.views.size(); ++v)
    if (desc[v].size() > desc[ref].size()) ref = v;
  eval::ViewIdentities ids;
  int next = 1000;
  for (std::size_t v = 0; v < s.views.size(); ++v) {
    auto& out = ids[s.views[v].camera.name];
    // Persons present in the gt mask of this view (including ones too small for a feature pixel: unmatched).
    std::set<int> present;
    for (Index i = 0; i < s.views[v].instances.size(); ++i)
      if (s.views[v].instances.data()[i] > 0) present.insert(s.views[v].instances.data()[i]);
    for (int id : present) out[id] = -1;
    if (v == ref) {
      for (const auto& [id, d] : desc[v]) out[id] = id;
      continue;
    }
    std::vector<int> a, b;
    for (const auto& [id, d] : desc[v]) a.push_back(id);
    for (const auto& [id, d] : desc[ref]) b.push_back(id);
    Eigen::MatrixXd cost(Index(a.size()), Index(b.size()));
    for (std::size_t i = 0; i < a.size(); ++i)
      for (std::size_t j = 0; j < b.size(); ++j)
        cost(Index(i), Index(j)) = 1.0 - double(desc[v].at(a[i]).dot(desc[ref].at(b[j])));
    const std::vector<int> match = a.empty() || b.empty() ? std::vector<int>(a.size(), -1) : hungarian(cost);
    for (std::size_t i = 0; i < a.size(); ++i) out[a[i]] = match[i] >= 0 ? b[std::size_t(match[i])] : next++;
  }
  return ids;
}

eval::ViewIdentities ids_from_maps(const Stage2Scene& c, const std::vector<scene::InstanceMap>& maps) {
  eval::ViewIdentities ids;
  for (std::size_t v = 0; v < maps.size(); ++v)
    ids[c.s1.sample.views[v].camera.name] = eval::identities_from_instances(c.s1.sample.views[v].instances, maps[v]);
  return ids;
}

eval::ViewDetections detections_in_maps(const Stage2Scene& c, const std::vector<scene::InstanceMap>& maps) {
  eval::ViewDetections d;
  for (std::size_t v = 0; v < maps.size(); ++v) d[c.s1.sample.views[v].camera.name] = eval::count_instances(maps[v]);
  return d;
}

// Baseline (b) "w/o SCL": per-view instance ids shuffled independently (a per-image segmenter), lifted onto the
// tokens at their visible projections, views linked by the tokens they share.
struct NoSclLinks {
  std::vector<std::map<int, int>> shuffle;   // per view: gt id → shuffled id
  std::vector<std::vector<int>> token_view;  // per token, per view: shuffled id seen (0 none)
  std::vector<std::map<int, int>> global;    // per view: shuffled id → global id
};

NoSclLinks no_scl_links(const Stage2Scene& c, std::uint64_t seed) {
  const SceneSample& s = c.s1.sample;
  const std::size_t V = s.views.size();
  std::mt19937_64 rng(seed);
  std::vector<std::map<int, int>> shuffle(V);  // gt id → shuffled id, per view
  for (std::size_t v = 0; v < V; ++v) {
    std::set<int> present;
    for (Index i = 0; i < s.views[v].instances.size(); ++i)
      if (s.views[v].instances.data()[i] > 0) present.insert(s.views[v].instances.data()[i]);
    std::vector<int> ids(present.begin(), present.end()), perm(ids.size());
    std::iota(perm.begin(), perm.end(), 1);
    for (std::size_t i = perm.size(); i > 1; --i) std::swap(perm[i - 1], perm[rng() % i]);
    for (std::size_t i = 0; i < ids.size(); ++i) shuffle[v][ids[i]] = perm[i] + int(100 * (v + 1));
  }
  std::vector<std::vector<int>> token_view(std::size_t(c.s1.f.rows()), std::vector<int>(V, 0));
  for (std::size_t k = 0; k < c.samples.size(); ++k) {
    const std::size_t v = std::size_t(c.samples.view[k]);
    const ViewData& vd = s.views[v];
    const int j = std::min(vd.camera.width - 1, int(c.samples.uv[k].x()));
    const int i = std::min(vd.camera.height - 1, int(c.samples.uv[k].y()));
    const int id = vd.instances(i, j);
    token_view[std::size_t(c.samples.token[k])][v] = id > 0 ? shuffle[v].at(id) : 0;
  }
  NoSclLinks r;
  r.global = contrastive::link_by_shared_tokens(token_view);
  r.shuffle = std::move(shuffle);
  r.token_view = std::move(token_view);
  return r;
}

eval::ViewIdentities no_scl(const Stage2Scene& c, std::uint64_t seed) {
  const SceneSample& s = c.s1.sample;
  const NoSclLinks l = no_scl_links(c, seed);
  eval::ViewIdentities out;
  for (std::size_t v = 0; v < s.views.size(); ++v)
    for (const auto& [gt, sh] : l.shuffle[v]) {
      const auto it = l.global[v].find(sh);
      out[s.views[v].camera.name][gt] = it != l.global[v].end() ? it->second : -1;
    }
  return out;
}

std::string pct(const std::optional<double>& v) { return table_cell(v, 1, 2); }

// purity exists only for the method that clusters embeddings (ours): null for the others.
nlohmann::json assoc_json(const AssociationResult& r, bool with_purity) {
  nlohmann::json j = {{"purity", with_purity ? nlohmann::json(r.purity) : nlohmann::json(nullptr)}};
  auto opt = [](const std::optional<double>& v) { return v ? nlohmann::json(*v) : nlohmann::json(nullptr); };
  j["AIDP"] = opt(r.AIDP);
  j["AIDR"] = opt(r.AIDR);
  j["AIDP_strict"] = opt(r.AIDP_strict);
  j["id_coverage"] = r.id_coverage ? nlohmann::json(*r.id_coverage) : nlohmann::json(nullptr);
  return j;
}

}  // namespace

std::vector<std::int32_t> no_scl_token_labels(const Stage2Scene& c, std::uint64_t seed) {
  const NoSclLinks l = no_scl_links(c, seed);
  return contrastive::vote_token_labels(l.token_view, l.global);
}

Stage2Result run_stage2(const Stage2Options& options, const std::string& resolved_yaml, bool resume,
                        std::int64_t stop_after) {
  prepare_stage(options.data, options.train.threads);  // bad data is reported before a run folder is made
  Stage2Options o = options;
  o.model = stage_model_spec(options.model, 2, options.init_from);  // part 1 from the stage-1 checkpoint
  StageRun opened = open_stage_run("stage2", o.train, o.name, resolved_yaml, resume, {{"init_from", o.init_from}});
  resume = opened.dir.resuming();  // a run without a checkpoint yet starts afresh
  RunDir& run = opened.dir;
  const std::string& hash = opened.hash;
  const smpl::BodyModel<double> body(smpl::load_smpl_model(o.data.body_model_path()));
  MVHR_LOG(INFO) << "stage2: loading " << o.data.dir;
  // Each rank loads the scenes of its shard.
  const std::vector<std::string> all_train = read_split(o.data.dir, "train", o.data.max_train_scenes);
  const ShardedNames mine = shard_names(all_train, current_sharding(int(all_train.size()), "stage2"));
  LoopScenes<Stage2Scene> train_scenes(
      "stage2", o.prepared, o.train.out_dir, o.prepared.cache ? loop_scenes_key(2, o.data, o.model, all_train) : "",
      o.data.dir, mine.names, [&](const std::string& dir) { return make_stage2_scene(o.model, o.data, dir, nullptr); },
      std::size_t(o.train.batch_size));
  const Index F = Index(train_scenes.summary(0).token_features), G = Index(train_scenes.summary(0).sample_features);
  for (std::size_t i = 0; i < train_scenes.size(); ++i)
    if (train_scenes.summary(i).token_features != F || train_scenes.summary(i).sample_features != G)
      throw std::runtime_error(o.data.dir + "/" + mine.names[i] + ": " +
                               std::to_string(train_scenes.summary(i).token_features) + " token and " +
                               std::to_string(train_scenes.summary(i).sample_features) + " sampled feature channels, " +
                               mine.names[0] + " " + std::to_string(F) + " and " + std::to_string(G) +
                               " (all training scenes need the same maps)");
  if (mpi::max(double(F)) != double(F) || mpi::max(double(G)) != double(G))
    throw std::runtime_error("stage2: the training scenes of " + mpi::rank_label() + " have " + std::to_string(F) +
                             " token and " + std::to_string(G) +
                             " sampled feature channels, another rank's more (all scenes need the same maps)");
  Stage2Model m(o.model, F, G, std::uint64_t(o.train.seed));
  if (!resume) {
    const ad::Checkpoint c = ad::Checkpoint::load(o.init_from);
    const ad::InitFromReport r = ad::init_from(c, m.store);
    MVHR_LOG(INFO) << "stage2: init_from " << o.init_from << ": " << r.loaded.size() << " tensors loaded, "
                   << r.new_in_model.size() << " new";
    check_checkpoint_parts(o.model, 1, r.new_in_model, o.init_from);
  }
  TrainLoop loop("stage2", o.train, run, m.store, m.store.all(), hash, int(all_train.size()), resume, o.clip_grad_norm);
  loop.set_meta("model_spec", model_spec_json(o.model));
  ad::Tapef tape;
  auto step_fn = [&](int k, std::int64_t step) {
    const double ramp = o.loss.ramp_steps > 0 ? std::min(1.0, double(step + 1) / o.loss.ramp_steps) : 1.0;
    return stage2_step(tape, m, *train_scenes.for_step(loop, k, mine.local), o, ramp, loop.rng(), true);
  };
  const LoopResult lr = loop.run(step_fn, {}, 0, stop_after);
  MVHR_LOG(INFO) << "stage2: " << train_scenes.reads_report();
  Stage2Result res;
  res.take(run, lr);
  if (lr.interrupted) return res;
  // Every rank evaluates every N-th scene of the split (scene k on rank k mod N) and writes its predictions; rank 0
  // gathers what each scene gave, pools it in the split's order and writes the stage's record while the others
  // wait. The baselines draw per scene (no_scl from a fixed seed), so the pooled figures are one process's.
  train_scenes.clear();  // the loop's scenes (and the cache reader) released before the evaluation
  const std::vector<std::string> eval_names = read_eval_split(o.data, o.eval_split);
  const RankShare share = rank_share(eval_names);
  nlohmann::json evaluated = nlohmann::json::array();
  for_scenes_in_chunks<Stage2Scene>(
      o.data.dir, share.names, 16,
      [&](const std::string& dir) { return make_stage2_scene(o.model, o.data, dir, &body, o.eval.distance); },
      [&](std::size_t i, const Stage2Scene& c) {
        const SceneInstances inst = scene_instances(tape, m, c, o.instances());
        nlohmann::json e = {{"k", share.index[i]},
                            {"name", c.s1.sample.name},
                            {"ours", ids_from_maps(c, inst.view_maps)},
                            {"ours_dets", detections_in_maps(c, inst.view_maps)},
                            {"reid", pose_reid(c)},
                            {"no_scl", no_scl(c, std::uint64_t(o.train.seed) + 17)},
                            {"labels", inst.labels},
                            {"person", c.person3d}};
        {  // bound of the rendering: the 3D labels (instance-mask majority) rendered the same way
          tape.reset();
          auto guard = tape.no_grad();
          const Stage2Forward F = stage2_forward(tape, m, c);
          const std::vector<scene::InstanceMap> maps =
              render_instance_maps(F.g, c.labels3d, c.s1.sample.views, o.instance_maps);
          e["oracle"] = ids_from_maps(c, maps);
          e["oracle_dets"] = detections_in_maps(c, maps);
        }
        const std::string pd = run.file("predictions/" + c.s1.sample.name);
        for (std::size_t v = 0; v < inst.view_maps.size(); ++v) {
          std::filesystem::create_directories(pd + "/views/" + c.s1.sample.views[v].camera.name);
          scene::write_instance_map(pd + "/views/" + c.s1.sample.views[v].camera.name + "/instances.png",
                                    inst.view_maps[v]);
        }
        evaluated.push_back(std::move(e));
      });
  const std::vector<nlohmann::json> per_scene = gather_by_scene(evaluated, eval_names.size());
  if (!mpi::is_root()) {
    mpi::barrier();
    return res;
  }
  eval::ViewIdentities ours, reid, noscl, oracle;
  eval::ViewDetections ours_dets, oracle_dets;  // instances per view (read for views without persons)
  std::vector<std::int32_t> all_labels, all_person;
  // Pooled over the split; only view pairs within one scene count (append_scene_identities).
  for (std::size_t k = 0; k < per_scene.size(); ++k) {
    const nlohmann::json& e = per_scene[k];
    const std::string name = e.at("name").get<std::string>();
    auto append = [&](eval::ViewIdentities& all, const char* key, eval::ViewDetections* all_dets = nullptr,
                      const char* dets_key = nullptr) {
      eval::append_scene_identities(all, name, int(k), e.at(key).get<eval::ViewIdentities>(), all_dets,
                                    dets_key ? e.at(dets_key).get<eval::ViewDetections>() : eval::ViewDetections{});
    };
    append(ours, "ours", &ours_dets, "ours_dets");
    append(reid, "reid");
    append(noscl, "no_scl");
    append(oracle, "oracle", &oracle_dets, "oracle_dets");
    // Purity per scene (cluster ids are per scene): offset them to keep scenes apart.
    const std::vector<std::int32_t> labels = e.at("labels").get<std::vector<std::int32_t>>();
    const std::vector<std::int32_t> person = e.at("person").get<std::vector<std::int32_t>>();
    const std::int32_t off = all_labels.empty() ? 0 : *std::max_element(all_labels.begin(), all_labels.end());
    for (std::size_t t = 0; t < labels.size(); ++t) {
      all_labels.push_back(labels[t] > 0 ? labels[t] + off : 0);
      all_person.push_back(person[t]);
    }
  }
  auto fill = [](const eval::ViewIdentities& ids, AssociationResult& r, const eval::ViewDetections& dets = {}) {
    const eval::AssociationMetrics a = eval::association_metrics(ids, dets);
    r.AIDP = a.AIDP;
    r.AIDR = a.AIDR;
    r.AIDP_strict = a.AIDP_strict;
    r.id_coverage = a.id_coverage;
  };
  fill(ours, res.ours, ours_dets);
  fill(reid, res.pose_reid);
  fill(noscl, res.no_scl);
  fill(oracle, res.oracle, oracle_dets);
  res.ours.purity = purity(all_labels, all_person);
  const nlohmann::json assoc = {
      {"methods",
       {{"ours", assoc_json(res.ours, true)},
        {"pose_reid", assoc_json(res.pose_reid, false)},
        {"no_scl", assoc_json(res.no_scl, false)},
        {"oracle_labels", assoc_json(res.oracle, false)}}},
      {"split", o.eval_split},
      {"scenes", eval_names.size()},
      {"provenance", {{"git_revision", git_revision()}, {"config_hash", hash}, {"steps", lr.steps_done}}}};
  write_file_atomic(run.file("association.json"), assoc.dump(1) + "\n");
  std::string table =
      "AIDP and AIDR as MvMHAT's MVIDP and MVIDR (per scene, averaged); AIDP strict: every person's view pair.\n\n"
      "| method | AIDP (%) | AIDR (%) | AIDP strict (%) | id_coverage (%) | purity (%) |\n|---|---|---|---|---|---|\n";
  auto row = [&](const char* name, const AssociationResult& r, bool with_purity) {
    table += std::string("| ") + name + " | " + pct(r.AIDP) + " | " + pct(r.AIDR) + " | " + pct(r.AIDP_strict) + " | " +
             pct(r.id_coverage ? std::optional<double>(100 * *r.id_coverage) : std::nullopt) + " | " +
             (with_purity ? pct(100 * r.purity) : std::string("–")) + " |\n";
  };
  row("ours (spatial contrastive embeddings)", res.ours, true);
  row("pose-aware ReID (pose.* descriptors, NN matching)", res.pose_reid, false);
  row("w/o SCL (shuffled per-view masks linked by tokens)", res.no_scl, false);
  row("bound: the 3D labels (mask majority per token) in place of the clusters", res.oracle, false);
  write_file_atomic(run.file("association.md"), table);
  write_stage_record(run, 2, o.name,
                     {{result::kAssociation, "association.json"},
                      {"association_md", "association.md"},
                      {result::kPredictions, "predictions"}});
  mpi::barrier();
  return res;
}

}  // namespace mvhr::train
