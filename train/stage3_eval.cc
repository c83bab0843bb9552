#include "train/stage3_eval.h"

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
#include "scene/ground_truth.h"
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
#include "util/text.h"

#include "train/stage3_infer.h"
#include "train/stage3_loss.h"
#include "util/mpi.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

// Baseline (a): DLT per joint over the estimated cameras of 2D detections, dropped where occluded (confidence
// below 1/2); joints seen in fewer than two views take the mean of the triangulated ones. The detections are the
// views' keypoints2d.json (`simulated` false: the instance id of a ground-truth person is its id) or the
// ground-truth keypoints with Gaussian noise of noise_px drawn here.
std::vector<scene::PredictedPerson> triangulation_persons(const Stage3Scene& s, bool simulated, double noise_px,
                                                          std::mt19937_64& rng) {
  std::normal_distribution<double> n01(0, 1);
  std::vector<geom::Camera> cams;
  for (const ViewData& v : s.views) cams.push_back(v.camera);
  std::vector<scene::PredictedPerson> persons;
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
                                   "/keypoints2d.json: missing; baseline.keypoints: detections triangulates the "
                                   "views' 2D detections (baseline.keypoints: simulated draws them from gt/)");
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
    const geom::TriangulatedJoints t = geom::triangulate_joints(cams, kps, vis);
    if (t.num_ok() < 2) continue;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (Index j = 0; j < J; ++j)
      if (t.ok[std::size_t(j)]) mean += t.points.row(j).transpose();
    mean /= t.num_ok();
    Eigen::MatrixX3d pts = t.points;
    for (Index j = 0; j < J; ++j)
      if (!t.ok[std::size_t(j)]) pts.row(j) = mean.transpose();
    persons.push_back({id, std::nullopt, pts});
  }
  return persons;
}

namespace {

std::optional<double> num(const nlohmann::json& m, const char* key) {
  if (!m.contains(key) || !m[key].is_number()) return std::nullopt;
  return m[key].get<double>();
}

std::string cell(const std::optional<double>& v, double scale = 1, int digits = 1) {
  return table_cell(v, scale, digits);
}

// The constant mean-pose baseline: the Procrustes mean of the training split's persons (the scenes stage 3 trains
// on; persons with invalid joints left out), scored by PA-MPJPE against every person of the evaluated scenes (their
// valid joints), per scene over its persons' joints and then
// averaged over the scenes, as metrics.json averages them. PA-MPJPE is null without training persons.
nlohmann::json mean_pose_baseline(const Stage3Options& o, const std::vector<std::string>& eval_names) {
  std::vector<eval::Joints> train;
  for (const std::string& n : read_split(o.data.dir, "train", o.data.max_train_scenes))
    for (const auto& p : scene::read_scene_ground_truth(o.data.dir + "/" + n).persons)
      if (p.all_joints_valid()) train.push_back(p.joints3d);  // the mean is of complete poses
  nlohmann::json out = {{"training_persons", train.size()}, {"scenes", nlohmann::json::object()}};
  if (train.empty()) {
    out["mean"] = {{"PA-MPJPE", nullptr}};
    return out;
  }
  const eval::Joints mean = eval::procrustes_mean_pose(train);
  double sum = 0;
  int scenes = 0;
  for (const std::string& n : eval_names) {
    std::vector<eval::Joints> gt;
    std::vector<eval::JointMask> valid;
    for (const auto& p : scene::read_scene_ground_truth(o.data.dir + "/" + n).persons) {
      gt.push_back(p.joints3d);
      valid.push_back(p.joints_valid);
    }
    if (gt.empty() || gt[0].rows() != mean.rows()) continue;
    const double pa = eval::pa_mpjpe_of_pose(mean, gt, valid);
    out["scenes"][n] = {{"PA-MPJPE", pa}};
    sum += pa;
    ++scenes;
  }
  out["mean"] = {{"PA-MPJPE", scenes ? nlohmann::json(sum / scenes) : nlohmann::json(nullptr)}};
  return out;
}

}  // namespace

void evaluate_stage3(const Stage3Options& o, const Stage3Model& m, const smpl::BodyModel<float>& body,
                     const smpl::SmplModelData& body_data, const RunDir& run, std::int64_t steps_done, ad::Tapef& tape,
                     Stage3Result& res) {
  const std::vector<std::string> eval_names = read_eval_split(o.data, o.eval_split);
  const std::string pred_dir = run.file("predictions"), tri_dir = run.file("baselines/triangulation"),
                    raw_dir = run.file("baselines/no_refinement"), lab_dir = run.file("baselines/gt_labels"),
                    ff_dir = run.file("baselines/feed_forward"), reg_dir = run.file("baselines/registered"),
                    tri_ff_dir = run.file("baselines/triangulation_feed_forward");
  const bool fitted = o.test_time.person_fit.enabled;
  const bool registered = o.data.registration.enabled;
  // The feed-forward model alone: the views as the backbone gives them, no test-time step. Run apart whenever a
  // test-time step is on, so that its row and its time are the network's own.
  const bool test_time = fitted || registered || o.test_time.refine.enabled;
  Stage3Options feed_forward = o;
  feed_forward.data.registration.enabled = false;
  feed_forward.test_time.person_fit.enabled = false;
  feed_forward.test_time.refine.enabled = false;
  if (o.ablation == Stage3Ablation::kNoUnified) {
    if (!mpi::is_root()) return;  // scored by rank 0 alone
    // Each view's own tokens, persons by that view's 3D labels; joints averaged across views per person.
    std::map<std::string, std::map<int, std::vector<Eigen::MatrixX3d>>> joints;
    std::map<std::string, std::vector<geom::Camera>> cameras;
    for (Stage2Scene& c : load_view_scenes(o, eval_names)) {
      const std::string name = c.s1.sample.name;
      cameras[name].push_back(c.s1.sample.views[0].camera);
      Stage3Scene s = make_training_scene(o, std::move(c), m.base, tape);
      tape.reset();
      auto guard = tape.no_grad();
      const Persons pr = predict_persons(tape, m, body, s, s.labels3d, s.num_gt_labels);
      for (const PersonOut& p : persons_out(pr, body.num_vertices)) joints[name][p.id].push_back(p.joints);
      tape.reset();
    }
    for (const auto& [name, cams] : cameras) {
      std::vector<scene::PredictedPerson> persons;
      for (const auto& [id, js] : joints[name]) {
        Eigen::MatrixX3d mean = Eigen::MatrixX3d::Zero(js[0].rows(), 3);
        for (const Eigen::MatrixX3d& j : js) mean += j / double(js.size());
        persons.push_back({id, std::nullopt, mean});
      }
      Stage3Scene s;
      s.name = name;
      write_predictions(pred_dir + "/" + name, s, cams, persons, false);
    }
    const nlohmann::json ours = eval::evaluate(pred_dir, o.data.dir, o.scoring, false, eval_names);
    write_file_atomic(run.file("metrics.json"), ours.dump(1) + "\n");
    res.ca_mpjpe = num(ours["mean"], "CA-MPJPE");
    res.ga_mpjpe = num(ours["mean"], "GA-MPJPE");
    res.pa_mpjpe = num(ours["mean"], "PA-MPJPE");
    std::ostringstream md;
    md << "# " << o.name << ": stage 3 without the unified 3D feature space (ablation)\n\n"
       << "Split `" << o.eval_split << "` of `" << o.data.dir << "`, " << cameras.size() << " scenes, " << steps_done
       << " training steps on per-view tokens; persons by the 3D labels, joints averaged across "
       << "views in the estimated frame. MPJPE in mm.\n\n"
       << "| method | CA-MPJPE | GA-MPJPE | PA-MPJPE |\n|---|---|---|---|\n"
       << "| w/o unified 3D feature space | " << cell(res.ca_mpjpe, 1000) << " | " << cell(res.ga_mpjpe, 1000) << " | "
       << cell(res.pa_mpjpe, 1000) << " |\n";
    write_file_atomic(run.file("metrics.md"), md.str());
    write_stage_record(
        run, 3, o.name,
        {{result::kMetrics, "metrics.json"}, {"metrics_md", "metrics.md"}, {result::kPredictions, "predictions"}});
    return;
  }
  // In a job of several ranks, rank r runs every N-th scene from the r-th, writing its folders; rank 0 then gathers
  // the timings (in scene order) and scores the whole split.
  nlohmann::json timings = nlohmann::json::array(), ff_timings = nlohmann::json::array();
  for (std::size_t k = std::size_t(mpi::rank()); k < eval_names.size(); k += std::size_t(mpi::size())) {
    const std::string& name = eval_names[k];
    const std::string dir = o.data.dir + "/" + name;
    // The simulated detections' noise of the triangulation baseline: drawn per scene, so that the split into ranks
    // does not change it.
    std::mt19937_64 rng(std::uint64_t(o.train.seed) + 31 + 1000003 * std::uint64_t(k));
    const scene::SceneBundle bundle = scene::read_bundle(dir);
    if (test_time) {
      auto [c0, t0] = reconstruct(feed_forward, bundle, dir);
      InferredScene f = infer_scene(m, body, feed_forward, std::move(c0), t0, tape);
      write_predictions(ff_dir + "/" + f.scene.name, f.scene, f.cameras, predicted_persons(f.persons), false);
      ff_timings.push_back(f.timing);
      if (registered) {  // the triangulation over the cameras the feed-forward model has
        attach_ground_truth(f.scene, bundle.persons, bundle.keypoints2d, bundle.gt_cameras, bundle.frame,
                            o.loss.targets_frame == TargetsFrame::kCameraAlignment);
        std::mt19937_64 rng_ff(std::uint64_t(o.train.seed) + 37 + 1000003 * std::uint64_t(k));
        write_predictions(tri_ff_dir + "/" + f.scene.name, f.scene, bundle.cameras,
                          triangulation_persons(f.scene, o.baseline.keypoints == BaselineKeypoints::kSimulated,
                                                o.baseline.noise_px, rng_ff),
                          false);
      }
    }
    auto [c, reconstruction_s] = reconstruct(o, bundle, dir);
    InferredScene r = infer_scene(m, body, o, std::move(c), reconstruction_s, tape);
    write_inferred(pred_dir + "/" + r.scene.name, r, bundle, body_data);
    timings.push_back(r.timing);
    Stage3Scene& s = r.scene;
    attach_ground_truth(s, bundle.persons, bundle.keypoints2d, bundle.gt_cameras, bundle.frame,
                        o.loss.targets_frame == TargetsFrame::kCameraAlignment);
    std::vector<geom::Camera> est;
    for (const ViewData& v : s.views) est.push_back(v.camera);
    // The backbone's cameras as they came (before fusion.registration and test-time refinement; view 0, the
    // frame, is never moved, so the persons stay where they are).
    write_predictions(raw_dir + "/" + s.name, s, bundle.cameras, predicted_persons(r.persons), false);
    if (fitted && registered)  // the registered views without the person fit
      write_predictions(reg_dir + "/" + s.name, s, r.feed_forward_cameras, predicted_persons(r.feed_forward_persons),
                        false);
    write_predictions(
        tri_dir + "/" + s.name, s, est,
        triangulation_persons(s, o.baseline.keypoints == BaselineKeypoints::kSimulated, o.baseline.noise_px, rng),
        false);
    {  // the association oracle: persons pooled over the 3D labels (mask majority), as in training
      tape.reset();
      auto guard = tape.no_grad();
      const Persons pr = predict_persons(tape, m, body, s, s.labels3d, s.num_gt_labels);
      std::vector<PersonOut> ps = persons_out(pr, body.num_vertices);
      if (fitted) {  // through the method's cameras, as they came out of its own fit
        smpl::PersonFitOptions fit = o.test_time.person_fit;
        fit.cameras = false;
        fit_persons(ps, s, r.cameras, nullptr, fit, body);
      }
      write_predictions(lab_dir + "/" + s.name, s, r.cameras, predicted_persons(ps), false);
      tape.reset();
    }
  }
  if (mpi::size() > 1) {  // every rank's timings at rank 0, in scene order (the scenes' files are written)
    const auto in_scene_order = [&](const nlohmann::json& mine) {
      const std::vector<std::string> parts = mpi::gather(mine.dump());
      nlohmann::json all = nlohmann::json::array();
      if (!mpi::is_root()) return all;
      std::vector<nlohmann::json> per_rank;
      for (const std::string& t : parts) per_rank.push_back(nlohmann::json::parse(t));
      for (std::size_t k = 0; k < eval_names.size(); ++k) {
        const nlohmann::json& from = per_rank[k % per_rank.size()];
        const std::size_t at = k / per_rank.size();
        if (at >= from.size())
          throw std::runtime_error("stage 3 evaluation: rank " + std::to_string(k % per_rank.size()) +
                                   " sent no timing for scene " + eval_names[k] + " (the ranks disagree on the split)");
        all.push_back(from[at]);
      }
      return all;
    };
    timings = in_scene_order(timings);
    ff_timings = in_scene_order(ff_timings);
    if (!mpi::is_root()) return;
  }
  nlohmann::json ours = eval::evaluate(pred_dir, o.data.dir, o.scoring, false, eval_names);
  const nlohmann::json before = eval::evaluate(raw_dir, o.data.dir, o.scoring, false, eval_names);
  const nlohmann::json tri = eval::evaluate(tri_dir, o.data.dir, o.scoring, false, eval_names);
  const nlohmann::json lab = eval::evaluate(lab_dir, o.data.dir, o.scoring, false, eval_names);
  nlohmann::json ff = test_time ? eval::evaluate(ff_dir, o.data.dir, o.scoring, false, eval_names) : nlohmann::json();
  // Seconds per scene (timing.json means): the whole pass for ours, the network alone for the feed-forward row.
  auto mean_total = [](const nlohmann::json& ts) {
    double sum = 0;
    for (const nlohmann::json& t : ts) sum += t["total_s"].get<double>();
    return ts.empty() ? nlohmann::json(nullptr) : nlohmann::json(sum / double(ts.size()));
  };
  ours["seconds_per_scene"] = mean_total(timings);
  if (test_time) ff["seconds_per_scene"] = mean_total(ff_timings);
  const nlohmann::json reg =
      fitted && registered ? eval::evaluate(reg_dir, o.data.dir, o.scoring, false, eval_names) : nlohmann::json();
  const nlohmann::json mean_pose = mean_pose_baseline(o, eval_names);
  const nlohmann::json tri_ff =
      test_time && registered ? eval::evaluate(tri_ff_dir, o.data.dir, o.scoring, false, eval_names) : nlohmann::json();
  if (test_time && registered)
    write_file_atomic(run.file("baselines/triangulation_feed_forward/metrics.json"), tri_ff.dump(1) + "\n");
  write_file_atomic(run.file("baselines/gt_labels/metrics.json"), lab.dump(1) + "\n");
  if (test_time) write_file_atomic(run.file("baselines/feed_forward/metrics.json"), ff.dump(1) + "\n");
  if (fitted && registered) write_file_atomic(run.file("baselines/registered/metrics.json"), reg.dump(1) + "\n");
  write_file_atomic(run.file("baselines/mean_pose/metrics.json"), mean_pose.dump(1) + "\n");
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
     << "Split `" << o.eval_split << "` of `" << o.data.dir << "`, " << eval_names.size() << " scenes, " << steps_done
     << " training steps. MPJPE and s-TE in mm; AE in degrees; s-CCA@10 and AUC@10 in %.\n\n"
     << "| method | s per scene | CA-MPJPE | GA-MPJPE | PA-MPJPE | non-severe CA | severe CA | AE | s-TE | s-CCA@10 "
        "| AUC@10 |\n"
     << "|---|---|---|---|---|---|---|---|---|---|---|\n";
  // Mean seconds per scene of a pass: its total, or the total less its test-time steps (plus the registration).
  auto seconds = [](const nlohmann::json& ts, bool with_refinement, bool with_registration) {
    if (ts.empty()) return std::optional<double>();
    double sum = 0;
    for (const nlohmann::json& t : ts) {
      double x = t["total_s"].get<double>();
      if (!with_refinement) x -= t["stages_s"]["refinement"].get<double>();
      if (!with_refinement && with_registration) x += t["test_time_s"]["registration"].get<double>();
      sum += x;
    }
    return std::optional<double>(sum / double(ts.size()));
  };
  auto row = [&](const std::string& name, const nlohmann::json& all, std::optional<double> secs) {
    const nlohmann::json& m0 = all["mean"];
    md << "| " << name << " | " << cell(secs, 1, 3) << " | " << cell(num(m0, "CA-MPJPE"), 1000) << " | "
       << cell(num(m0, "GA-MPJPE"), 1000) << " | " << cell(num(m0, "PA-MPJPE"), 1000) << " | "
       << cell(num(all["mean_non_severe"], "CA-MPJPE"), 1000) << " | "
       << cell(num(all["mean_severe"], "CA-MPJPE"), 1000) << " | " << cell(num(m0, "AE"), 1, 2) << " | "
       << cell(num(m0, "s-TE"), 1000) << " | " << cell(num(m0, "s-CCA@10"), 100) << " | "
       << cell(num(m0, "AUC@10"), 100) << " |\n";
  };
  auto section = [&](const char* title) { md << "| **" << title << "** | | | | | | | | | | |\n"; };
  std::vector<std::string> steps;
  if (registered) steps.push_back("view registration");
  if (o.test_time.refine.enabled) steps.push_back("photometric camera refinement");
  if (fitted) steps.push_back("person fit");
  std::string steps_text;
  for (std::size_t k = 0; k < steps.size(); ++k) steps_text += (k ? " + " : "") + steps[k];
  section("feed-forward");
  row("ours", test_time ? ff : ours, seconds(test_time ? ff_timings : timings, false, false));
  md << "| constant mean pose (the training persons' Procrustes mean; PA only) | – | – | – | "
     << cell(num(mean_pose["mean"], "PA-MPJPE"), 1000) << " | | | | | | |\n";
  if (test_time) {
    section("with test-time steps");
    if (fitted && registered) row("ours + view registration", reg, seconds(timings, false, true));
    row("ours + " + steps_text, ours, seconds(timings, true, true));
    if (registered || o.test_time.refine.enabled)
      row("ours + " + steps_text + ", the backbone's cameras", before, std::nullopt);
  }
  section("bounds and baselines");
  row(std::string("ours") + (test_time ? " + " + steps_text : "") + ", pooled over the 3D labels (association oracle)",
      lab, std::nullopt);
  row(registered ? "triangulation of the 2D detections (DLT, registered cameras)"
                 : "triangulation of the 2D detections (DLT, backbone cameras)",
      tri, std::nullopt);
  if (test_time && registered)
    row("triangulation of the 2D detections (DLT, backbone cameras: the feed-forward model's)", tri_ff, std::nullopt);
  {
    double peak = 0;
    for (const nlohmann::json& t : timings) peak = std::max(peak, t["peak_rss_mb"].get<double>());
    md << "\nSeconds per scene are means over the " << timings.size()
       << " scenes from their timing.json (the feed-forward row: its own pass over the views as given); peak RSS "
       << cell(peak, 1, 0) << " MB.\n";
  }
  if (fitted)
    md << "\nThe person fit turns, moves and scales each person about its pelvis"
       << (o.test_time.person_fit.pose_prior_deg > 0
               ? " and corrects its joints' rotations (" + cell(o.test_time.person_fit.pose_prior_deg, 1, 0) +
                     " deg prior)"
               : std::string())
       << " to the views' 2D keypoint detections, which the triangulation triangulates"
       << (o.baseline.keypoints == BaselineKeypoints::kSimulated
               ? " (here: its own draw of them, baseline.keypoints: simulated)"
               : "")
       << ".\n";
  md << "\nScoring: camera alignment `" << to_string(o.scoring.camera_alignment) << "`, person-matching gate "
     << o.scoring.match_gate << " m (metrics.json provenance.protocol).\n";
  md << "\nFolders: `predictions/` (with meshes, Gaussians, overlays, timing.json per scene), "
        "`baselines/no_refinement/`, "
     << (test_time ? "`baselines/feed_forward/`, " : "") << (fitted && registered ? "`baselines/registered/`, " : "")
     << (test_time && registered ? "`baselines/triangulation_feed_forward/`, " : "")
     << "`baselines/gt_labels/`, `baselines/triangulation/`, `baselines/mean_pose/` (each with metrics.json).\n";
  write_file_atomic(run.file("metrics.md"), md.str());
  std::map<std::string, std::string> results = {{result::kMetrics, "metrics.json"},
                                                {"metrics_md", "metrics.md"},
                                                {result::kPredictions, "predictions"},
                                                {"baseline_no_refinement", "baselines/no_refinement/metrics.json"},
                                                {"baseline_gt_labels", "baselines/gt_labels/metrics.json"},
                                                {result::kTriangulation, "baselines/triangulation/metrics.json"}};
  results["baseline_mean_pose"] = "baselines/mean_pose/metrics.json";
  if (test_time) results["baseline_feed_forward"] = "baselines/feed_forward/metrics.json";
  if (fitted && registered) results["baseline_registered"] = "baselines/registered/metrics.json";
  if (test_time && registered)
    results["baseline_triangulation_feed_forward"] = "baselines/triangulation_feed_forward/metrics.json";
  write_stage_record(run, 3, o.name, std::move(results));
}

}  // namespace mvhr::train
