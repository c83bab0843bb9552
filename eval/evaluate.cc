#include "eval/evaluate.h"

#include <cmath>
#include <filesystem>
#include <set>
#include <stdexcept>

#include "geom/camera_io.h"
#include "scene/ground_truth.h"
#include "util/atomic_file.h"
#include "util/json_file.h"
#include "util/log.h"
#include "util/mpi.h"

namespace mvhr::eval {

namespace fs = std::filesystem;

namespace {

nlohmann::json opt(const std::optional<double>& v) { return v ? nlohmann::json(*v) : nlohmann::json(nullptr); }

}  // namespace

nlohmann::json protocol_json(const ScoreOptions& options) {
  return {{"camera_alignment", std::string(to_string(options.camera_alignment))},
          {"match_gate_m", options.match_gate},
          {"AIDP", "MvMHAT's MVIDP per scene, averaged over scenes (AIDP_strict: every person's pair)"}};
}

SceneScore score_scene(const scene::Predictions& pred, const std::string& bundle_dir, const ScoreOptions& options) {
  SceneScore r;
  r.gt = scene::read_scene_ground_truth(bundle_dir);
  if (r.gt.joint_set != pred.joint_set)
    throw std::runtime_error(pred.path + ": joint_set '" + pred.joint_set + "' differs from " + bundle_dir +
                             "/gt/persons.json's '" + r.gt.joint_set + "'");
  for (const geom::Camera& g : r.gt.cameras) {
    auto it =
        std::find_if(pred.cameras.begin(), pred.cameras.end(), [&](const geom::Camera& c) { return c.name == g.name; });
    if (it == pred.cameras.end())
      throw std::runtime_error(pred.path + ": \"cameras\": no camera named '" + g.name + "' (in " + bundle_dir +
                               "/gt/cameras.json)");
    r.pred_cameras.push_back(*it);
    r.gt_cameras.push_back(g);
  }
  r.align = align_cameras(r.pred_cameras, r.gt_cameras, options.camera_alignment);
  r.cameras = camera_metrics(r.pred_cameras, r.gt_cameras, r.align);
  if (pred.persons) {
    std::vector<Joints> pj, gj;
    std::vector<JointMask> valid;
    for (const auto& q : *pred.persons) pj.push_back(q.joints3d);
    for (const auto& g : r.gt.persons) {
      gj.push_back(g.joints3d);
      valid.push_back(g.joints_valid);
    }
    r.persons = person_metrics(pj, gj, r.align.sim, options.match_gate, valid);
  }
  return r;
}

nlohmann::json evaluate_scene(const scene::Predictions& pred, const std::string& bundle_dir,
                              const ScoreOptions& options) {
  const SceneScore sc = score_scene(pred, bundle_dir, options);
  const CameraAlignment& align = sc.align;
  const CameraMetrics& cm = sc.cameras;
  nlohmann::json m;
  m["cameras"] = int(sc.gt_cameras.size());
  m["joint_set"] = sc.gt.joint_set;
  m["AE"] = cm.pairs ? nlohmann::json(cm.AE) : nlohmann::json(nullptr);
  m["RRA@10"] = cm.pairs ? nlohmann::json(cm.RRA10) : nlohmann::json(nullptr);
  m["AUC@10"] = cm.pairs ? nlohmann::json(cm.AUC10) : nlohmann::json(nullptr);
  m["s-TE"] = cm.sTE;
  m["s-CCA@10"] = cm.sCCA10;
  m["alignment"] = {
      {"s", align.sim.s}, {"init", align.init}, {"cost", align.final_cost}, {"scene_scale", align.scene_scale}};
  if (sc.persons) {
    const PersonMetrics& pm = *sc.persons;
    int invalid_joints = 0;
    for (const auto& g : sc.gt.persons) invalid_joints += int(g.joints3d.rows()) - g.valid_joint_count();
    m["gt_invalid_joints"] = invalid_joints;
    m["CA-MPJPE"] = opt(pm.CA_MPJPE);
    m["GA-MPJPE"] = opt(pm.GA_MPJPE);
    m["PA-MPJPE"] = opt(pm.PA_MPJPE);
    m["persons_matched"] = pm.matched;
    m["persons_missed"] = pm.missed;
    m["persons_extra"] = pm.extra;
  } else {
    for (const char* k : {"CA-MPJPE", "GA-MPJPE", "PA-MPJPE", "persons_matched", "persons_missed", "persons_extra"})
      m[k] = nullptr;
  }
  std::optional<ViewIdentities> ids = pred.view_identities;
  ViewDetections detections;
  if (!ids && !pred.view_instances.empty()) {
    ids.emplace();
    for (const auto& [view, png] : pred.view_instances) {
      const std::string gt_png = bundle_dir + "/views/" + view + "/instances.png";
      const auto gt_map = scene::read_instance_map(gt_png);
      const auto pred_map = scene::read_instance_map(png, int(gt_map.cols()), int(gt_map.rows()));
      (*ids)[view] = identities_from_instances(gt_map, pred_map);
      detections[view] = count_instances(pred_map);
    }
  }
  if (ids) {
    const AssociationMetrics am = association_metrics(*ids, detections);
    m["AIDP"] = opt(am.AIDP);
    m["AIDR"] = opt(am.AIDR);
    m["AIDP_strict"] = opt(am.AIDP_strict);
    m["id_coverage"] = opt(am.id_coverage);
  } else {
    for (const char* k : {"AIDP", "AIDR", "AIDP_strict", "id_coverage"}) m[k] = nullptr;
  }
  return m;
}

namespace {
// JSON text has no NaN or infinity (they would arrive as null): they travel between ranks as {"nonfinite": "nan"}.
nlohmann::json nonfinite_as_text(const nlohmann::json& j) {
  if (j.is_number_float() && !std::isfinite(j.get<double>()))
    return nlohmann::json{{"nonfinite", std::to_string(j.get<double>())}};
  if (!j.is_structured()) return j;
  nlohmann::json out = j;
  for (auto it = out.begin(); it != out.end(); ++it) *it = nonfinite_as_text(*it);
  return out;
}
nlohmann::json nonfinite_from_text(const nlohmann::json& j) {
  if (j.is_object() && j.size() == 1 && j.contains("nonfinite") && j["nonfinite"].is_string())
    return std::stod(j["nonfinite"].get<std::string>());
  if (!j.is_structured()) return j;
  nlohmann::json out = j;
  for (auto it = out.begin(); it != out.end(); ++it) *it = nonfinite_from_text(*it);
  return out;
}
}  // namespace

nlohmann::json evaluate(const std::string& pred_path, const std::string& gt_path, const ScoreOptions& options,
                        bool across_ranks, std::span<const std::string> scenes) {
  std::map<std::string, scene::Predictions> preds;
  for (const std::string& f : scene::find_predictions(pred_path)) {
    scene::Predictions p = scene::read_predictions(f);
    const std::string scene = p.scene;
    if (!preds.emplace(scene, std::move(p)).second)
      throw std::runtime_error(f + ": a second predictions.json for scene '" + scene + "'");
  }
  std::map<std::string, std::string> bundles;  // scene name → dir
  std::vector<std::string> bundle_dirs;
  if (scenes.empty()) {
    bundle_dirs = scene::find_bundles(gt_path);
  } else {
    for (const std::string& n : scenes) bundle_dirs.push_back((std::filesystem::path(gt_path) / n).string());
  }
  for (const std::string& b : bundle_dirs) {
    const std::string name = scene::read_scene_ground_truth(b).name;
    if (!bundles.emplace(name, b).second)
      throw std::runtime_error(gt_path + ": two bundles are named '" + name + "' (" + bundles[name] + ", " + b + ")");
  }
  for (const auto& [name, p] : preds)
    if (!bundles.count(name))
      throw std::runtime_error(p.path + ": scene '" + name + "' has no ground-truth bundle in " + gt_path);
  nlohmann::json out;
  out["scenes"] = nlohmann::json::object();
  std::string joint_set;
  std::map<std::string, std::vector<double>> all, severe, non_severe;
  std::vector<std::string> missing;
  // In a job of several ranks each rank scores every N-th predicted scene and the scores are gathered on every
  // rank; the means below run over all of them in the bundles' order, as in one process.
  std::map<std::string, nlohmann::json> scored;
  {
    const int ranks = across_ranks ? mpi::size() : 1, rank = across_ranks ? mpi::rank() : 0;
    nlohmann::json mine = nlohmann::json::object();
    int k = 0;
    for (const auto& [name, dir] : bundles) {
      auto it = preds.find(name);
      if (it == preds.end()) continue;
      if (k++ % ranks != rank) continue;
      if (ranks == 1)
        scored[name] = evaluate_scene(it->second, dir, options);
      else
        mine[name] = evaluate_scene(it->second, dir, options);
    }
    if (ranks > 1)
      for (const std::string& t : mpi::allgather(nonfinite_as_text(mine).dump())) {
        const nlohmann::json j = nonfinite_from_text(nlohmann::json::parse(t));
        for (const auto& [name, m] : j.items()) scored[name] = m;
      }
  }
  for (const auto& [name, dir] : bundles) {
    auto it = preds.find(name);
    if (it == preds.end()) {
      missing.push_back(name);
      continue;
    }
    nlohmann::json m = scored.at(name);
    if (joint_set.empty()) joint_set = m["joint_set"];
    if (m["joint_set"] != joint_set)
      throw std::runtime_error(it->second.path + ": joint_set differs from the other scenes' (" + joint_set + ")");
    const std::optional<bool> sev = scene::read_scene_ground_truth(dir).severe;
    for (const auto& [k, v] : m.items()) {
      if (!v.is_number() || k == "cameras") continue;
      all[k].push_back(v.get<double>());
      if (sev) (*sev ? severe : non_severe)[k].push_back(v.get<double>());
    }
    out["scenes"][name] = m;
  }
  // Bundles without predictions (e.g. the other splits of a dataset folder) are listed, not scored.
  if (!missing.empty())
    MVHR_LOG(WARN) << "eval: " << missing.size() << " bundle(s) in " << gt_path << " have no predictions (e.g. '"
                   << missing.front() << "'); they are listed under provenance.unevaluated";
  auto means = [](const std::map<std::string, std::vector<double>>& vals) {
    nlohmann::json j = nlohmann::json::object();
    for (const auto& [k, v] : vals) {
      double s = 0;
      for (double x : v) s += x;
      j[k] = v.empty() ? nlohmann::json(nullptr) : nlohmann::json(s / double(v.size()));
    }
    return j;
  };
  out["mean"] = means(all);
  // The inference time per scene, from the timing.json beside each evaluated predictions.json (mvhr infer writes
  // one; its total_s), when every evaluated scene has one.
  {
    double sum = 0;
    std::size_t timed = 0;
    for (const auto& [name, p] : preds) {
      const fs::path t = fs::path(p.path).parent_path() / "timing.json";
      if (!fs::exists(t)) break;
      try {
        const nlohmann::json j = read_json_file(t.string());
        if (!j.contains("total_s") || !j["total_s"].is_number()) break;
        sum += j["total_s"].get<double>();
        ++timed;
      } catch (const nlohmann::json::exception& e) {
        MVHR_LOG(WARN) << "eval: " << t.string() << ": not read (" << e.what() << "); no seconds_per_scene";
        break;
      }
    }
    out["seconds_per_scene"] =
        timed == preds.size() && timed > 0 ? nlohmann::json(sum / double(timed)) : nlohmann::json(nullptr);
  }
  out["mean_non_severe"] = means(non_severe);
  out["mean_severe"] = means(severe);
  out["joint_set"] = joint_set;
  out["provenance"] = {{"predictions", pred_path},
                       {"ground_truth", gt_path},
                       {"scenes", out["scenes"].size()},
                       {"unevaluated", missing},
                       {"protocol", protocol_json(options)}};
  return out;
}

}  // namespace mvhr::eval
