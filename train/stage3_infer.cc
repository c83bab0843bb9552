#include "train/stage3_infer.h"
#include "train/stage3_loss.h"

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
#include <limits>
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
#include "scene/mesh_raster.h"
#include "scene/picture.h"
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
#include "util/threads.h"
#include "viewer/page.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

// Test-time refinement of views 2..V from the photometric term only (reads nothing under gt/).
std::vector<geom::Camera> refine_cameras(const Stage3Scene& s, const Stage3Options& o) {
  std::vector<geom::Camera> cams;
  for (const ViewData& v : s.views) cams.push_back(v.camera);
  if (!o.test_time.refine.enabled || s.views.size() < 2 || o.test_time.refine.steps == 0) return cams;
  ad::ParameterStore<float> store;
  ad::Parameter<float>& corr = store.create("corr", ad::Shape{Index(s.views.size()) - 1, 6});
  ad::Adam<float> adam(store.all());
  ad::Tapef tape;
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < o.test_time.refine.steps; ++k) {
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > o.test_time.refine.seconds)
      break;
    tape.reset();
    store.zero_grad();
    const Varf c = tape.param(corr);
    tape.backward(photometric(tape, s, c));
    adam.step(o.test_time.refine.lr);
  }
  for (std::size_t v = 1; v < cams.size(); ++v) {
    geom::Vector6d d;
    for (int a = 0; a < 6; ++a) d[a] = corr.value[Index(v - 1) * 6 + a];
    cams[v] = geom::perturb_camera(cams[v], d);
  }
  return cams;
}

scene::PredictedSmpl predicted_smpl(const Persons& pr, Index q) {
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
  return {go, bp, betas, tr, double(pr.out.scale.value()[q])};
}

void write_predictions(const std::string& dir, const Stage3Scene& s, std::span<const geom::Camera> cams,
                       std::vector<scene::PredictedPerson> persons, bool with_instances) {
  scene::Predictions p;
  p.scene = s.name;
  p.cameras.assign(cams.begin(), cams.end());
  p.persons = std::move(persons);
  if (with_instances)
    for (std::size_t v = 0; v < s.views.size(); ++v) {
      const std::string rel = "views/" + s.views[v].camera.name + "/instances.png";
      std::filesystem::create_directories(dir + "/views/" + s.views[v].camera.name);
      scene::write_instance_map(dir + "/" + rel, s.inst.view_maps[v]);
      p.view_instances[s.views[v].camera.name] = rel;
    }
  scene::write_predictions(dir + "/predictions.json", p);
}

std::vector<PersonOut> persons_out(const Persons& pr, Index num_vertices) {
  std::vector<PersonOut> out;
  const Index J = smpl::kNumJoints;
  for (std::size_t q = 0; q < pr.ids.size(); ++q) {
    PersonOut p;
    p.id = pr.ids[q];
    p.smpl = predicted_smpl(pr, Index(q));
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

std::vector<scene::PredictedPerson> predicted_persons(const std::vector<PersonOut>& ps) {
  std::vector<scene::PredictedPerson> a;
  for (const PersonOut& p : ps) a.push_back({p.id, p.smpl, p.joints});
  return a;
}

// person_fit: the views' detections a person is fitted to. In each view, the person's region is where the
// instance map `maps[v]` holds its label (the predicted maps of the clusters), and its detection the one of the
// instances.png region covering most of it; with maps = nullptr (the association oracle, persons by the 3D labels),
// the detection of the instance id equal to the label. Throws std::runtime_error naming the file when a view has no
// keypoints2d.json.
std::vector<smpl::JointObservation> person_observations(const Stage3Scene& s,
                                                        const std::vector<scene::InstanceMap>* maps, int label) {
  std::vector<smpl::JointObservation> obs;
  for (std::size_t v = 0; v < s.views.size(); ++v) {
    const ViewData& vd = s.views[v];
    if (!vd.detections)
      throw std::runtime_error(
          s.dir + "/views/" + vd.camera.name +
          "/keypoints2d.json: missing; person_fit needs the 2D keypoint detections of every "
          "view (mvhr synth writes them since synth.detections; test_time.person_fit.enabled: false runs "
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

smpl::Articulation articulation_of(const PersonOut& p, const smpl::BodyModel<float>& body) {
  if (p.smpl.global_orient.size() != 3 || p.smpl.body_pose.size() != 3 * (smpl::kNumJoints - 1))
    throw std::logic_error("articulation_of: person " + std::to_string(p.id) + " has no axis-angle pose");
  smpl::Articulation a;
  a.parents = body.parents;
  for (int k = 0; k < smpl::kNumJoints; ++k) {
    const double* r = k == 0 ? p.smpl.global_orient.data() : p.smpl.body_pose.data() + 3 * (k - 1);
    const Eigen::Matrix3d R = geom::axis_angle_to_matrix(Eigen::Vector3d(r[0], r[1], r[2]));
    a.global[std::size_t(k)] = k == 0 ? R : Eigen::Matrix3d(a.global[std::size_t(a.parents[std::size_t(k)])] * R);
  }
  return a;
}

void apply_correction(PersonOut& p, const smpl::BodyCorrection& c, const smpl::BodyModel<float>& body) {
  if (!c.pose.empty()) {  // the articulation first: the body posed again with the corrected local rotations
    if (c.pose.size() != std::size_t(smpl::kNumJoints))
      throw std::logic_error("apply_correction: a pose correction of " + std::to_string(c.pose.size()) + " joints");
    for (int k = 1; k < smpl::kNumJoints; ++k) {
      double* r = p.smpl.body_pose.data() + 3 * (k - 1);
      const Eigen::Matrix3d R = geom::axis_angle_to_matrix(Eigen::Vector3d(r[0], r[1], r[2])) *
                                geom::axis_angle_to_matrix(c.pose[std::size_t(k)]);
      const Eigen::Vector3d w = geom::matrix_to_axis_angle(R);
      for (int a = 0; a < 3; ++a) r[a] = w[a];
    }
    ad::Tapef tape;
    auto guard = tape.no_grad();
    ad::Tensorf pose(ad::Shape{1, 3 * smpl::kNumJoints}), betas(ad::Shape{1, Index(body.num_betas)}),
        transl(ad::Shape{1, 3}), scale(ad::Shape{1, 1});
    for (int a = 0; a < 3; ++a) pose[a] = float(p.smpl.global_orient[std::size_t(a)]);
    for (std::size_t i = 0; i < p.smpl.body_pose.size(); ++i) pose[Index(3 + i)] = float(p.smpl.body_pose[i]);
    for (std::size_t i = 0; i < p.smpl.betas.size() && Index(i) < body.num_betas; ++i)
      betas[Index(i)] = float(p.smpl.betas[i]);
    for (int a = 0; a < 3; ++a) transl[a] = float(p.smpl.transl[std::size_t(a)]);
    scale[0] = float(p.smpl.scale);
    const smpl::BodyOutputs<float> o =
        smpl::body_forward(body, smpl::BodyInputs<float>{tape.constant(pose), tape.constant(betas),
                                                         tape.constant(transl), tape.constant(scale)});
    for (Index r = 0; r < smpl::kNumJoints; ++r)
      for (int a = 0; a < 3; ++a) p.joints(r, a) = o.joints.value()[r * 3 + a];
    for (Index r = 0; r < p.vertices.rows(); ++r)
      for (int a = 0; a < 3; ++a) p.vertices(r, a) = o.vertices.value()[r * 3 + a];
  }
  const Eigen::Vector3d pelvis = p.joints.row(0).transpose();
  const double scale = p.smpl.scale;
  Eigen::Vector3d transl, go;
  for (int a = 0; a < 3; ++a) transl[a] = p.smpl.transl[std::size_t(a)], go[a] = p.smpl.global_orient[std::size_t(a)];
  const Eigen::Vector3d j0 = (pelvis - transl) / scale;  // the rest pelvis, s·J_0(β) + transl = pelvis
  const double scale2 = scale * std::exp(c.log_scale);
  const Eigen::Vector3d transl2 = c.apply(pelvis) - scale2 * j0;
  const Eigen::Vector3d go2 = geom::matrix_to_axis_angle(c.R * geom::axis_angle_to_matrix(go));
  p.joints = c.apply(p.joints);
  p.vertices = c.apply(p.vertices);
  p.smpl.scale = scale2;
  p.smpl.transl = {transl2.x(), transl2.y(), transl2.z()};
  p.smpl.global_orient = {go2.x(), go2.y(), go2.z()};
}

// person_fit over a scene's predicted persons (labels as in person_observations), through `cameras`.
std::vector<geom::Camera> fit_persons(std::vector<PersonOut>& persons, const Stage3Scene& s,
                                      std::span<const geom::Camera> cameras,
                                      const std::vector<scene::InstanceMap>* maps, const smpl::PersonFitOptions& o,
                                      const smpl::BodyModel<float>& body) {
  std::vector<smpl::BodyObservations> bodies;
  std::vector<std::size_t> fitted;  // the persons behind `bodies`
  for (std::size_t i = 0; i < persons.size(); ++i) {
    PersonOut& p = persons[i];
    std::vector<smpl::JointObservation> obs = person_observations(s, maps, p.id);
    std::optional<smpl::Articulation> a;
    if (o.pose_prior_deg > 0) a = articulation_of(p, body);
    const smpl::BodyCorrection c =
        smpl::fit_person(p.joints, p.joints.row(0).transpose(), cameras, obs, o, a ? &*a : nullptr);
    if (!c.fitted) continue;
    apply_correction(p, c, body);
    bodies.push_back({p.joints, p.joints.row(0).transpose(), std::move(obs)});
    fitted.push_back(i);
  }
  if (!o.cameras || bodies.empty()) return {cameras.begin(), cameras.end()};
  const smpl::CameraFit f = smpl::fit_cameras(cameras, bodies, o);
  if (!f.fitted) return {cameras.begin(), cameras.end()};
  for (std::size_t b = 0; b < bodies.size(); ++b)
    if (f.bodies[b].fitted) apply_correction(persons[fitted[b]], f.bodies[b], body);
  return f.cameras;
}

// Reconstruction (lifting, aggregation, sampling, the first decode) of a bundle, with its time in seconds (the
// registration of the views, when on, included: infer_scene moves it to refinement).
std::pair<Stage2Scene, double> reconstruct(const Stage3Options& o, const scene::SceneBundle& bundle,
                                           const std::string& dir) {
  const auto t0 = std::chrono::steady_clock::now();
  fusion::AggregateOptions fusion = o.model.fusion;
  fusion.merge_radius = o.test_time.merge_radius;
  Stage2Scene c = make_stage2_scene(o.model, sample_from_bundle(bundle, dir, o.data, fusion), nullptr);
  return {std::move(c), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()};
}

// The rest of feed-forward inference on a reconstructed scene (`reconstruction_s`: the time reconstruct took).
InferredScene infer_scene(const Stage3Model& m, const smpl::BodyModel<float>& body, const Stage3Options& o,
                          Stage2Scene c, double reconstruction_s, ad::Tapef& tape) {
  using clock = std::chrono::steady_clock;
  auto secs = [](clock::time_point a, clock::time_point b) { return std::chrono::duration<double>(b - a).count(); };
  InferredScene r;
  // Registering the views (fusion.registration) refines the cameras: timed as refinement, not reconstruction.
  const double registration_s = c.s1.sample.registration.seconds;
  reconstruction_s -= registration_s;
  const auto t1 = clock::now();
  r.scene = make_stage3_scene(o, std::move(c), m.base, tape);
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
  const auto t3b = clock::now();
  r.feed_forward_persons = r.persons;
  r.feed_forward_cameras = r.cameras;
  if (o.test_time.person_fit.enabled)
    r.cameras = fit_persons(r.persons, r.scene, r.cameras, &r.scene.inst.view_maps, o.test_time.person_fit, body);
  const auto t4 = clock::now();
  // make_stage3_scene holds the second decode (with the enhanced features) and the instances: it is counted as
  // segmentation; lifting, aggregation, sampling and the first decode are reconstruction.
  Index human = 0;
  for (Index t = 0; t < r.scene.h.numel(); ++t) human += r.scene.h[t] > float(o.model.sampling.tau_h);
  const splat::RasterizeStats& ms = r.scene.inst.map_stats;
  r.timing = {
      {"views", r.scene.views.size()},
      {"tokens", r.scene.h.numel()},
      {"human_tokens", human},
      {"instance_maps", {{"gaussians", ms.visible}, {"tile_pairs", ms.intersections}, {"pixel_pairs", ms.pairs}}},
      {"stages_s",
       {{"reconstruction", reconstruction_s},
        {"segmentation", secs(t1, t2)},
        {"regression", secs(t2, t3)},
        {"refinement", registration_s + secs(t3, t4)}}},
      // the refinement's steps: registering the views, the photometric camera refinement, the person fit
      {"test_time_s",
       {{"registration", registration_s}, {"camera_refinement", secs(t3, t3b)}, {"person_fit", secs(t3b, t4)}}},
      {"total_s", reconstruction_s + registration_s + secs(t1, t4)},
      {"peak_rss_mb", peak_rss_mb()}};
  return r;
}

namespace {

// A skeleton of 2D joints (nullopt: not drawn) with the body model's parents when the joint count matches.
void draw_skeleton(cv::Mat& img, const std::vector<std::optional<cv::Point2d>>& uv, const std::array<int, 24>& parents,
                   const cv::Scalar& colour, int thickness) {
  if (uv.size() == parents.size())
    for (std::size_t j = 1; j < uv.size(); ++j) {
      const int p = parents[j];
      if (p >= 0 && uv[j] && uv[std::size_t(p)])
        cv::line(img, *uv[j], *uv[std::size_t(p)], colour, thickness, cv::LINE_AA);
    }
  for (const auto& q : uv)
    if (q) cv::circle(img, *q, thickness + 1, cv::Scalar(255, 255, 255), cv::FILLED, cv::LINE_AA);
}

}  // namespace

cv::Mat overlay_image(const InferredScene& r, const scene::SceneBundle& bundle, const smpl::SmplModelData& body,
                      std::size_t v) {
  const scene::BundleView& view = bundle.views[v];
  // Drawn at 512 px or more on the long side: small inputs are upscaled first.
  const int W = view.image.cols, H = view.image.rows;
  const int s = scene::upscale_factor(W, H, 512);
  cv::Mat base;
  cv::cvtColor(view.image, base, cv::COLOR_RGB2BGR);
  cv::resize(base, base, cv::Size(W * s, H * s), 0, 0, cv::INTER_LINEAR);
  const geom::Camera cam = r.cameras[v].resized(W * s, H * s);
  const double font = 0.45 + 0.1 * s;
  // Prediction panel: each body as a filled, tinted silhouette (z-buffered across persons) with its outline, its
  // skeleton and its id.
  cv::Mat pred = base.clone();
  const std::size_t n = std::size_t(W * s) * std::size_t(H * s);
  std::vector<float> depth(n, std::numeric_limits<float>::infinity());
  std::vector<int> owner(n, -1);
  for (std::size_t q = 0; q < r.persons.size(); ++q) {
    const scene::RasterLayer layer = scene::rasterize_mesh(cam, r.persons[q].vertices, body.faces);
    for (std::size_t k = 0; k < n; ++k)
      if (layer.covered(k) && layer.depth[k] < depth[k]) depth[k] = layer.depth[k], owner[k] = int(q);
  }
  for (int i = 0; i < pred.rows; ++i)
    for (int j = 0; j < pred.cols; ++j) {
      const int q = owner[std::size_t(i) * std::size_t(pred.cols) + std::size_t(j)];
      if (q < 0) continue;
      const cv::Scalar c = scene::id_colour(r.persons[std::size_t(q)].id);
      cv::Vec3b& px = pred.at<cv::Vec3b>(i, j);
      const bool edge = (i > 0 && owner[std::size_t(i - 1) * pred.cols + j] != q) ||
                        (j > 0 && owner[std::size_t(i) * pred.cols + j - 1] != q) ||
                        (i + 1 < pred.rows && owner[std::size_t(i + 1) * pred.cols + j] != q) ||
                        (j + 1 < pred.cols && owner[std::size_t(i) * pred.cols + j + 1] != q);
      const double a = edge ? 1.0 : 0.45;
      for (int ch = 0; ch < 3; ++ch) px[ch] = cv::saturate_cast<std::uint8_t>((1 - a) * px[ch] + a * c[ch]);
    }
  for (const PersonOut& p : r.persons) {
    std::vector<std::optional<cv::Point2d>> uv;
    for (Index j = 0; j < p.joints.rows(); ++j) {
      const std::optional<Eigen::Vector2d> q = cam.project(p.joints.row(j).transpose());
      uv.push_back(q ? std::optional<cv::Point2d>(cv::Point2d(q->x(), q->y())) : std::nullopt);
    }
    draw_skeleton(pred, uv, body.parents, scene::id_colour(p.id), std::max(1, s));
    const std::size_t head = uv.size() > 15 ? 15 : 0;
    if (!uv.empty() && uv[head])
      scene::draw_label(pred, "id " + std::to_string(p.id), *uv[head] + cv::Point2d(6, -6), font,
                        scene::id_colour(p.id));
  }
  scene::draw_label(
      pred, "prediction (" + std::to_string(r.persons.size()) + (r.persons.size() == 1 ? " person)" : " persons)"),
      {8, int(22 * font / 0.55)}, font, cv::Scalar(255, 255, 255));
  // Ground-truth panel: the true 2D joints of gt/keypoints2d.json (visible ones), with their ids.
  const auto gt = bundle.keypoints2d.find(view.name);
  if (gt == bundle.keypoints2d.end() || gt->second.empty()) return pred;
  cv::Mat truth = base.clone();
  for (const auto& [id, joints] : gt->second) {
    std::vector<std::optional<cv::Point2d>> uv;
    for (const scene::Keypoint2d& k : joints)
      uv.push_back(k.visible ? std::optional<cv::Point2d>(cv::Point2d(k.u * s, k.v * s)) : std::nullopt);
    draw_skeleton(truth, uv, body.parents, scene::id_colour(id), std::max(1, s));
    const std::size_t head = uv.size() > 15 ? 15 : 0;
    if (!uv.empty() && uv[head])
      scene::draw_label(truth, "id " + std::to_string(id), *uv[head] + cv::Point2d(6, -6), font, scene::id_colour(id));
  }
  scene::draw_label(truth, "ground truth: 2D joints (ids are the dataset's)", {8, int(22 * font / 0.55)}, font,
                    cv::Scalar(255, 255, 255));
  cv::Mat both;
  cv::hconcat(pred, truth, both);
  return both;
}

// Every file of a scene's prediction folder: predictions.json, instance maps, meshes (OBJ), Gaussians (PLY),
// overlays (PNG) and timing.json.
void write_inferred(const std::string& dir, const InferredScene& r, const scene::SceneBundle& bundle,
                    const smpl::SmplModelData& body) {
  write_predictions(dir, r.scene, r.cameras, predicted_persons(r.persons), true);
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
  // Overlays: per view, the predicted bodies over the image (and the ground-truth 2D joints beside, when the
  // bundle has them), with the refined cameras.
  std::filesystem::create_directories(dir + "/overlays");
  for (std::size_t v = 0; v < bundle.views.size() && v < r.cameras.size(); ++v)
    scene::write_png(dir + "/overlays/" + bundle.views[v].name + ".png", overlay_image(r, bundle, body, v));
  write_file_atomic(dir + "/timing.json", r.timing.dump(1) + "\n");
}

// The model of `o` (whose spec is the checkpoint's) with the stage-3 checkpoint's parameters.
Stage3Model load_for_inference(const Stage3Options& o, const std::string& checkpoint, Index F, Index G) {
  const ad::Checkpoint ck = ad::Checkpoint::load(checkpoint);
  Stage3Model m(o, F, G);
  const ad::InitFromReport r = ad::init_from(ck, m.base.store);
  check_checkpoint_parts(o.model, 3, r.new_in_model, checkpoint);
  if (!r.new_in_model.empty())
    throw std::runtime_error(checkpoint + ": the checkpoint lacks parameter '" + r.new_in_model.front() + "'");
  return m;
}

struct Pipeline::Impl {
  Stage3Options o;
  std::string checkpoint;
  smpl::SmplModelData body_data;
  smpl::BodyModel<float> body;
  std::optional<Stage3Model> m;
  ad::Tapef tape;
  Impl(const Stage3Options& options, const std::string& ck)
      : o(with_spec(options, ck)),
        checkpoint(ck),
        body_data(smpl::load_smpl_model(options.data.body_model_path())),
        body(body_data) {}
  // The options with the model the checkpoint's spec describes (every part of the spec, stage 3's included); with
  // no checkpoint (untrained networks, for the runtime study) the options' own spec with every part.
  static Stage3Options with_spec(Stage3Options o, const std::string& ck) {
    if (ck.empty()) {
      o.model.stages = 3;
      return o;
    }
    const ModelSpec spec = read_model_spec(ck);
    if (spec.stages != 3)
      throw std::runtime_error(ck + ": its model spec holds " + std::to_string(spec.stages) +
                               " stage part(s); inference needs a stage-3 checkpoint");
    // The config's own part (stage 3's sections) must be the checkpoint's: the model is built from the checkpoint.
    const std::vector<std::string> diffs = model_part_differences(o.model, spec, 3);
    if (!diffs.empty()) {
      std::string msg = ck +
                        ": the config's model sections differ from the checkpoint's model spec (inference "
                        "builds the model from the checkpoint; use its run's config.yaml or drop the keys):";
      for (const std::string& d : diffs) msg += "\n  " + d;
      throw std::runtime_error(msg);
    }
    o.model = spec;
    return o;
  }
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
  auto [c, reconstruction_s] = reconstruct(x.o, bundle, dir);
  if (!x.m) {  // the feature widths come from the first scene
    if (x.checkpoint.empty())
      x.m.emplace(x.o, c.s1.f.cols(), c.samples.g.cols());
    else
      x.m.emplace(load_for_inference(x.o, x.checkpoint, c.s1.f.cols(), c.samples.g.cols()));
  }
  const InferredScene r = infer_scene(*x.m, x.body, x.o, std::move(c), reconstruction_s, x.tape);
  if (!out_dir.empty()) write_inferred(out_dir + "/" + r.scene.name, r, bundle, x.body_data);
  return {r.scene.name, int(r.persons.size()), r.timing};
}

InferResult run_inference(const Stage3Options& o, const std::string& checkpoint,
                          const std::vector<std::string>& bundle_dirs, const std::string& out_dir, bool viewer) {
  if (bundle_dirs.empty()) throw std::runtime_error("mvhr infer: no scenes to run");
  if (checkpoint.empty()) throw std::runtime_error("mvhr infer: no checkpoint given");
  if (o.ablation == Stage3Ablation::kNoUnified)
    throw std::invalid_argument(
        "mvhr infer: ablation: no_unified (the ablation without the unified 3D feature space) has no feed-forward "
        "inference: it pools per view over the 3D labels; its evaluation is stage 3's own (the run's metrics.json)");
  set_thread_count(o.train.threads, "train.threads");
  Pipeline pipe(o, checkpoint);
  InferResult res;
  res.out_dir = out_dir;
  // In a job of several ranks, rank r runs every N-th scene from the r-th (each writes its scenes' folders) and
  // the times are summed over the ranks.
  double sums[3] = {0, 0, 0};  // total, feed-forward, scenes
  if (viewer && !viewer::three_js_installed()) {
    MVHR_LOG(WARN) << "infer: no viewer.html: three.js is not at " << viewer::three_js_dir()
                   << " (Debian package libjs-three: bash scripts/install-deps.sh; --no-viewer silences this)";
    viewer = false;
  }
  for (std::size_t k = std::size_t(mpi::rank()); k < bundle_dirs.size(); k += std::size_t(mpi::size())) {
    const PipelineOutput r = pipe.run(Pipeline::read(bundle_dirs[k]), bundle_dirs[k], out_dir);
    if (viewer) {  // the page is a convenience: a scene it cannot show is a warning, not the end of the run
      const std::string dir = out_dir + "/" + r.scene;
      try {
        res.viewers.push_back(viewer::write_viewer(dir, dir + "/viewer.html").path);
      } catch (const std::exception& e) {
        MVHR_LOG(WARN) << "infer: " << dir << ": no viewer.html: " << e.what();
      }
    }
    const double total = r.timing["total_s"].get<double>();
    sums[0] += total;
    sums[1] += total - r.timing["stages_s"]["refinement"].get<double>();
    sums[2] += 1;
    MVHR_LOG(INFO) << "infer " << k + 1 << "/" << bundle_dirs.size() << " " << r.scene << ": " << r.persons
                   << (r.persons == 1 ? " person, " : " persons, ") << total << " s";
  }
  mpi::sum_in_rank_order(std::span<double>(sums));
  res.scenes = int(sums[2]);
  res.mean_total_s = sums[0] / sums[2];
  res.mean_feedforward_s = sums[1] / sums[2];
  return res;
}

}  // namespace mvhr::train
