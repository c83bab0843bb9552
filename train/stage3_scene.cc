#include "train/stage3_scene.h"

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
#include "util/text.h"

#include "train/person_evidence.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

Tensorf copy_of(const ad::TensorRef<float>& r) {
  return Tensorf(r.shape(), std::span<const float>(r.data(), std::size_t(r.numel())));
}

// The w/o-SCL ablation's shuffles, as stage 2's baseline seeds them.
std::uint64_t no_scl_seed(const Stage3Options& o) { return std::uint64_t(o.train.seed) + 17; }

// The frozen stage-2 outputs of a scene (instances included); no ground truth is read.
// instances "no_scl": the persons come from the shuffled-and-linked 2D masks instead of the clusters.
Stage3Scene make_stage3_scene(const Stage3Options& o, Stage2Scene&& c, const Stage2Model& m, ad::Tapef& tape) {
  Stage3Scene s;
  s.name = c.s1.sample.name;
  s.dir = c.s1.sample.dir;
  Stage2Forward F;
  if (o.ablation == Stage3Ablation::kNoScl) {
    const std::vector<std::int32_t> given = no_scl_token_labels(c, no_scl_seed(o));
    s.inst = scene_instances(tape, m, c, o.instances(), &F, &given);
  } else {
    s.inst = scene_instances(tape, m, c, o.instances(), &F);
  }
  for (std::int32_t l : s.inst.labels) s.num_clusters = std::max(s.num_clusters, int(l));
  s.ft = copy_of(F.ft.value());
  if (o.model.pooling.sampled_maps) {  // [f̃ | ḡ]: the sampled maps averaged over each token's visible views
    const Index T = s.ft.shape()[0], Fd = s.ft.shape()[1];
    const fusion::RowMatrixXf gm = fusion::mean_samples(c.samples, T, m.spec.cross_modal.delta);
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
  if (o.model.smpl_head.root != smpl::RootSource::kRegressed) {  // each token's orientation from its views' orient.*
    const fusion::RowMatrixXf r = fusion::mean_sampled_rotations(
        c.samples,
        map_views(&ViewData::orient,
                  "smpl_head.root: maps needs the channels orient.000..005 (a single-view "
                  "regressor's root orientation; mvhr synth: orient_maps)"),
        s.ft.shape()[0]);
    s.orient = Tensorf(ad::Shape{r.rows(), 9}, std::span<const float>(r.data(), std::size_t(r.size())));
  }
  if (o.model.smpl_head.pelvis == smpl::PelvisSource::kMaps)  // the 2D body centres at the tokens' visible views
    s.centres =
        fusion::sampled_centres(c.samples,
                                map_views(&ViewData::centre,
                                          "smpl_head.pelvis: maps needs the channels centre.000..002 (a single-view "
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
  if (o.model.smpl_head.root == smpl::RootSource::kMapsUpright) s.up = ground_up(s);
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
    if (!q.all_joints_valid())
      throw std::runtime_error(s.dir + "/gt/persons.json: person " + std::to_string(q.id) + " has " +
                               std::to_string(q.joints3d.rows() - q.valid_joint_count()) +
                               " joints marked invalid (joints_valid); stage 3 needs every joint: convert the "
                               "dataset with fitted joints (an SMPL fit) for it");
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

Stage3Scene make_training_scene(const Stage3Options& o, Stage2Scene&& c, const Stage2Model& m, ad::Tapef& tape) {
  const SceneSample& x = c.s1.sample;
  const auto persons = x.persons;
  const auto keypoints = x.keypoints2d;
  const auto gt_cameras = x.gt_cameras;
  const auto frame = x.frame;
  Stage3Scene s = make_stage3_scene(o, std::move(c), m, tape);
  attach_ground_truth(s, persons, keypoints, gt_cameras, frame, o.loss.targets_frame == TargetsFrame::kCameraAlignment);
  return s;
}

void keep_labelled_tokens(Stage3Scene& s) {
  const Index T = Index(s.labels3d.size());
  auto rows_of = [&](const Tensorf& t, const char* what) {
    if (t.numel() > 0 && (t.shape().rank() != 2 || t.shape()[0] != T))
      throw std::logic_error("keep_labelled_tokens: " + s.name + ": " + what + " does not have one row per token");
  };
  rows_of(s.ft, "ft"), rows_of(s.p, "p"), rows_of(s.h, "h"), rows_of(s.orient, "orient");
  if (!s.inst.labels.empty() && Index(s.inst.labels.size()) != T)
    throw std::logic_error("keep_labelled_tokens: " + s.name + ": the clusters do not have one label per token");
  std::vector<std::int32_t> keep, renumber(std::size_t(T), -1);
  for (Index t = 0; t < T; ++t)
    if (s.labels3d[std::size_t(t)] > 0) renumber[std::size_t(t)] = std::int32_t(keep.size()), keep.push_back(t);
  auto gather = [&](Tensorf& t) {
    if (t.numel() == 0) return;
    const Index C = t.shape()[1];
    Tensorf out(ad::Shape{Index(keep.size()), C});
    for (std::size_t k = 0; k < keep.size(); ++k) std::copy_n(t.data() + keep[k] * C, C, out.data() + Index(k) * C);
    t = std::move(out);
  };
  gather(s.ft), gather(s.p), gather(s.h), gather(s.orient);
  auto pick = [&](std::vector<std::int32_t>& v) {
    if (v.empty()) return;
    std::vector<std::int32_t> out;
    out.reserve(keep.size());
    for (std::int32_t t : keep) out.push_back(v[std::size_t(t)]);
    v = std::move(out);
  };
  pick(s.labels3d), pick(s.inst.labels);
  std::vector<fusion::CentreSample> centres;
  for (fusion::CentreSample c : s.centres) {
    if (c.token < 0 || c.token >= T)
      throw std::logic_error("keep_labelled_tokens: " + s.name + ": a centre sample outside the tokens");
    if ((c.token = renumber[std::size_t(c.token)]) >= 0) centres.push_back(c);
  }
  s.centres = std::move(centres);
}

// The ablation without the unified 3D feature space: each view of each bundle as a scene of its own (its own
// lifted tokens, sampling and 3D labels from that view only).
std::vector<Stage2Scene> load_view_scenes(const Stage3Options& o, const std::vector<std::string>& names) {
  std::vector<std::vector<Stage2Scene>> per =
      load_scenes_parallel<std::vector<Stage2Scene>>(o.data.dir, names, [&](const std::string& dir) {
        scene::SceneBundle b = scene::read_bundle(dir);
        std::vector<scene::BundleView> views = std::move(b.views);
        std::vector<Stage2Scene> out;
        for (std::size_t v = 0; v < views.size(); ++v) {
          scene::SceneBundle one = b;  // everything but the views (small)
          one.views = {std::move(views[v])};
          one.cameras = {b.cameras[v]};
          out.push_back(make_stage2_scene(o.model, sample_from_bundle(one, dir, o.data, o.model.fusion), nullptr));
        }
        return out;
      });
  std::vector<Stage2Scene> flat;
  for (auto& v : per)
    for (Stage2Scene& c : v) flat.push_back(std::move(c));
  return flat;
}

}  // namespace mvhr::train
