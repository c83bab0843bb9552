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
#include "eval/triangulate.h"
#include "geom/camera_io.h"
#include "geom/projection.h"
#include "geom/rotation.h"
#include "scene/exr.h"
#include "smpl/mesh_io.h"
#include "smpl/model_io.h"
#include "splat/ply.h"
#include "splat/rasterize.h"
#include "train/config.h"
#include "train/run_dir.h"
#include "train/run_record.h"
#include "train/stage2_model.h"
#include "train/trainer.h"
#include "util/atomic_file.h"
#include "util/log.h"
#include "util/memory.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

Stage2Options Stage3Options::stage2() const {
  Stage2Options o;
  o.init_from = init_from;
  o.data = data;
  o.fusion = fusion;
  o.head = head;
  o.sampling = sampling;
  o.enhance = enhance;
  o.cross_modal = cross_modal;
  o.embed = embed;
  o.projection = projection;
  o.cluster = cluster;
  o.instance_maps = instance_maps;
  o.train = train;
  o.eval = eval;
  return o;
}

namespace {

Tensorf copy_of(const ad::TensorRef<float>& r) {
  return Tensorf(r.shape(), std::span<const float>(r.data(), std::size_t(r.numel())));
}

// The w/o-SCL ablation's shuffles, as stage 2's baseline seeds them.
std::uint64_t no_scl_seed(const Stage3Options& o) { return std::uint64_t(o.train.seed) + 17; }

// One scene as stage 3 sees it: the frozen stage-2 outputs and the ground truth its losses read.
struct Stage3Scene {
  std::string name, dir;
  std::vector<ViewData> views;  // estimated cameras, images, instance masks
  Tensorf ft, p, h;             // [T, F] enhanced features (+ [T, G] mean samples: sampled_maps), [T, 3], [T, 1] h
  Tensorf orient;               // [T, 9] root_from_maps: each token's mean measured orientation (shared frame)
  std::vector<fusion::CentreSample> centres;  // centre_from_maps: the 2D body centres at the tokens' samples
  std::optional<Eigen::Vector3d> up;          // upright_roots: the ground plane's normal (estimated frame)
  // The decoded Gaussians (values), for photometric camera refinement.
  Tensorf means, log_scales, quats, opacity_logits, sh;
  std::vector<std::int32_t> labels3d;  // training persons: 3D labels (ground-truth person ids), 0 none
  int num_gt_labels = 0;               // max id in labels3d
  SceneInstances inst;                 // clusters ℓ and the predicted instance maps
  int num_clusters = 0;
  geom::Sim3 frame;                          // estimated → true world
  std::map<int, Eigen::MatrixX3d> joints;    // ground-truth person id → joints in the estimated frame
  std::map<int, Eigen::MatrixX3d> joints_w;  // … in the true world (m)
  std::map<std::string, std::map<int, std::vector<scene::Keypoint2d>>> keypoints2d;
  std::vector<geom::Camera> gt_cameras;
  std::vector<Eigen::Matrix3d> gt_root;  // ground-truth root rotations (true world), persons with SMPL
  std::map<int, Eigen::Matrix3d> root;   // ground-truth person id → root rotation in the estimated frame
  struct SmplTarget {
    std::vector<float> body_rot;  // [23 · 9] body joint rotations, row-major (frame-independent)
    std::vector<float> betas;
  };
  std::map<int, SmplTarget> smpl;  // ground-truth person id → SMPL parameters, persons with SMPL
};

// upright_roots: the scene's up direction in the estimated frame, the unit normal of the ground plane fitted to
// the tokens with h < 1/2 (RANSAC over fixed-seed triples, inliers within 0.01 frame units ≈ 5 cm at the default
// viewing distances, then least squares on the inliers), turned towards the cameras' centres. nullopt when fewer
// than 20 tokens qualify or the best plane holds fewer than a fifth of them.
std::optional<Eigen::Vector3d> ground_up(const Stage3Scene& s) {
  constexpr double kTol = 0.01;
  std::vector<Eigen::Vector3d> x;
  for (Index t = 0; t < s.h.numel(); ++t)
    if (s.h[t] < 0.5f) x.emplace_back(double(s.p[t * 3]), double(s.p[t * 3 + 1]), double(s.p[t * 3 + 2]));
  if (x.size() < 20) return std::nullopt;
  std::mt19937_64 rng(0x5eed);
  std::uniform_int_distribution<std::size_t> pick(0, x.size() - 1);
  Eigen::Vector3d best_n = Eigen::Vector3d::Zero();
  double best_d = 0;
  std::size_t best = 0;
  for (int it = 0; it < 300; ++it) {
    const Eigen::Vector3d& a = x[pick(rng)];
    const Eigen::Vector3d n = (x[pick(rng)] - a).cross(x[pick(rng)] - a);
    if (n.norm() < 1e-12) continue;
    const Eigen::Vector3d u = n.normalized();
    const double d = u.dot(a);
    std::size_t in = 0;
    for (const Eigen::Vector3d& q : x) in += std::abs(u.dot(q) - d) < kTol;
    if (in > best) best = in, best_n = u, best_d = d;
  }
  if (best * 5 < x.size()) return std::nullopt;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> in;
  for (const Eigen::Vector3d& q : x)
    if (std::abs(best_n.dot(q) - best_d) < kTol) in.push_back(q), mean += q;
  mean /= double(in.size());
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (const Eigen::Vector3d& q : in) C += (q - mean) * (q - mean).transpose();
  Eigen::Vector3d n = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(C).eigenvectors().col(0);
  double side = 0;
  for (const ViewData& v : s.views) side += n.dot(v.camera.center() - mean);
  return side < 0 ? Eigen::Vector3d(-n) : n;
}

// The smallest rotation taking R's column 1 (the body's up) to `up` (unit), applied on the left.
Eigen::Matrix3d upright(const Eigen::Matrix3d& R, const Eigen::Vector3d& up) {
  return Eigen::Quaterniond::FromTwoVectors(R.col(1), up).toRotationMatrix() * R;
}

// The frozen stage-2 outputs of a scene (instances included); no ground truth is read.
// instances "no_scl": the persons come from the shuffled-and-linked 2D masks instead of the clusters.
Stage3Scene make_stage3_scene(const Stage3Options& o, const Stage2Options& o2, Stage2Scene&& c, const Stage2Model& m,
                              ad::Tapef& tape) {
  Stage3Scene s;
  s.name = c.s1.sample.name;
  s.dir = c.s1.sample.dir;
  Stage2Forward F;
  if (o.instances == "no_scl") {
    const std::vector<std::int32_t> given = no_scl_token_labels(c, no_scl_seed(o));
    s.inst = scene_instances(tape, m, c, o2, &F, &given);
  } else {
    s.inst = scene_instances(tape, m, c, o2, &F);
  }
  for (std::int32_t l : s.inst.labels) s.num_clusters = std::max(s.num_clusters, int(l));
  s.ft = copy_of(F.ft.value());
  if (o.pooling.sampled_maps) {  // [f̃ | ḡ]: the sampled maps averaged over each token's visible views
    const Index T = s.ft.shape()[0], Fd = s.ft.shape()[1];
    const fusion::RowMatrixXf gm = fusion::mean_samples(c.samples, T, o2.cross_modal.delta);
    const Index G = gm.cols();
    Tensorf w(ad::Shape{T, Fd + G});
    for (Index t = 0; t < T; ++t) {
      std::copy_n(s.ft.data() + t * Fd, Fd, w.data() + t * (Fd + G));
      std::copy_n(gm.row(t).data(), G, w.data() + t * (Fd + G) + Fd);
    }
    s.ft = std::move(w);
  }
  // The views with one of the optional map groups, each an error naming its file when it lacks them.
  auto map_views = [&](fusion::RowMatrixXf ViewData::*maps, const std::string& needs) {
    std::vector<fusion::RotationView> views;
    for (const ViewData& v : c.s1.sample.views) {
      if ((v.*maps).rows() == 0)
        throw std::runtime_error(s.dir + "/views/" + v.camera.name + "/backbone.exr: " + needs);
      views.push_back({v.camera, v.feature_width, v.feature_height, &(v.*maps)});
    }
    return views;
  };
  if (o.smpl_head.root_from_maps) {  // each token's orientation from the orient.* maps of its visible views
    const fusion::RowMatrixXf r = fusion::mean_sampled_rotations(
        c.samples,
        map_views(&ViewData::orient,
                  "smpl_head.root_from_maps needs the channels orient.000..005 (a single-view "
                  "regressor's root orientation; mvhr synth: orient_maps)"),
        s.ft.shape()[0]);
    s.orient = Tensorf(ad::Shape{r.rows(), 9}, std::span<const float>(r.data(), std::size_t(r.size())));
  }
  if (o.smpl_head.centre_from_maps)  // the 2D body centres the centre.* maps give at each token's visible views
    s.centres = fusion::sampled_centres(
        c.samples,
        map_views(&ViewData::centre,
                  "smpl_head.centre_from_maps needs the channels centre.000..002 (a single-view "
                  "regressor's 2D body centres; mvhr synth: centre_maps)"),
        s.ft.shape()[0]);
  s.p = c.s1.p;
  s.h = Tensorf(ad::Shape{F.g.human.shape()[0], 1});
  for (Index t = 0; t < s.h.numel(); ++t) s.h[t] = F.g.human.value()[t];
  s.means = copy_of(F.g.means.value());
  s.log_scales = copy_of(F.g.log_scales.value());
  s.quats = copy_of(F.g.quats.value());
  s.opacity_logits = copy_of(F.g.opacity_logits.value());
  s.sh = copy_of(F.g.sh.value());
  tape.reset();
  s.labels3d = std::move(c.labels3d);
  for (std::int32_t l : s.labels3d) s.num_gt_labels = std::max(s.num_gt_labels, int(l));
  s.views = std::move(c.s1.sample.views);  // c is spent: its views (images included) move, not copy
  if (o.smpl_head.upright_roots) s.up = ground_up(s);
  return s;
}

// What the losses and the evaluation read: ground-truth joints (true world and estimated frame), 2D keypoints. The
// estimated frame is gt/frame.json's, or the camera alignment where that is absent or align_by_cameras asks for it.
void attach_ground_truth(Stage3Scene& s, const std::vector<scene::GtPerson>& persons,
                         const std::map<std::string, std::map<int, std::vector<scene::Keypoint2d>>>& keypoints2d,
                         const std::vector<geom::Camera>& gt_cameras, const std::optional<geom::Sim3>& frame,
                         bool align_by_cameras) {
  if (persons.empty()) throw std::runtime_error(s.dir + "/gt/persons.json: stage 3 needs ground-truth persons");
  s.keypoints2d = keypoints2d;
  s.gt_cameras = gt_cameras;
  if (frame && !align_by_cameras) {
    s.frame = *frame;
  } else {
    std::vector<geom::Camera> est;
    for (const ViewData& v : s.views) est.push_back(v.camera);
    s.frame = eval::align_cameras(est, gt_cameras).sim;
  }
  const geom::Sim3 inv = s.frame.inverse();
  for (const scene::GtPerson& q : persons) {
    if (q.joints3d.rows() != smpl::kNumJoints)
      throw std::runtime_error(s.dir + "/gt/persons.json: person " + std::to_string(q.id) + " has " +
                               std::to_string(q.joints3d.rows()) + " joints; stage 3 trains on smpl24");
    s.joints_w[q.id] = q.joints3d;
    if (q.smpl) {  // global_orient [3] and body_pose [69]: checked when gt/persons.json was read
      s.gt_root.push_back(geom::axis_angle_to_matrix(
          Eigen::Vector3d(q.smpl->global_orient[0], q.smpl->global_orient[1], q.smpl->global_orient[2])));
      s.root[q.id] = s.frame.R.transpose() * s.gt_root.back();
      Stage3Scene::SmplTarget& t = s.smpl[q.id];
      for (int j = 0; j + 1 < smpl::kNumJoints; ++j) {
        const Eigen::Matrix3d R = geom::axis_angle_to_matrix(
            Eigen::Vector3d(q.smpl->body_pose[std::size_t(3 * j)], q.smpl->body_pose[std::size_t(3 * j + 1)],
                            q.smpl->body_pose[std::size_t(3 * j + 2)]));
        for (int a = 0; a < 3; ++a)
          for (int b = 0; b < 3; ++b) t.body_rot.push_back(float(R(a, b)));
      }
      for (double b : q.smpl->betas) t.betas.push_back(float(b));
    }
    s.joints[q.id] = inv.apply_rows(q.joints3d);
  }
}

Stage3Scene make_training_scene(const Stage3Options& o, const Stage2Options& o2, Stage2Scene&& c, const Stage2Model& m,
                                ad::Tapef& tape) {
  const SceneSample& x = c.s1.sample;
  const auto persons = x.persons;
  const auto keypoints = x.keypoints2d;
  const auto gt_cameras = x.gt_cameras;
  const auto frame = x.frame;
  Stage3Scene s = make_stage3_scene(o, o2, std::move(c), m, tape);
  attach_ground_truth(s, persons, keypoints, gt_cameras, frame, o.loss.align_by_cameras);
  return s;
}

// The ablation without the unified 3D feature space: each view of each bundle as a scene of its own (its own
// lifted tokens, sampling and 3D labels from that view only).
std::vector<Stage2Scene> load_view_scenes(const Stage3Options& o, const Stage2Options& o2,
                                          const std::vector<std::string>& names) {
  std::vector<std::vector<Stage2Scene>> per =
      load_scenes_parallel<std::vector<Stage2Scene>>(o.data.dir, names, [&](const std::string& dir) {
        scene::SceneBundle b = scene::read_bundle(dir);
        std::vector<scene::BundleView> views = std::move(b.views);
        std::vector<Stage2Scene> out;
        for (std::size_t v = 0; v < views.size(); ++v) {
          scene::SceneBundle one = b;  // everything but the views (small)
          one.views = {std::move(views[v])};
          one.cameras = {b.cameras[v]};
          out.push_back(make_stage2_scene(o2, sample_from_bundle(one, dir, o.data, o.fusion), nullptr));
        }
        return out;
      });
  std::vector<Stage2Scene> flat;
  for (auto& v : per)
    for (Stage2Scene& c : v) flat.push_back(std::move(c));
  return flat;
}

// The networks: the frozen stage-2 model, pool_mlp and the SMPL head in one store, and the per-scene camera
// corrections ("camera_refine.<scene>", [V − 1, 6]: views 2..V; the first view is the frame).
struct Stage3Model {
  Stage2Model base;
  smpl::PersonPooling<float> pool;
  smpl::SmplHead<float> head;
  Stage3Model(const Stage3Options& o, const Stage2Options& o2, Index F, Index G) : base(o2, F, G) {
    if (o.smpl_head.upright_roots && !o.smpl_head.root_from_maps)
      throw std::runtime_error(
          "smpl_head.upright_roots: turns the measured roots, so it needs smpl_head.root_from_maps: true");
    const std::uint64_t seed = std::uint64_t(o.train.seed);
    pool = smpl::PersonPooling<float>(base.store, "pool_mlp", o.pooling.sampled_maps ? F + G : F, o.pooling, seed + 4);
    head = smpl::SmplHead<float>(base.store, "smpl_head", o.pooling.token_dim, o.smpl_head, seed + 5);
  }
  // The root rotation the pose head starts at (the other joints start at identity).
  void set_initial_root(const Eigen::Matrix3d& R) {
    ad::Parameter<float>& b = base.store.get("smpl_head.pose.bias");
    const geom::Vector6d x = geom::matrix_to_rot6d(R);
    for (int a = 0; a < 6; ++a) b.value[a] = float(x[a]);
  }
  // Sets the scale head's bias so the initial scale is s0.
  void set_initial_scale(double s0, double eps) {
    ad::Parameter<float>& b = base.store.get("smpl_head.scale.bias");
    const double x = std::max(1e-6, s0 - eps);
    b.value.fill(float(x > 20 ? x : std::log(std::expm1(x))));
  }
};

struct Persons {
  std::vector<int> ids;  // label of each predicted person (3D label id or cluster id)
  smpl::SmplHeadOutputs<float> out;
  smpl::BodyOutputs<float> body;
  bool empty() const { return ids.empty(); }
};

// root_from_maps: each listed person's measured orientation, the chordal mean of its tokens' orientations
// weighted as the pooling weights them (w = h^γ), [rows, 9] row-major; the identity for a person none of whose
// tokens has a measurement.
Tensorf measured_roots(const Stage3Scene& s, const std::vector<std::int32_t>& labels,
                       const std::vector<std::int32_t>& rows, double gamma, bool stand_upright) {
  if (s.orient.shape() != ad::Shape{Index(labels.size()), 9})
    throw std::logic_error("measured_roots: " + s.name + " has no token orientations for its " +
                           std::to_string(labels.size()) + " tokens");
  std::map<std::int32_t, Eigen::Matrix3d> sum;
  for (std::size_t t = 0; t < labels.size(); ++t) {
    if (labels[t] <= 0) continue;
    const double w = std::pow(double(s.h[Index(t)]), gamma);
    Eigen::Matrix3d& M = sum.try_emplace(labels[t], Eigen::Matrix3d::Zero()).first->second;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) M(a, b) += w * double(s.orient[Index(t) * 9 + 3 * a + b]);
  }
  const std::optional<Eigen::Vector3d> up = stand_upright ? s.up : std::nullopt;
  Tensorf out(ad::Shape{Index(rows.size()), 9});
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const auto it = sum.find(rows[k] + 1);
    Eigen::Matrix3d R = geom::nearest_rotation(it == sum.end() ? Eigen::Matrix3d::Zero() : it->second);
    if (up && it != sum.end()) R = upright(R, *up);
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) out[Index(k) * 9 + 3 * a + b] = float(R(a, b));
  }
  return out;
}

// centre_from_maps: persons 1..P's body centres, rows p − 1 of [P, 3], triangulated (DLT over the estimated
// cameras) from one 2D centre per view: the h^γ-weighted median, per image axis, of the centres read at the
// person's tokens' samples in that view (tokens at a person's edge may read a neighbour's value; the median keeps
// the majority). has[p − 1] = 0 (the row 0) for a person with a centre in fewer than two views or whose DLT fails.
Tensorf measured_centres(const Stage3Scene& s, const std::vector<std::int32_t>& labels, int P, double gamma,
                         std::vector<std::uint8_t>& has) {
  const std::size_t V = s.views.size();
  // per (person, view): (value, weight) lists for u and v
  std::vector<std::vector<std::vector<std::pair<double, double>>>> us(
      static_cast<std::size_t>(P), std::vector<std::vector<std::pair<double, double>>>(V)),
      vs = us;
  for (const fusion::CentreSample& c : s.centres) {
    if (c.token < 0 || std::size_t(c.token) >= labels.size() || std::size_t(c.view) >= V)
      throw std::logic_error("measured_centres: " + s.name + ": a centre sample outside the tokens or views");
    const std::int32_t l = labels[std::size_t(c.token)];
    if (l <= 0 || l > P) continue;
    const double w = std::pow(double(s.h[Index(c.token)]), gamma);
    if (!(w > 0)) continue;
    us[std::size_t(l - 1)][std::size_t(c.view)].push_back({c.pixel.x(), w});
    vs[std::size_t(l - 1)][std::size_t(c.view)].push_back({c.pixel.y(), w});
  }
  auto weighted_median = [](std::vector<std::pair<double, double>>& xs) {
    std::sort(xs.begin(), xs.end());
    double total = 0, acc = 0;
    for (const auto& x : xs) total += x.second;
    for (const auto& x : xs)
      if ((acc += x.second) >= 0.5 * total) return x.first;
    return xs.back().first;
  };
  std::vector<geom::Camera> cams;
  for (const ViewData& v : s.views) cams.push_back(v.camera);
  Tensorf out(ad::Shape{Index(P), 3});
  has.assign(std::size_t(P), 0);
  for (int p = 0; p < P; ++p) {
    std::vector<Eigen::Vector2d> px(V, Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN()));
    for (std::size_t v = 0; v < V; ++v)
      if (!us[std::size_t(p)][v].empty())
        px[v] = {weighted_median(us[std::size_t(p)][v]), weighted_median(vs[std::size_t(p)][v])};
    const std::optional<eval::TriangulatedPoint> X = eval::triangulate_point(cams, px);
    if (!X) continue;
    has[std::size_t(p)] = 1;
    for (int a = 0; a < 3; ++a) out[Index(p) * 3 + a] = float(X->point[a]);
  }
  return out;
}

Persons predict_persons(ad::Tapef& tape, const Stage3Model& m, const smpl::BodyModel<float>& body, const Stage3Scene& s,
                        const std::vector<std::int32_t>& labels, int P) {
  Persons r;
  if (P == 0) return r;
  const bool centred = m.head.options().centre_from_maps;
  std::vector<std::uint8_t> has_centre;
  std::optional<Varf> centres;
  if (centred) centres = tape.constant_copy(measured_centres(s, labels, P, m.pool.options().gamma, has_centre).ref());
  const smpl::PooledPersons<float> pooled =
      m.pool.forward(tape, tape.constant(s.ft), tape.constant(s.p), tape.constant(s.h), labels, P,
                     centres ? &*centres : nullptr, has_centre);
  const std::vector<std::int32_t> rows = pooled.valid_rows();
  if (rows.empty()) return r;
  for (std::int32_t q : rows) r.ids.push_back(q + 1);
  std::optional<Tensorf> frames;
  if (m.head.options().root_from_maps)
    frames = measured_roots(s, labels, rows, m.pool.options().gamma, m.head.options().upright_roots);
  r.out = m.head.forward(tape, ad::gather_rows(pooled.tokens, rows), ad::gather_rows(pooled.centroids, rows),
                         frames ? &*frames : nullptr);
  if (centred) {  // the pelvis, s·J_0(β) + transl, at the centre + offset: transl −= s·(j_0 + J_0,β β)
    const Index b = r.out.betas.shape()[1];
    Tensorf j0(ad::Shape{1, 3}), dirs(ad::Shape{b, 3});
    for (int a = 0; a < 3; ++a) {
      j0[a] = body.j_template[a];
      for (Index k = 0; k < b; ++k) dirs[k * 3 + a] = body.j_shapedirs[Index(a) * body.j_shapedirs.shape()[1] + k];
    }
    r.out.transl = r.out.transl - r.out.scale * (ad::matmul(r.out.betas, tape.constant_copy(dirs.ref())) +
                                                 tape.constant_copy(j0.ref()));
  }
  r.body = smpl::body_forward(body, r.out.body_inputs());
  return r;
}

// The camera correction of view v (an empty Var for the first view or when there is none).
Varf view_delta(const Varf& corr, std::size_t v) {
  if (v == 0 || !corr.valid()) return Varf();
  return ad::reshape(ad::slice(corr, 0, Index(v) - 1, Index(v)), ad::Shape{6});
}

// Photometric term: the scene's Gaussians rendered with the corrected cameras vs the images (valid pixels).
Varf photometric(ad::Tapef& tape, const Stage3Scene& s, const Varf& corr) {
  const splat::GaussianVars<float> g{tape.constant(s.means), tape.constant(s.log_scales),
                                     tape.constant(s.quats), tape.constant(s.opacity_logits),
                                     tape.constant(s.sh),    Varf()};
  Varf total;
  for (std::size_t v = 0; v < s.views.size(); ++v) {
    const ViewData& vd = s.views[v];
    const Varf out = splat::rasterize<float>(g, vd.camera, view_delta(corr, v));
    const Varf rgb = ad::reshape(ad::slice(out, 2, 0, 3), ad::Shape{Index(vd.camera.width) * vd.camera.height, 3});
    const Varf valid = tape.constant(vd.valid);
    const Varf l = ad::l1_loss(rgb * valid, tape.constant(vd.image) * valid);
    total = total.valid() ? total + l : l;
  }
  return total * (1.f / float(s.views.size()));
}

struct StepLosses {
  Varf total;
  std::map<std::string, double> values;
};

void add_term(StepLosses& L, const std::string& name, const Varf& term, double weight) {
  if (!term.valid() || weight <= 0) return;
  L.values[name] = double(term.value()[0]);
  const Varf w = term * float(weight);
  L.total = L.total.valid() ? L.total + w : w;
}

StepLosses stage3_loss(ad::Tapef& tape, const Stage3Model& m, const smpl::BodyModel<float>& body, const Stage3Scene& s,
                       const Stage3Options& o, const Varf& corr) {
  StepLosses L;
  const Persons pr = predict_persons(tape, m, body, s, s.labels3d, s.num_gt_labels);
  if (!pr.empty()) {
    const Index P = Index(pr.ids.size()), J = smpl::kNumJoints;
    const Varf joints = ad::reshape(pr.body.joints, ad::Shape{P * J, 3});
    // L_j3d: mean joint distance in the estimated frame, for persons with ground truth.
    std::vector<std::int32_t> rows;
    std::vector<float> tv;
    for (Index q = 0; q < P; ++q) {
      const auto it = s.joints.find(pr.ids[std::size_t(q)]);
      if (it == s.joints.end()) continue;
      for (Index j = 0; j < J; ++j) {
        rows.push_back(std::int32_t(q * J + j));
        for (int a = 0; a < 3; ++a) tv.push_back(float(it->second(j, a)));
      }
    }
    if (!rows.empty()) {
      const Tensorf t(ad::Shape{Index(rows.size()), 3}, std::span<const float>(tv));
      const Varf d = ad::gather_rows(joints, rows) - tape.constant_copy(t.ref());
      add_term(L, "j3d", ad::mean(ad::sqrt(ad::sum(ad::square(d), 1, true) + 1e-8f)), o.loss.lambda_j3d);
    }
    // The persons with ground-truth SMPL parameters, gathered once for the terms below.
    std::vector<std::int32_t> qs;
    std::vector<float> root9, root6, local, body_rot, betas;
    const Index B = pr.out.betas.shape()[1];
    for (Index q = 0; q < P; ++q) {
      const int id = pr.ids[std::size_t(q)];
      const auto jt = s.joints.find(id);
      const auto rt = s.root.find(id);
      const auto st = s.smpl.find(id);
      if (jt == s.joints.end() || rt == s.root.end() || st == s.smpl.end()) continue;
      qs.push_back(std::int32_t(q));
      const geom::Vector6d r6 = geom::matrix_to_rot6d(rt->second);
      for (int a = 0; a < 6; ++a) root6.push_back(float(r6[a]));
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) root9.push_back(float(rt->second(a, b)));
      for (Index j = 0; j < J; ++j)
        for (int a = 0; a < 3; ++a) local.push_back(float(jt->second(j, a) - jt->second(0, a)));
      body_rot.insert(body_rot.end(), st->second.body_rot.begin(), st->second.body_rot.end());
      for (Index k = 0; k < B; ++k)  // SMPL: betas past the stored ones are 0
        betas.push_back(k < Index(st->second.betas.size()) ? st->second.betas[std::size_t(k)] : 0.f);
    }
    const Index Q = Index(qs.size());
    // L_j3d_local: the predicted body pose, betas and scale posed with the ground-truth root orientation, joints
    // relative to the pelvis, vs the ground truth relative to its pelvis. Under L_j3d alone an uncertain root
    // pulls the limbs towards the body's centre (the pose that is least wrong whatever the facing); this term
    // gives the body pose its own signal.
    if (o.loss.lambda_j3d_local > 0 && Q > 0)
      add_term(L, "j3d_local",
               smpl::root_relative_joint_loss(body, ad::gather_rows(pr.out.pose6d, qs),
                                              ad::gather_rows(pr.out.betas, qs), ad::gather_rows(pr.out.scale, qs),
                                              Tensorf(ad::Shape{Q, 6}, std::span<const float>(root6)),
                                              Tensorf(ad::Shape{Q * J, 3}, std::span<const float>(local))),
               o.loss.lambda_j3d_local);
    // L_root: the root orientation itself. L_j3d reaches it only through the joints, whose errors under a wrong
    // facing have flat stretches (a curled body looks alike from every side); this term is a direct signal.
    if (o.loss.lambda_root > 0 && Q > 0)
      add_term(L, "root",
               smpl::root_orientation_loss(ad::gather_rows(pr.out.pose6d, qs),
                                           Tensorf(ad::Shape{Q, 9}, std::span<const float>(root9))),
               o.loss.lambda_root);
    // L_pose and L_shape: the body pose rotations and the betas against the ground-truth parameters, as
    // single-image regressors are trained (HMR, ROMP) where those exist: the articulation gets a signal per joint,
    // including what the joint positions do not show.
    if (o.loss.lambda_pose > 0 && Q > 0)
      add_term(L, "pose",
               smpl::body_pose_loss(ad::gather_rows(pr.out.pose6d, qs),
                                    Tensorf(ad::Shape{Q, 9 * (J - 1)}, std::span<const float>(body_rot))),
               o.loss.lambda_pose);
    if (o.loss.lambda_shape > 0 && Q > 0 && B > 0) {
      const Varf d = ad::gather_rows(pr.out.betas, qs) -
                     tape.constant_copy(Tensorf(ad::Shape{Q, B}, std::span<const float>(betas)).ref());
      add_term(L, "shape", ad::mean(ad::square(d)), o.loss.lambda_shape);
    }
    // L_j2d: visible ground-truth keypoints in every view, Huber on coordinates / image size.
    if (o.loss.lambda_j2d > 0) {
      Varf j2d;
      int nviews = 0;
      for (std::size_t v = 0; v < s.views.size(); ++v) {
        const geom::Camera& cam = s.views[v].camera;
        const auto kv = s.keypoints2d.find(cam.name);
        if (kv == s.keypoints2d.end()) continue;
        std::vector<std::int32_t> idx;
        std::vector<float> uv;
        const float S = float(std::max(cam.width, cam.height));
        for (Index q = 0; q < P; ++q) {
          const auto kp = kv->second.find(pr.ids[std::size_t(q)]);
          if (kp == kv->second.end()) continue;
          for (Index j = 0; j < J && j < Index(kp->second.size()); ++j) {
            const scene::Keypoint2d& k = kp->second[std::size_t(j)];
            if (!k.visible) continue;
            idx.push_back(std::int32_t(q * J + j));
            uv.push_back(float(k.u) / S);
            uv.push_back(float(k.v) / S);
          }
        }
        if (idx.empty()) continue;
        const Varf proj = geom::project_points<float>(joints, cam, view_delta(corr, v));
        const Varf pred = ad::slice(ad::gather_rows(proj, idx), 1, 0, 2) * (1.f / S);
        const Varf l =
            ad::huber_loss(
                pred, tape.constant_copy(Tensorf(ad::Shape{Index(idx.size()), 2}, std::span<const float>(uv)).ref()),
                float(o.loss.j2d_delta)) *
            float(1.0 / o.loss.j2d_delta);
        j2d = j2d.valid() ? j2d + l : l;
        ++nviews;
      }
      if (j2d.valid()) add_term(L, "j2d", j2d * (1.f / float(nviews)), o.loss.lambda_j2d);
    }
    // L_seg: posed vertices as isotropic Gaussians of radius seg_radius (metres → estimated units), one channel
    // per person, composited (others occlude); BCE against that person's instance mask.
    if (o.loss.lambda_seg > 0) {
      const Index V = body.num_vertices, N = P * V;
      const Varf means = ad::reshape(pr.body.vertices, ad::Shape{N, 3});
      Tensorf ls(ad::Shape{N, 3}), qt(ad::Shape{N, 4}), op(ad::Shape{N, 1}), sh(ad::Shape{N, 1, 3}),
          feat(ad::Shape{N, P});
      ls.fill(float(std::log(o.loss.seg_radius / s.frame.s)));
      op.fill(3.f);  // α ≈ 0.95
      for (Index n = 0; n < N; ++n) {
        qt[n * 4] = 1.f;
        feat[n * P + n / V] = 1.f;
      }
      const splat::GaussianVars<float> g{means,
                                         tape.constant_copy(ls.ref()),
                                         tape.constant_copy(qt.ref()),
                                         tape.constant_copy(op.ref()),
                                         tape.constant_copy(sh.ref()),
                                         tape.constant_copy(feat.ref())};
      Varf seg;
      for (std::size_t v = 0; v < s.views.size(); ++v) {
        const ViewData& vd = s.views[v];
        const Index HW = Index(vd.camera.width) * vd.camera.height;
        Tensorf target(ad::Shape{HW, P});  // row-major pixels (InstanceMap itself is column-major)
        for (int i = 0; i < vd.camera.height; ++i)
          for (int j = 0; j < vd.camera.width; ++j) {
            const int id = vd.instances(i, j);
            const Index q = Index(i) * vd.camera.width + j;
            for (Index k = 0; k < P; ++k) target[q * P + k] = id == pr.ids[std::size_t(k)] ? 1.f : 0.f;
          }
        const Varf out = splat::rasterize<float>(g, vd.camera, view_delta(corr, v));
        const Varf masks = ad::reshape(ad::slice(out, 2, 3, 3 + P), ad::Shape{HW, P});
        const Varf l = ad::bce(ad::clamp(masks, 1e-3f, 1.f - 1e-3f), tape.constant_copy(target.ref()));
        seg = seg.valid() ? seg + l : l;
      }
      add_term(L, "seg", seg * (1.f / float(s.views.size())), o.loss.lambda_seg);
    }
    add_term(L, "betas", ad::mean(ad::square(pr.out.betas)), o.loss.lambda_betas);
  }
  if (corr.valid() && o.refine.train && o.loss.lambda_rgb > 0)
    add_term(L, "rgb", photometric(tape, s, corr), o.loss.lambda_rgb);
  if (L.total.valid()) L.values["loss"] = double(L.total.value()[0]);
  return L;
}

// Test-time refinement of views 2..V from the photometric term only (reads nothing under gt/).
std::vector<geom::Camera> refine_cameras(const Stage3Scene& s, const Stage3Options& o) {
  std::vector<geom::Camera> cams;
  for (const ViewData& v : s.views) cams.push_back(v.camera);
  if (!o.refine.test_time || s.views.size() < 2 || o.refine.test_steps == 0) return cams;
  ad::ParameterStore<float> store;
  ad::Parameter<float>& corr = store.create("corr", ad::Shape{Index(s.views.size()) - 1, 6});
  ad::Adam<float> adam(store.all());
  ad::Tapef tape;
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < o.refine.test_steps; ++k) {
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > o.refine.test_seconds) break;
    tape.reset();
    store.zero_grad();
    const Varf c = tape.param(corr);
    tape.backward(photometric(tape, s, c));
    adam.step(o.refine.lr);
  }
  for (std::size_t v = 1; v < cams.size(); ++v) {
    geom::Vector6d d;
    for (int a = 0; a < 6; ++a) d[a] = corr.value[Index(v - 1) * 6 + a];
    cams[v] = geom::perturb_camera(cams[v], d);
  }
  return cams;
}

nlohmann::json smpl_json(const Persons& pr, Index q) {
  const Index J = smpl::kNumJoints;
  std::vector<double> go, bp, betas, tr;
  for (Index j = 0; j < J; ++j) {
    geom::Vector6d x;
    for (int a = 0; a < 6; ++a) x[a] = pr.out.pose6d.value()[q * J * 6 + j * 6 + a];
    const Eigen::Vector3d aa = geom::matrix_to_axis_angle(geom::rot6d_to_matrix(x));
    for (int a = 0; a < 3; ++a) (j == 0 ? go : bp).push_back(aa[a]);
  }
  const Index B = pr.out.betas.shape()[1];
  for (Index b = 0; b < B; ++b) betas.push_back(pr.out.betas.value()[q * B + b]);
  for (int a = 0; a < 3; ++a) tr.push_back(pr.out.transl.value()[q * 3 + a]);
  return {{"global_orient", go},
          {"body_pose", bp},
          {"betas", betas},
          {"transl", tr},
          {"scale", double(pr.out.scale.value()[q])}};
}

nlohmann::json joints_json(const Eigen::MatrixX3d& j) {
  nlohmann::json a = nlohmann::json::array();
  for (Index r = 0; r < j.rows(); ++r) a.push_back({j(r, 0), j(r, 1), j(r, 2)});
  return a;
}

// Baseline (a): DLT per joint over the estimated cameras of 2D detections, dropped where occluded (confidence
// below 1/2); joints seen in fewer than two views take the mean of the triangulated ones. The detections are the
// views' keypoints2d.json (`simulated` false: the instance id of a ground-truth person is its id) or the
// ground-truth keypoints with Gaussian noise of noise_px drawn here.
nlohmann::json triangulation_persons(const Stage3Scene& s, bool simulated, double noise_px, std::mt19937_64& rng) {
  std::normal_distribution<double> n01(0, 1);
  std::vector<geom::Camera> cams;
  for (const ViewData& v : s.views) cams.push_back(v.camera);
  nlohmann::json persons = nlohmann::json::array();
  for (const auto& [id, gtj] : s.joints) {
    const Index J = gtj.rows();
    std::vector<Eigen::MatrixX2d> kps;
    std::vector<Eigen::VectorXd> vis;
    for (const geom::Camera& c : cams) {
      Eigen::MatrixX2d k = Eigen::MatrixX2d::Zero(J, 2);
      Eigen::VectorXd w = Eigen::VectorXd::Zero(J);
      if (simulated) {
        const auto kv = s.keypoints2d.find(c.name);
        if (kv != s.keypoints2d.end()) {
          const auto kp = kv->second.find(id);
          if (kp != kv->second.end())
            for (Index j = 0; j < J && j < Index(kp->second.size()); ++j) {
              k(j, 0) = kp->second[std::size_t(j)].u + noise_px * n01(rng);
              k(j, 1) = kp->second[std::size_t(j)].v + noise_px * n01(rng);
              w[j] = kp->second[std::size_t(j)].visible ? 1 : 0;
            }
        }
      } else {
        const ViewData& vd = s.views[std::size_t(&c - cams.data())];
        if (!vd.detections)
          throw std::runtime_error(s.dir + "/views/" + c.name +
                                   "/keypoints2d.json: missing; baseline_keypoints: detections triangulates the "
                                   "views' 2D detections (baseline_keypoints: simulated draws them from gt/)");
        if (vd.detections->joint_set != "smpl24")
          throw std::runtime_error(s.dir + "/views/" + c.name + "/keypoints2d.json: \"joint_set\": \"" +
                                   vd.detections->joint_set + "\"; the triangulation's joints are smpl24");
        const auto kp = vd.detections->persons.find(id);
        if (kp != vd.detections->persons.end())
          for (Index j = 0; j < J && j < Index(kp->second.size()); ++j) {
            const scene::Detection2d& d = kp->second[std::size_t(j)];
            k(j, 0) = d.u, k(j, 1) = d.v, w[j] = d.confidence >= 0.5 ? 1 : 0;
          }
      }
      kps.push_back(k);
      vis.push_back(w);
    }
    const eval::TriangulatedJoints t = eval::triangulate_joints(cams, kps, vis);
    if (t.num_ok() < 2) continue;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (Index j = 0; j < J; ++j)
      if (t.ok[std::size_t(j)]) mean += t.points.row(j).transpose();
    mean /= t.num_ok();
    Eigen::MatrixX3d pts = t.points;
    for (Index j = 0; j < J; ++j)
      if (!t.ok[std::size_t(j)]) pts.row(j) = mean.transpose();
    persons.push_back({{"id", id}, {"joints3d", joints_json(pts)}});
  }
  return persons;
}

void write_predictions(const std::string& dir, const Stage3Scene& s, std::span<const geom::Camera> cams,
                       const nlohmann::json& persons, bool with_instances) {
  std::filesystem::create_directories(dir);
  nlohmann::json j = {
      {"scene", s.name}, {"joint_set", "smpl24"}, {"cameras", geom::cameras_to_json(cams)}, {"persons", persons}};
  if (with_instances) {
    nlohmann::json vi = nlohmann::json::object();
    for (std::size_t v = 0; v < s.views.size(); ++v) {
      const std::string rel = "views/" + s.views[v].camera.name + "/instances.png";
      std::filesystem::create_directories(dir + "/views/" + s.views[v].camera.name);
      scene::write_instance_map(dir + "/" + rel, s.inst.view_maps[v]);
      vi[s.views[v].camera.name] = rel;
    }
    j["view_instances"] = vi;
  }
  write_file_atomic(dir + "/predictions.json", j.dump(1) + "\n");
}

std::optional<double> num(const nlohmann::json& m, const char* key) {
  if (!m.contains(key) || !m[key].is_number()) return std::nullopt;
  return m[key].get<double>();
}

std::string cell(const std::optional<double>& v, double scale = 1, int digits = 1) {
  if (!v) return "–";
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(digits);
  os << *v * scale;
  return os.str();
}

// A predicted person in plain values (the tape is reset between scenes).
struct PersonOut {
  int id = 0;
  nlohmann::json smpl;
  Eigen::MatrixX3d joints, vertices;  // estimated frame
};

std::vector<PersonOut> persons_out(const Persons& pr, Index num_vertices) {
  std::vector<PersonOut> out;
  const Index J = smpl::kNumJoints;
  for (std::size_t q = 0; q < pr.ids.size(); ++q) {
    PersonOut p;
    p.id = pr.ids[q];
    p.smpl = smpl_json(pr, Index(q));
    p.joints.resize(J, 3);
    p.vertices.resize(num_vertices, 3);
    for (Index r = 0; r < J; ++r)
      for (int a = 0; a < 3; ++a) p.joints(r, a) = pr.body.joints.value()[Index(q) * J * 3 + r * 3 + a];
    for (Index r = 0; r < num_vertices; ++r)
      for (int a = 0; a < 3; ++a) p.vertices(r, a) = pr.body.vertices.value()[Index(q) * num_vertices * 3 + r * 3 + a];
    out.push_back(std::move(p));
  }
  return out;
}

nlohmann::json persons_json(const std::vector<PersonOut>& ps) {
  nlohmann::json a = nlohmann::json::array();
  for (const PersonOut& p : ps) a.push_back({{"id", p.id}, {"smpl", p.smpl}, {"joints3d", joints_json(p.joints)}});
  return a;
}

// person_fit: the views' detections a person is fitted to. In each view, the person's region is where the
// instance map `maps[v]` holds its label (the predicted maps of the clusters), and its detection the one of the
// instances.png region covering most of it; with maps = nullptr (the association oracle, persons by the 3D labels),
// the detection of the instance id equal to the label. Throws std::runtime_error naming the file when a view has no
// keypoints2d.json.
std::vector<JointObservation> person_observations(const Stage3Scene& s, const std::vector<scene::InstanceMap>* maps,
                                                  int label) {
  std::vector<JointObservation> obs;
  for (std::size_t v = 0; v < s.views.size(); ++v) {
    const ViewData& vd = s.views[v];
    if (!vd.detections)
      throw std::runtime_error(s.dir + "/views/" + vd.camera.name +
                               "/keypoints2d.json: missing; person_fit needs the 2D keypoint detections of every "
                               "view (mvhr synth writes them since synth.detections; person_fit.enabled: false runs "
                               "without them)");
    if (vd.detections->joint_set != "smpl24")
      throw std::runtime_error(s.dir + "/views/" + vd.camera.name + "/keypoints2d.json: \"joint_set\": \"" +
                               vd.detections->joint_set + "\"; person_fit fits the body's joints, expected smpl24");
    int id = label;
    if (maps) {
      const scene::InstanceMap& mp = (*maps)[v];
      if (mp.rows() != vd.instances.rows() || mp.cols() != vd.instances.cols())
        throw std::logic_error("person_observations: " + s.name + ": instance maps of different sizes");
      std::map<int, std::int64_t> cover;
      for (Eigen::Index k = 0; k < mp.size(); ++k)
        if (mp.data()[k] == label && vd.instances.data()[k] > 0) ++cover[vd.instances.data()[k]];
      id = 0;
      std::int64_t best = 0;
      for (const auto& [i, n] : cover)
        if (n > best) best = n, id = i;
    }
    const auto it = vd.detections->persons.find(id);
    if (id <= 0 || it == vd.detections->persons.end()) continue;
    for (std::size_t j = 0; j < it->second.size() && Index(j) < smpl::kNumJoints; ++j) {
      const scene::Detection2d& d = it->second[j];
      if (d.confidence > 0) obs.push_back({int(v), int(j), Eigen::Vector2d(d.u, d.v), d.confidence});
    }
  }
  return obs;
}

// Moves a predicted person by a correction about its pelvis: joints, vertices and the SMPL parameters (the root
// turned, the scale multiplied, the translation so that the pelvis lands where the correction takes it).
void apply_correction(PersonOut& p, const BodyCorrection& c) {
  const Eigen::Vector3d pelvis = p.joints.row(0).transpose();
  const double scale = p.smpl["scale"].get<double>();
  Eigen::Vector3d transl, go;
  for (int a = 0; a < 3; ++a)
    transl[a] = p.smpl["transl"][std::size_t(a)].get<double>(),
    go[a] = p.smpl["global_orient"][std::size_t(a)].get<double>();
  const Eigen::Vector3d j0 = (pelvis - transl) / scale;  // the rest pelvis, s·J_0(β) + transl = pelvis
  const double scale2 = scale * std::exp(c.log_scale);
  const Eigen::Vector3d transl2 = c.apply(pelvis) - scale2 * j0;
  const Eigen::Vector3d go2 = geom::matrix_to_axis_angle(c.R * geom::axis_angle_to_matrix(go));
  p.joints = c.apply(p.joints);
  p.vertices = c.apply(p.vertices);
  p.smpl["scale"] = scale2;
  p.smpl["transl"] = {transl2.x(), transl2.y(), transl2.z()};
  p.smpl["global_orient"] = {go2.x(), go2.y(), go2.z()};
}

// person_fit over a scene's predicted persons (labels as in person_observations), through `cameras`.
void fit_persons(std::vector<PersonOut>& persons, const Stage3Scene& s, std::span<const geom::Camera> cameras,
                 const std::vector<scene::InstanceMap>* maps, const PersonFitOptions& o) {
  for (PersonOut& p : persons) {
    const std::vector<JointObservation> obs = person_observations(s, maps, p.id);
    const BodyCorrection c = fit_person(p.joints, p.joints.row(0).transpose(), cameras, obs, o);
    if (c.fitted) apply_correction(p, c);
  }
}

// One scene through the feed-forward pipeline, timed per stage (the bundle is already read).
struct InferredScene {
  Stage3Scene scene;
  std::vector<PersonOut> persons;               // after person_fit (when on)
  std::vector<PersonOut> feed_forward_persons;  // before it
  std::vector<geom::Camera> cameras;            // refined (or the backbone's when refinement is off)
  nlohmann::json timing;
};

// Reconstruction (lifting, aggregation, sampling, the first decode) of a bundle, with its time in seconds (the
// registration of the views, when on, included: infer_scene moves it to refinement).
std::pair<Stage2Scene, double> reconstruct(const Stage3Options& o, const Stage2Options& o2,
                                           const scene::SceneBundle& bundle, const std::string& dir) {
  const auto t0 = std::chrono::steady_clock::now();
  Stage2Scene c = make_stage2_scene(o2, sample_from_bundle(bundle, dir, o.data, o.fusion), nullptr);
  return {std::move(c), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()};
}

// The rest of feed-forward inference on a reconstructed scene (`reconstruction_s`: the time reconstruct took).
InferredScene infer_scene(const Stage3Model& m, const smpl::BodyModel<float>& body, const Stage3Options& o,
                          const Stage2Options& o2, Stage2Scene c, double reconstruction_s, ad::Tapef& tape) {
  using clock = std::chrono::steady_clock;
  auto secs = [](clock::time_point a, clock::time_point b) { return std::chrono::duration<double>(b - a).count(); };
  InferredScene r;
  // Registering the views (fusion.registration) refines the cameras: timed as refinement, not reconstruction.
  const double registration_s = c.s1.sample.registration.seconds;
  reconstruction_s -= registration_s;
  const auto t1 = clock::now();
  r.scene = make_stage3_scene(o, o2, std::move(c), m.base, tape);
  const auto t2 = clock::now();
  {
    tape.reset();
    auto guard = tape.no_grad();
    const Persons pr = predict_persons(tape, m, body, r.scene, r.scene.inst.labels, r.scene.num_clusters);
    r.persons = persons_out(pr, body.num_vertices);
    tape.reset();
  }
  const auto t3 = clock::now();
  r.cameras = refine_cameras(r.scene, o);
  r.feed_forward_persons = r.persons;
  if (o.person_fit.enabled) fit_persons(r.persons, r.scene, r.cameras, &r.scene.inst.view_maps, o.person_fit);
  const auto t4 = clock::now();
  // make_stage3_scene holds the second decode (with the enhanced features) and the instances: it is counted as
  // segmentation; lifting, aggregation, sampling and the first decode are reconstruction.
  Index human = 0;
  for (Index t = 0; t < r.scene.h.numel(); ++t) human += r.scene.h[t] > float(o2.sampling.tau_h);
  r.timing = {{"views", r.scene.views.size()},
              {"tokens", r.scene.h.numel()},
              {"human_tokens", human},
              {"stages_s",
               {{"reconstruction", reconstruction_s},
                {"segmentation", secs(t1, t2)},
                {"regression", secs(t2, t3)},
                {"refinement", registration_s + secs(t3, t4)}}},
              {"total_s", reconstruction_s + registration_s + secs(t1, t4)},
              {"peak_rss_mb", peak_rss_mb()}};
  return r;
}

// Every file of a scene's prediction folder: predictions.json, instance maps, meshes (OBJ), Gaussians (PLY),
// overlays (PNG) and timing.json.
void write_inferred(const std::string& dir, const InferredScene& r, const scene::SceneBundle& bundle,
                    const smpl::SmplModelData& body) {
  write_predictions(dir, r.scene, r.cameras, persons_json(r.persons), true);
  std::filesystem::create_directories(dir + "/meshes");
  for (const PersonOut& p : r.persons) {
    const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> v = p.vertices;
    smpl::write_obj(dir + "/meshes/person_" + std::to_string(p.id) + ".obj",
                    std::span<const double>(v.data(), std::size_t(v.size())), body.faces);
  }
  splat::GaussianCloud cloud;
  cloud.means = r.scene.means;
  cloud.log_scales = r.scene.log_scales;
  cloud.quats = r.scene.quats;
  cloud.opacity_logits =
      Tensorf(ad::Shape{r.scene.opacity_logits.numel()},
              std::span<const float>(r.scene.opacity_logits.data(), std::size_t(r.scene.opacity_logits.numel())));
  cloud.sh = r.scene.sh;
  cloud.sh_degree = int(std::lround(std::sqrt(double(r.scene.sh.shape()[1])))) - 1;
  std::vector<std::int32_t> label = r.scene.inst.labels;
  cloud.extra_names = {"human_confidence", "instance"};
  cloud.extra = Tensorf(ad::Shape{r.scene.h.numel(), 2});
  for (Index t = 0; t < r.scene.h.numel(); ++t) {
    cloud.extra[t * 2] = r.scene.h[t];
    cloud.extra[t * 2 + 1] = float(label[std::size_t(t)]);
  }
  splat::write_gaussians_ply(dir + "/gaussians.ply", cloud);
  // Overlays: each person's mesh vertices (dots, tinted) and joints over every view, with the refined cameras.
  std::filesystem::create_directories(dir + "/overlays");
  static const cv::Scalar kColours[] = {{66, 135, 245}, {245, 96, 66},  {80, 200, 120},
                                        {230, 200, 40}, {180, 90, 220}, {40, 210, 220}};
  for (std::size_t v = 0; v < bundle.views.size() && v < r.cameras.size(); ++v) {
    cv::Mat img;
    cv::cvtColor(bundle.views[v].image, img, cv::COLOR_RGB2BGR);
    const geom::Camera& cam = r.cameras[v];
    for (std::size_t q = 0; q < r.persons.size(); ++q) {
      const cv::Scalar col = kColours[q % 6];
      for (Index k = 0; k < r.persons[q].vertices.rows(); k += 2) {
        const std::optional<Eigen::Vector2d> uv = cam.project(r.persons[q].vertices.row(k).transpose());
        if (uv) cv::circle(img, cv::Point(int(uv->x()), int(uv->y())), 0, col, -1);
      }
      for (Index j = 0; j < r.persons[q].joints.rows(); ++j) {
        const std::optional<Eigen::Vector2d> uv = cam.project(r.persons[q].joints.row(j).transpose());
        if (uv) cv::circle(img, cv::Point(int(uv->x()), int(uv->y())), 2, cv::Scalar(255, 255, 255), -1);
      }
    }
    scene::write_png(dir + "/overlays/" + bundle.views[v].name + ".png", img);
  }
  write_file_atomic(dir + "/timing.json", r.timing.dump(1) + "\n");
}

}  // namespace

namespace {

struct ModelSections {
  fusion::AggregateOptions fusion;
  fusion::GaussianHeadOptions head;
  SamplingOptions sampling;
  bool enhance = true;
  fusion::CrossModalOptions cross_modal;
  EmbedOptions embed, projection;
  smpl::PersonPoolingOptions pooling;
  smpl::SmplHeadOptions smpl_head;
  template <class V>
  void visit(V& v) {
    v.section("fusion", fusion, "");
    v.section("head", head, "");
    v.section("sampling", sampling, "");
    v("enhance", enhance, "");
    v.section("cross_modal", cross_modal, "");
    v.section("embed", embed, "");
    v.section("projection", projection, "");
    v.section("pooling", pooling, "");
    v.section("smpl_head", smpl_head, "");
  }
};

void flatten(const YAML::Node& n, const std::string& prefix, std::map<std::string, std::string>& out) {
  if (n.IsMap()) {
    for (const auto& kv : n)
      flatten(kv.second, prefix.empty() ? kv.first.Scalar() : prefix + "." + kv.first.Scalar(), out);
  } else {
    YAML::Emitter e;
    e.SetSeqFormat(YAML::Flow);
    e << n;
    out[prefix] = e.c_str();
  }
}

Stage3Model load_for_inference(const Stage3Options& o, const Stage2Options& o2, const std::string& checkpoint, Index F,
                               Index G) {
  const ad::Checkpoint ck = ad::Checkpoint::load(checkpoint);
  if (!ck.meta.contains("model") || !ck.meta["model"].is_object())
    throw std::runtime_error(checkpoint + ": no \"model\" in the checkpoint's metadata (not a stage-3 checkpoint?)");
  const std::map<std::string, std::string> want = model_config(o);
  std::vector<std::string> diffs;
  for (const auto& [k, v] : ck.meta["model"].items()) {
    const auto it = want.find(k);
    const std::string have = v.is_string() ? v.get<std::string>() : v.dump();
    if (it == want.end())
      diffs.push_back(k + " (checkpoint " + have + ", not in the config)");
    else if (it->second != have)
      diffs.push_back(k + " (checkpoint " + have + ", config " + it->second + ")");
  }
  // A key the checkpoint predates is fine while the config leaves it at its default (the model it describes is
  // the one the checkpoint was trained as).
  const std::map<std::string, std::string> defaults = model_config(Stage3Options{});
  for (const auto& [k, v] : want)
    if (!ck.meta["model"].contains(k)) {
      const auto d = defaults.find(k);
      if (d == defaults.end() || d->second != v)
        diffs.push_back(k + " (config " + v + ", not in the checkpoint" +
                        (d == defaults.end() ? "" : ", which predates it: its default is " + d->second) + ")");
    }
  if (!diffs.empty()) {
    std::string msg = checkpoint + ": the config's model does not match the checkpoint's:";
    for (const std::string& d : diffs) msg += "\n  " + d;
    throw std::runtime_error(msg);
  }
  Stage3Model m(o, o2, F, G);
  const ad::InitFromReport r = ad::init_from(ck, m.base.store);
  if (!r.new_in_model.empty())
    throw std::runtime_error(checkpoint + ": the checkpoint lacks parameter '" + r.new_in_model.front() + "'");
  return m;
}

}  // namespace

std::map<std::string, std::string> model_config(const Stage3Options& o) {
  ModelSections m;
  m.fusion = o.fusion;
  m.head = o.head;
  m.sampling = o.sampling;
  m.enhance = o.enhance;
  m.cross_modal = o.cross_modal;
  m.embed = o.embed;
  m.projection = o.projection;
  m.pooling = o.pooling;
  m.smpl_head = o.smpl_head;
  std::map<std::string, std::string> out;
  flatten(YAML::Load(to_yaml(m)), "", out);
  std::erase_if(out, [](const auto& kv) { return kv.first.starts_with("fusion.registration."); });
  return out;
}

struct Pipeline::Impl {
  Stage3Options o;
  Stage2Options o2;
  std::string checkpoint;
  smpl::SmplModelData body_data;
  smpl::BodyModel<float> body;
  std::optional<Stage3Model> m;
  ad::Tapef tape;
  Impl(const Stage3Options& options, const std::string& ck)
      : o(options),
        o2(options.stage2()),
        checkpoint(ck),
        body_data(smpl::load_smpl_model(options.data.body_model_path())),
        body(body_data) {}
};

Pipeline::Pipeline(const Stage3Options& o, const std::string& checkpoint) : impl_(new Impl(o, checkpoint)) {}
Pipeline::~Pipeline() = default;

scene::SceneBundle Pipeline::read(const std::string& dir) {
  scene::ValidateOptions vo;
  vo.require_instances = false;  // checked by run() when instance_maps.source is "masks"
  vo.require_ground_truth = false;
  return scene::read_bundle(dir, vo);
}

PipelineOutput Pipeline::run(const scene::SceneBundle& bundle, const std::string& dir, const std::string& out_dir) {
  Impl& x = *impl_;
  if (x.o.instance_maps.source == "masks")
    for (const scene::BundleView& v : bundle.views)
      if (!std::filesystem::exists(dir + "/views/" + v.name + "/instances.png"))
        throw std::runtime_error(dir + "/views/" + v.name +
                                 "/instances.png: missing, but instance_maps.source is masks (the view's 2D instance "
                                 "masks, which the clusters label); give the masks (mvhr masks) or set "
                                 "instance_maps.source: rendered");
  auto [c, reconstruction_s] = reconstruct(x.o, x.o2, bundle, dir);
  if (!x.m) {  // the feature widths come from the first scene
    if (x.checkpoint.empty())
      x.m.emplace(x.o, x.o2, c.s1.f.cols(), c.samples.g.cols());
    else
      x.m.emplace(load_for_inference(x.o, x.o2, x.checkpoint, c.s1.f.cols(), c.samples.g.cols()));
  }
  const InferredScene r = infer_scene(*x.m, x.body, x.o, x.o2, std::move(c), reconstruction_s, x.tape);
  if (!out_dir.empty()) write_inferred(out_dir + "/" + r.scene.name, r, bundle, x.body_data);
  return {r.scene.name, int(r.persons.size()), r.timing};
}

InferResult run_inference(const Stage3Options& o, const std::string& checkpoint,
                          const std::vector<std::string>& bundle_dirs, const std::string& out_dir) {
  if (bundle_dirs.empty()) throw std::runtime_error("mvhr infer: no scenes to run");
  if (checkpoint.empty()) throw std::runtime_error("mvhr infer: no checkpoint given");
  if (!o.unified)
    throw std::invalid_argument(
        "mvhr infer: unified: false (the ablation without the unified 3D feature space) has no feed-forward "
        "inference: it pools per view over the 3D labels; its evaluation is stage 3's own (the run's metrics.json)");
  if (o.train.threads > 0) omp_set_num_threads(o.train.threads);
  Pipeline pipe(o, checkpoint);
  InferResult res;
  res.out_dir = out_dir;
  for (std::size_t k = 0; k < bundle_dirs.size(); ++k) {
    const PipelineOutput r = pipe.run(Pipeline::read(bundle_dirs[k]), bundle_dirs[k], out_dir);
    const double total = r.timing["total_s"].get<double>();
    res.mean_total_s += total;
    res.mean_feedforward_s += total - r.timing["stages_s"]["refinement"].get<double>();
    ++res.scenes;
    MVHR_LOG(INFO) << "infer " << k + 1 << "/" << bundle_dirs.size() << " " << r.scene << ": " << r.persons
                   << " persons, " << total << " s";
  }
  res.mean_total_s /= res.scenes;
  res.mean_feedforward_s /= res.scenes;
  return res;
}

Stage3Result run_stage3(const Stage3Options& o, const std::string& resolved_yaml, bool resume,
                        std::int64_t stop_after) {
  prepare_stage(o.data, o.train.threads);
  const Stage2Options o2 = o.stage2();
  StageRun opened = open_stage_run("stage3", o.train, o.name, resolved_yaml, resume, {{"init_from", o.init_from}});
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
  std::unique_ptr<Stage3Model> model;
  ad::Tapef tape;
  std::vector<Stage3Scene> scenes;
  constexpr std::size_t kChunk = 64;
  for (std::size_t b = 0; b < train_names.size(); b += kChunk) {
    const std::vector<std::string> chunk(
        train_names.begin() + std::ptrdiff_t(b),
        train_names.begin() + std::ptrdiff_t(std::min(b + kChunk, train_names.size())));
    std::vector<Stage2Scene> raw =
        o.unified ? load_scenes_parallel<Stage2Scene>(
                        o.data.dir, chunk, [&](const std::string& dir) { return make_stage2_scene(o2, dir, nullptr); })
                  : load_view_scenes(o, o2, chunk);
    if (!model) {
      model = std::make_unique<Stage3Model>(o, o2, raw[0].s1.f.cols(), raw[0].samples.g.cols());
      const ad::Checkpoint init = ad::Checkpoint::load(o.init_from);
      const ad::InitFromReport r = ad::init_from(init, model->base.store);
      MVHR_LOG(INFO) << "stage3: init_from " << o.init_from << ": " << r.loaded.size() << " tensors loaded, "
                     << r.new_in_model.size() << " new";
      if (r.loaded.empty() || !init.has("param/embed_mlp.layers.0.weight"))
        throw std::runtime_error(o.init_from + ": not a stage-2 checkpoint (no embed_mlp parameters)");
    }
    for (Stage2Scene& c : raw) {
      scenes.push_back(make_training_scene(o, o2, std::move(c), model->base, tape));
      c = Stage2Scene();
      if (!o.refine.train) {  // only the photometric term reads the images and the Gaussians: free them
        Stage3Scene& s = scenes.back();
        for (ViewData& v : s.views)
          v.image = v.mask = v.valid = Tensorf(), v.depth = {}, v.geo = v.pose = v.app = v.orient = {};
        s.means = s.log_scales = s.quats = s.opacity_logits = s.sh = Tensorf();
      }
      scenes.back().inst.view_maps = {};  // the predicted instance maps are written for evaluated scenes only
    }
    if (train_names.size() > kChunk)
      MVHR_LOG(INFO) << "stage3: " << std::min(b + kChunk, train_names.size()) << "/" << train_names.size()
                     << " training scenes prepared";
  }
  Stage3Model& m = *model;
  {  // how many tokens a person is pooled over: the 3D labels (training) vs the human tokens (h > τ_h)
    double labelled = 0, human = 0, persons = 0;
    for (const Stage3Scene& sc : scenes) {
      std::set<int> ids;
      for (std::size_t t = 0; t < sc.labels3d.size(); ++t) {
        if (sc.labels3d[t] > 0) ++labelled, ids.insert(sc.labels3d[t]);
        human += sc.h[Index(t)] > o.sampling.tau_h;
      }
      persons += double(ids.size());
    }
    if (persons > 0)
      MVHR_LOG(INFO) << "stage3: " << labelled / persons << " labelled tokens per training person; " << human / persons
                     << " human tokens (h > tau_h) per person";
  }
  {  // the terms against ground-truth SMPL parameters need some training person that has them
    std::vector<std::string> need;
    for (const auto& [name, w] : {std::pair<const char*, double>{"loss.lambda_j3d_local", o.loss.lambda_j3d_local},
                                  {"loss.lambda_root", o.loss.lambda_root},
                                  {"loss.lambda_pose", o.loss.lambda_pose},
                                  {"loss.lambda_shape", o.loss.lambda_shape}})
      if (w > 0) need.push_back(name);
    const bool any = std::any_of(scenes.begin(), scenes.end(), [](const Stage3Scene& sc) { return !sc.smpl.empty(); });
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
  for (const Stage3Scene& s : scenes) inv_s += 1.0 / s.frame.s;
  inv_s /= double(scenes.size());
  if (!resume) m.set_initial_scale(inv_s, o.smpl_head.scale_eps);
  if (!resume && !o.smpl_head.root_from_maps) {  // root_from_maps: the root starts at each person's measurement
    // The root starts at the training bodies' mean orientation in the estimated frame (its up direction: the
    // backbone frame is the first camera's, y down), projected onto SO(3).
    Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
    for (const Stage3Scene& sc : scenes)
      for (const auto& q : sc.gt_root) sum += sc.frame.R.transpose() * q;
    if (sum.norm() > 0) m.set_initial_root(geom::nearest_rotation(sum));
  }
  // Per-scene camera corrections (created before the loop so checkpoints and resume hold them).
  std::vector<ad::Parameter<float>*> corr(scenes.size(), nullptr);
  std::vector<ad::Parameter<float>*> trainable = m.base.store.with_prefix("pool_mlp.");
  for (ad::Parameter<float>* q : m.base.store.with_prefix("smpl_head.")) trainable.push_back(q);
  if (o.refine.train)
    for (std::size_t k = 0; k < scenes.size(); ++k)
      if (scenes[k].views.size() > 1) {
        corr[k] =
            &m.base.store.create("camera_refine." + scenes[k].name, ad::Shape{Index(scenes[k].views.size()) - 1, 6});
        trainable.push_back(corr[k]);
      }
  TrainLoop loop("stage3", o.train, run, m.base.store, trainable, hash, int(scenes.size()), resume, o.clip_grad_norm);
  {
    nlohmann::json model = nlohmann::json::object();
    for (const auto& [k, v] : model_config(o)) model[k] = v;
    loop.set_meta("model", model);
  }
  auto step_fn = [&](int k, std::int64_t) {
    tape.reset();
    const Varf c = corr[std::size_t(k)] ? tape.param(*corr[std::size_t(k)]) : Varf();
    StepLosses L = stage3_loss(tape, m, body, scenes[std::size_t(k)], o, c);
    if (L.total.valid()) tape.backward(L.total);
    return L.values;
  };
  const LoopResult lr = loop.run(step_fn, {}, 0, stop_after);
  Stage3Result res;
  res.take(run, lr);
  if (lr.interrupted) return res;

  // Training-time camera corrections against the ground truth of the training scenes (reported, not trained on).
  {
    double ae0 = 0, ae1 = 0, te0 = 0, te1 = 0;
    int n = 0;
    for (std::size_t k = 0; k < scenes.size(); ++k) {
      if (!corr[k] || scenes[k].gt_cameras.size() != scenes[k].views.size()) continue;
      std::vector<geom::Camera> est, fixed;
      for (std::size_t v = 0; v < scenes[k].views.size(); ++v) {
        est.push_back(scenes[k].views[v].camera);
        geom::Vector6d d = geom::Vector6d::Zero();
        if (v > 0)
          for (int a = 0; a < 6; ++a) d[a] = corr[k]->value[Index(v - 1) * 6 + a];
        fixed.push_back(geom::perturb_camera(est.back(), d));
      }
      const eval::CameraMetrics b =
          eval::camera_metrics(est, scenes[k].gt_cameras, eval::align_cameras(est, scenes[k].gt_cameras));
      const eval::CameraMetrics a =
          eval::camera_metrics(fixed, scenes[k].gt_cameras, eval::align_cameras(fixed, scenes[k].gt_cameras));
      ae0 += b.AE, ae1 += a.AE, te0 += b.sTE, te1 += a.sTE, ++n;
    }
    if (n > 0)
      MVHR_LOG(INFO) << "stage3: training-time camera corrections on " << n << " training scenes: AE " << ae0 / n
                     << " -> " << ae1 / n << " deg, s-TE " << te0 / n << " -> " << te1 / n << " m";
  }
  scenes.clear();
  const int max_eval = o.eval_split == "test"
                           ? o.data.max_test_scenes
                           : (o.eval_split == "val" ? o.data.max_val_scenes : o.data.max_train_scenes);
  const std::vector<std::string> eval_names = read_split(o.data.dir, o.eval_split, max_eval);
  const std::string pred_dir = run.file("predictions"), tri_dir = run.file("baselines/triangulation"),
                    raw_dir = run.file("baselines/no_refinement"), lab_dir = run.file("baselines/gt_labels"),
                    ff_dir = run.file("baselines/feed_forward");
  const bool fitted = o.person_fit.enabled;
  std::mt19937_64 rng(std::uint64_t(o.train.seed) + 31);
  if (!o.unified) {
    // Each view's own tokens, persons by that view's 3D labels; joints averaged across views per person.
    std::map<std::string, std::map<int, std::vector<Eigen::MatrixX3d>>> joints;
    std::map<std::string, std::vector<geom::Camera>> cameras;
    for (Stage2Scene& c : load_view_scenes(o, o2, eval_names)) {
      const std::string name = c.s1.sample.name;
      cameras[name].push_back(c.s1.sample.views[0].camera);
      Stage3Scene s = make_training_scene(o, o2, std::move(c), m.base, tape);
      tape.reset();
      auto guard = tape.no_grad();
      const Persons pr = predict_persons(tape, m, body, s, s.labels3d, s.num_gt_labels);
      for (const PersonOut& p : persons_out(pr, body.num_vertices)) joints[name][p.id].push_back(p.joints);
      tape.reset();
    }
    for (const auto& [name, cams] : cameras) {
      nlohmann::json persons = nlohmann::json::array();
      for (const auto& [id, js] : joints[name]) {
        Eigen::MatrixX3d mean = Eigen::MatrixX3d::Zero(js[0].rows(), 3);
        for (const Eigen::MatrixX3d& j : js) mean += j / double(js.size());
        persons.push_back({{"id", id}, {"joints3d", joints_json(mean)}});
      }
      Stage3Scene s;
      s.name = name;
      write_predictions(pred_dir + "/" + name, s, cams, persons, false);
    }
    const nlohmann::json ours = eval::evaluate(pred_dir, o.data.dir);
    write_file_atomic(run.file("metrics.json"), ours.dump(1) + "\n");
    res.ca_mpjpe = num(ours["mean"], "CA-MPJPE");
    res.ga_mpjpe = num(ours["mean"], "GA-MPJPE");
    res.pa_mpjpe = num(ours["mean"], "PA-MPJPE");
    std::ostringstream md;
    md << "# " << o.name << ": stage 3 without the unified 3D feature space (ablation)\n\n"
       << "Split `" << o.eval_split << "` of `" << o.data.dir << "`, " << cameras.size() << " scenes, " << lr.steps_done
       << " training steps on per-view tokens; persons by the 3D labels, joints averaged across "
       << "views in the estimated frame. MPJPE in mm.\n\n"
       << "| method | CA-MPJPE | GA-MPJPE | PA-MPJPE |\n|---|---|---|---|\n"
       << "| w/o unified 3D feature space | " << cell(res.ca_mpjpe, 1000) << " | " << cell(res.ga_mpjpe, 1000) << " | "
       << cell(res.pa_mpjpe, 1000) << " |\n";
    write_file_atomic(run.file("metrics.md"), md.str());
    write_stage_record(
        run, 3, o.name,
        {{result::kMetrics, "metrics.json"}, {"metrics_md", "metrics.md"}, {result::kPredictions, "predictions"}});
    return res;
  }
  nlohmann::json timings = nlohmann::json::array();
  for (const std::string& name : eval_names) {
    const std::string dir = o.data.dir + "/" + name;
    const scene::SceneBundle bundle = scene::read_bundle(dir);
    auto [c, reconstruction_s] = reconstruct(o, o2, bundle, dir);
    InferredScene r = infer_scene(m, body, o, o2, std::move(c), reconstruction_s, tape);
    write_inferred(pred_dir + "/" + r.scene.name, r, bundle, body_data);
    timings.push_back(r.timing);
    Stage3Scene& s = r.scene;
    attach_ground_truth(s, bundle.persons, bundle.keypoints2d, bundle.gt_cameras, bundle.frame,
                        o.loss.align_by_cameras);
    std::vector<geom::Camera> est;
    for (const ViewData& v : s.views) est.push_back(v.camera);
    // The backbone's cameras as they came (before fusion.registration and test-time refinement; view 0, the
    // frame, is never moved, so the persons stay where they are).
    write_predictions(raw_dir + "/" + s.name, s, bundle.cameras, persons_json(r.persons), false);
    if (fitted) write_predictions(ff_dir + "/" + s.name, s, r.cameras, persons_json(r.feed_forward_persons), false);
    write_predictions(tri_dir + "/" + s.name, s, est,
                      triangulation_persons(s, o.baseline_keypoints == "simulated", o.keypoint_noise_px, rng), false);
    {  // the association oracle: persons pooled over the 3D labels (mask majority), as in training
      tape.reset();
      auto guard = tape.no_grad();
      const Persons pr = predict_persons(tape, m, body, s, s.labels3d, s.num_gt_labels);
      std::vector<PersonOut> ps = persons_out(pr, body.num_vertices);
      if (fitted) fit_persons(ps, s, r.cameras, nullptr, o.person_fit);
      write_predictions(lab_dir + "/" + s.name, s, r.cameras, persons_json(ps), false);
      tape.reset();
    }
  }
  const nlohmann::json ours = eval::evaluate(pred_dir, o.data.dir);
  const nlohmann::json before = eval::evaluate(raw_dir, o.data.dir);
  const nlohmann::json tri = eval::evaluate(tri_dir, o.data.dir);
  const nlohmann::json lab = eval::evaluate(lab_dir, o.data.dir);
  const nlohmann::json ff = fitted ? eval::evaluate(ff_dir, o.data.dir) : nlohmann::json();
  write_file_atomic(run.file("baselines/gt_labels/metrics.json"), lab.dump(1) + "\n");
  if (fitted) write_file_atomic(run.file("baselines/feed_forward/metrics.json"), ff.dump(1) + "\n");
  write_file_atomic(run.file("metrics.json"), ours.dump(1) + "\n");
  write_file_atomic(run.file("baselines/no_refinement/metrics.json"), before.dump(1) + "\n");
  write_file_atomic(run.file("baselines/triangulation/metrics.json"), tri.dump(1) + "\n");
  const nlohmann::json& mo = ours["mean"];
  const nlohmann::json& mb = before["mean"];
  const nlohmann::json& mt = tri["mean"];
  res.ca_mpjpe = num(mo, "CA-MPJPE");
  res.ga_mpjpe = num(mo, "GA-MPJPE");
  res.pa_mpjpe = num(mo, "PA-MPJPE");
  res.tri_ca_mpjpe = num(mt, "CA-MPJPE");
  res.tri_ga_mpjpe = num(mt, "GA-MPJPE");
  res.tri_pa_mpjpe = num(mt, "PA-MPJPE");
  res.ae_before = num(mb, "AE");
  res.ae_after = num(mo, "AE");
  res.ste_before = num(mb, "s-TE");
  res.ste_after = num(mo, "s-TE");
  std::ostringstream md;
  md << "# " << o.name << ": stage 3 (SMPL regression from person tokens)\n\n"
     << "Split `" << o.eval_split << "` of `" << o.data.dir << "`, " << eval_names.size() << " scenes, "
     << lr.steps_done << " training steps. MPJPE in mm; AE in degrees, s-TE in m.\n\n"
     << "| method | CA-MPJPE | GA-MPJPE | PA-MPJPE | non-severe CA | severe CA | AE | s-TE | s-CCA@10 | AUC@10 |\n"
     << "|---|---|---|---|---|---|---|---|---|---|\n";
  auto row = [&](const char* name, const nlohmann::json& all) {
    const nlohmann::json& m0 = all["mean"];
    md << "| " << name << " | " << cell(num(m0, "CA-MPJPE"), 1000) << " | " << cell(num(m0, "GA-MPJPE"), 1000) << " | "
       << cell(num(m0, "PA-MPJPE"), 1000) << " | " << cell(num(all["mean_non_severe"], "CA-MPJPE"), 1000) << " | "
       << cell(num(all["mean_severe"], "CA-MPJPE"), 1000) << " | " << cell(num(m0, "AE"), 1, 2) << " | "
       << cell(num(m0, "s-TE"), 1, 3) << " | " << cell(num(m0, "s-CCA@10"), 1, 2) << " | "
       << cell(num(m0, "AUC@10"), 1, 2) << " |\n";
  };
  const bool registered = o.fusion.registration.enabled;
  if (o.refine.test_time || registered) {
    row(registered && o.refine.test_time ? "ours (registered and test-time refined cameras)"
        : registered                     ? "ours (cameras registered before fusion)"
                                         : "ours (test-time refined cameras)",
        ours);
    row("ours, backbone cameras", before);
  } else {
    row("ours (backbone cameras; test-time camera refinement off)", ours);
  }
  if (fitted) row("ours, feed-forward (without the person fit)", ff);
  row("ours, pooled over the 3D labels (association oracle)", lab);
  row(registered ? "triangulation of noisy 2D keypoints (DLT, registered cameras)"
                 : "triangulation of noisy 2D keypoints (DLT, backbone cameras)",
      tri);
  {  // feed-forward time per scene, from the timings above (test-time refinement apart)
    double ff = 0, refine = 0, peak = 0;
    for (const nlohmann::json& t : timings) {
      ff += t["total_s"].get<double>() - t["stages_s"]["refinement"].get<double>();
      refine += t["stages_s"]["refinement"].get<double>();
      peak = std::max(peak, t["peak_rss_mb"].get<double>());
    }
    const double n = double(std::max<std::size_t>(1, timings.size()));
    md << "\nRuntime per scene (mean over " << timings.size() << "): feed-forward " << cell(ff / n, 1, 3)
       << " s, test-time refinement " << cell(refine / n, 1, 3) << " s; peak RSS " << cell(peak, 1, 0) << " MB.\n";
  }
  if (fitted)
    md << "\nThe rows of ours but the feed-forward one include the test-time person fit (person_fit): each person "
          "turned, moved and scaled about its pelvis to the views' 2D keypoint detections, which the triangulation "
          "triangulates"
       << (o.baseline_keypoints == "simulated" ? " (here: its own draw of them, baseline_keypoints: simulated)" : "")
       << ".\n";
  md << "\nFolders: `predictions/` (with meshes, Gaussians, overlays, timing.json per scene), "
        "`baselines/no_refinement/`, "
     << (fitted ? "`baselines/feed_forward/`, " : "")
     << "`baselines/gt_labels/`, `baselines/triangulation/` (each with metrics.json).\n";
  write_file_atomic(run.file("metrics.md"), md.str());
  std::map<std::string, std::string> results = {{result::kMetrics, "metrics.json"},
                                                {"metrics_md", "metrics.md"},
                                                {result::kPredictions, "predictions"},
                                                {"baseline_no_refinement", "baselines/no_refinement/metrics.json"},
                                                {"baseline_gt_labels", "baselines/gt_labels/metrics.json"},
                                                {"baseline_triangulation", "baselines/triangulation/metrics.json"}};
  if (fitted) results["baseline_feed_forward"] = "baselines/feed_forward/metrics.json";
  write_stage_record(run, 3, o.name, std::move(results));
  return res;
}

}  // namespace mvhr::train
