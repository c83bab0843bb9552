#include "train/stage3_loss.h"

#include <array>
#include <string_view>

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

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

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

void add_term(StepLosses& L, const std::string& name, const Varf& term, double weight) {
  if (!term.valid() || weight <= 0) return;
  L.values[name] = double(term.value()[0]);
  const Varf w = term * float(weight);
  L.total = L.total.valid() ? L.total + w : w;
}

namespace {

// What the terms read: the scene, the predicted persons and, for the terms against ground-truth SMPL parameters,
// those persons' targets gathered once.
struct TermInputs {
  ad::Tapef& tape;
  const smpl::BodyModel<float>& body;
  const Stage3Scene& s;
  const Stage3Options& o;
  const Varf& corr;
  const Persons& pr;
  Varf joints;  // [P·J, 3]
  // The persons with ground-truth joints, root and SMPL parameters (rows of pr), and their targets.
  std::vector<std::int32_t> qs;
  std::vector<float> root9, root6, local, body_rot, betas;
  Index B = 0;  // predicted betas per person
};

constexpr Index kJ = smpl::kNumJoints;

// L_j3d: mean joint distance in the estimated frame, for persons with ground truth.
Varf term_j3d(const TermInputs& x) {
  std::vector<std::int32_t> rows;
  std::vector<float> tv;
  for (Index q = 0; q < Index(x.pr.ids.size()); ++q) {
    const auto it = x.s.joints.find(x.pr.ids[std::size_t(q)]);
    if (it == x.s.joints.end()) continue;
    for (Index j = 0; j < kJ; ++j) {
      rows.push_back(std::int32_t(q * kJ + j));
      for (int a = 0; a < 3; ++a) tv.push_back(float(it->second(j, a)));
    }
  }
  if (rows.empty()) return Varf();
  const Tensorf t(ad::Shape{Index(rows.size()), 3}, std::span<const float>(tv));
  const Varf d = ad::gather_rows(x.joints, rows) - x.tape.constant_copy(t.ref());
  return ad::mean(ad::sqrt(ad::sum(ad::square(d), 1, true) + 1e-8f));
}

// L_j3d_local: the predicted body pose, betas and scale posed with the ground-truth root orientation, joints
// relative to the pelvis, vs the ground truth relative to its pelvis. Under L_j3d alone an uncertain root pulls the
// limbs towards the body's centre (the pose that is least wrong whatever the facing); this term gives the body pose
// its own signal.
Varf term_j3d_local(const TermInputs& x) {
  const Index Q = Index(x.qs.size());
  if (Q == 0) return Varf();
  return smpl::root_relative_joint_loss(x.body, ad::gather_rows(x.pr.out.pose6d, x.qs),
                                        ad::gather_rows(x.pr.out.betas, x.qs), ad::gather_rows(x.pr.out.scale, x.qs),
                                        Tensorf(ad::Shape{Q, 6}, std::span<const float>(x.root6)),
                                        Tensorf(ad::Shape{Q * kJ, 3}, std::span<const float>(x.local)));
}

// L_root: the root orientation itself. L_j3d reaches it only through the joints, whose errors under a wrong facing
// have flat stretches (a curled body looks alike from every side); this term is a direct signal.
Varf term_root(const TermInputs& x) {
  const Index Q = Index(x.qs.size());
  if (Q == 0) return Varf();
  return smpl::root_orientation_loss(ad::gather_rows(x.pr.out.pose6d, x.qs),
                                     Tensorf(ad::Shape{Q, 9}, std::span<const float>(x.root9)));
}

// L_pose and L_shape: the body pose rotations and the betas against the ground-truth parameters, as single-image
// regressors are trained (HMR, ROMP) where those exist: the articulation gets a signal per joint, including what the
// joint positions do not show.
Varf term_pose(const TermInputs& x) {
  const Index Q = Index(x.qs.size());
  if (Q == 0) return Varf();
  return smpl::body_pose_loss(ad::gather_rows(x.pr.out.pose6d, x.qs),
                              Tensorf(ad::Shape{Q, 9 * (kJ - 1)}, std::span<const float>(x.body_rot)));
}

Varf term_shape(const TermInputs& x) {
  const Index Q = Index(x.qs.size());
  if (Q == 0 || x.B == 0) return Varf();
  const Varf d = ad::gather_rows(x.pr.out.betas, x.qs) -
                 x.tape.constant_copy(Tensorf(ad::Shape{Q, x.B}, std::span<const float>(x.betas)).ref());
  return ad::mean(ad::square(d));
}

// L_j2d: visible ground-truth keypoints in every view, Huber on coordinates / image size.
Varf term_j2d(const TermInputs& x) {
  const Index P = Index(x.pr.ids.size());
  Varf j2d;
  int nviews = 0;
  for (std::size_t v = 0; v < x.s.views.size(); ++v) {
    const geom::Camera& cam = x.s.views[v].camera;
    const auto kv = x.s.keypoints2d.find(cam.name);
    if (kv == x.s.keypoints2d.end()) continue;
    std::vector<std::int32_t> idx;
    std::vector<float> uv;
    const float S = float(std::max(cam.width, cam.height));
    for (Index q = 0; q < P; ++q) {
      const auto kp = kv->second.find(x.pr.ids[std::size_t(q)]);
      if (kp == kv->second.end()) continue;
      for (Index j = 0; j < kJ && j < Index(kp->second.size()); ++j) {
        const scene::Keypoint2d& k = kp->second[std::size_t(j)];
        if (!k.visible) continue;
        idx.push_back(std::int32_t(q * kJ + j));
        uv.push_back(float(k.u) / S);
        uv.push_back(float(k.v) / S);
      }
    }
    if (idx.empty()) continue;
    const Varf proj = geom::project_points<float>(x.joints, cam, view_delta(x.corr, v));
    const Varf pred = ad::slice(ad::gather_rows(proj, idx), 1, 0, 2) * (1.f / S);
    const float delta = float(x.o.loss.j2d_delta);
    const Varf l =
        ad::huber_loss(pred,
                       x.tape.constant_copy(Tensorf(ad::Shape{Index(idx.size()), 2}, std::span<const float>(uv)).ref()),
                       delta) *
        float(1.0 / x.o.loss.j2d_delta);
    j2d = j2d.valid() ? j2d + l : l;
    ++nviews;
  }
  return j2d.valid() ? j2d * (1.f / float(nviews)) : Varf();
}

// L_seg: posed vertices as isotropic Gaussians of radius seg_radius (metres → estimated units), one channel per
// person, composited (others occlude); BCE against that person's instance mask.
Varf term_seg(const TermInputs& x) {
  const Index P = Index(x.pr.ids.size());
  const Index V = x.body.num_vertices, N = P * V;
  const Varf means = ad::reshape(x.pr.body.vertices, ad::Shape{N, 3});
  Tensorf ls(ad::Shape{N, 3}), qt(ad::Shape{N, 4}), op(ad::Shape{N, 1}), sh(ad::Shape{N, 1, 3}), feat(ad::Shape{N, P});
  ls.fill(float(std::log(x.o.loss.seg_radius / x.s.frame.s)));
  op.fill(3.f);  // α ≈ 0.95
  for (Index n = 0; n < N; ++n) {
    qt[n * 4] = 1.f;
    feat[n * P + n / V] = 1.f;
  }
  ad::Tapef& tape = x.tape;
  const splat::GaussianVars<float> g{means,
                                     tape.constant_copy(ls.ref()),
                                     tape.constant_copy(qt.ref()),
                                     tape.constant_copy(op.ref()),
                                     tape.constant_copy(sh.ref()),
                                     tape.constant_copy(feat.ref())};
  Varf seg;
  for (std::size_t v = 0; v < x.s.views.size(); ++v) {
    const ViewData& vd = x.s.views[v];
    const Index HW = Index(vd.camera.width) * vd.camera.height;
    Tensorf target(ad::Shape{HW, P});  // row-major pixels (InstanceMap itself is column-major)
    for (int i = 0; i < vd.camera.height; ++i)
      for (int j = 0; j < vd.camera.width; ++j) {
        const int id = vd.instances(i, j);
        const Index q = Index(i) * vd.camera.width + j;
        for (Index k = 0; k < P; ++k) target[q * P + k] = id == x.pr.ids[std::size_t(k)] ? 1.f : 0.f;
      }
    const Varf out = splat::rasterize<float>(g, vd.camera, view_delta(x.corr, v));
    const Varf masks = ad::reshape(ad::slice(out, 2, 3, 3 + P), ad::Shape{HW, P});
    const Varf l = ad::bce(ad::clamp(masks, 1e-3f, 1.f - 1e-3f), tape.constant_copy(target.ref()));
    seg = seg.valid() ? seg + l : l;
  }
  return seg * (1.f / float(x.s.views.size()));
}

Varf term_betas(const TermInputs& x) { return ad::mean(ad::square(x.pr.out.betas)); }

// The photometric term of the training-time camera corrections.
Varf term_rgb(const TermInputs& x) {
  if (!x.corr.valid() || !x.o.experimental.camera_corrections) return Varf();
  return photometric(x.tape, x.s, x.corr);
}

struct LossTerm {
  std::string_view key;  // the log's name of the term
  double Stage3LossOptions::*weight;
  LossNeeds needs;
  Varf (*compute)(const TermInputs&);
};

// In the order they are summed (the sum's rounding is part of the numbers).
constexpr std::array<LossTerm, 9> kTerms = {{
    {"j3d", &Stage3LossOptions::lambda_j3d, LossNeeds::kJoints3d, &term_j3d},
    {"j3d_local", &Stage3LossOptions::lambda_j3d_local, LossNeeds::kSmpl, &term_j3d_local},
    {"root", &Stage3LossOptions::lambda_root, LossNeeds::kSmpl, &term_root},
    {"pose", &Stage3LossOptions::lambda_pose, LossNeeds::kSmpl, &term_pose},
    {"shape", &Stage3LossOptions::lambda_shape, LossNeeds::kSmpl, &term_shape},
    {"j2d", &Stage3LossOptions::lambda_j2d, LossNeeds::kKeypoints2d, &term_j2d},
    {"seg", &Stage3LossOptions::lambda_seg, LossNeeds::kMasks, &term_seg},
    {"betas", &Stage3LossOptions::lambda_betas, LossNeeds::kNothing, &term_betas},
    {"rgb", &Stage3LossOptions::lambda_rgb, LossNeeds::kImages, &term_rgb},
}};

}  // namespace

std::vector<LossTermInfo> stage3_loss_terms(const Stage3LossOptions& o) {
  std::vector<LossTermInfo> out;
  for (const LossTerm& t : kTerms)
    out.push_back({std::string(t.key), "loss.lambda_" + std::string(t.key), o.*t.weight, t.needs});
  return out;
}

StepLosses stage3_loss(ad::Tapef& tape, const Stage3Model& m, const smpl::BodyModel<float>& body, const Stage3Scene& s,
                       const Stage3Options& o, const Varf& corr) {
  StepLosses L;
  const Persons pr = predict_persons(tape, m, body, s, s.labels3d, s.num_gt_labels);
  TermInputs x{tape, body, s, o, corr, pr, Varf(), {}, {}, {}, {}, {}, {}, 0};
  if (!pr.empty()) {
    const Index P = Index(pr.ids.size());
    x.joints = ad::reshape(pr.body.joints, ad::Shape{P * kJ, 3});
    x.B = pr.out.betas.shape()[1];
    for (Index q = 0; q < P; ++q) {
      const int id = pr.ids[std::size_t(q)];
      const auto jt = s.joints.find(id);
      const auto rt = s.root.find(id);
      const auto st = s.smpl.find(id);
      if (jt == s.joints.end() || rt == s.root.end() || st == s.smpl.end()) continue;
      x.qs.push_back(std::int32_t(q));
      const geom::Vector6d r6 = geom::matrix_to_rot6d(rt->second);
      for (int a = 0; a < 6; ++a) x.root6.push_back(float(r6[a]));
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) x.root9.push_back(float(rt->second(a, b)));
      for (Index j = 0; j < kJ; ++j)
        for (int a = 0; a < 3; ++a) x.local.push_back(float(jt->second(j, a) - jt->second(0, a)));
      x.body_rot.insert(x.body_rot.end(), st->second.body_rot.begin(), st->second.body_rot.end());
      for (Index k = 0; k < x.B; ++k)  // SMPL: betas past the stored ones are 0
        x.betas.push_back(k < Index(st->second.betas.size()) ? st->second.betas[std::size_t(k)] : 0.f);
    }
  }
  for (const LossTerm& t : kTerms) {
    const double w = o.loss.*t.weight;
    if (w <= 0 || (pr.empty() && t.needs != LossNeeds::kImages)) continue;
    add_term(L, std::string(t.key), t.compute(x), w);
  }
  if (L.total.valid()) L.values["loss"] = double(L.total.value()[0]);
  return L;
}

}  // namespace mvhr::train
