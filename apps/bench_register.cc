// mvhr bench register: multi-view registration of the backbone's cameras (fusion/register.h) on a dataset split —
// camera metrics (AE, s-TE, s-CCA@10, AUC@10) before and after, and the time per scene, as JSON.
#include <omp.h>

#include <iostream>
#include <sstream>

#include "apps/args.h"
#include "apps/commands.h"
#include "eval/alignment.h"
#include "eval/metrics.h"
#include "geom/se3.h"
#include "train/config.h"
#include "train/scene_data.h"
#include "util/atomic_file.h"

namespace mvhr::cli {

int bench_register(std::span<const std::string> args) {
  ArgParser p("mvhr bench register",
              "Registers the views of every scene of a split (fusion.registration: depth and colour consistency\n"
              "of the lifted feature pixels, no ground truth) and scores the cameras before and after against\n"
              "gt/cameras.json, with the default fusion.registration settings unless overridden here (key=value).");
  p.option("dataset", "DIR", "a dataset folder (mvhr synth)")
      .option("split", "NAME", "train | val | test", "test")
      .option("max-scenes", "N", "at most this many scenes (0 = all)", "0")
      .option("threads", "N", "threads (scenes in parallel)", "2")
      .option("out", "FILE", "also write the JSON here")
      .overrides("override a fusion.registration key, e.g. depth_sigma=0.05 blur_px=[4,2,1]");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  if (!a.has("dataset")) throw UsageError("--dataset is required");
  const long long threads = a.get_int("threads"), max_scenes = a.get_int("max-scenes");
  if (threads < 1 || max_scenes < 0) throw UsageError("--threads >= 1, --max-scenes >= 0");
  fusion::AggregateOptions fo;  // the sample as fusion gives it, unregistered
  fusion::RegisterOptions ro;
  ConfigTree tree = parse_config_string("{}", "mvhr bench register");
  apply_overrides(tree, a.overrides());
  bind(tree, ro);
  ro.threads = 1;  // scenes run in parallel instead
  train::DataOptions data;
  const std::string dir = a.get("dataset");
  const std::vector<std::string> names = train::read_split(dir, a.get("split"), int(max_scenes));
  omp_set_num_threads(int(threads));
  struct Row {
    eval::CameraMetrics before, after;
    fusion::RegisterReport report;
    std::vector<double> view_before, view_after;  // per view: ∠ of R_v R_0ᵀ against the ground truth (deg)
  };
  std::vector<Row> rows = train::load_scenes_parallel<Row>(dir, names, [&](const std::string& scene_dir) {
    const scene::SceneBundle b = scene::read_bundle(scene_dir);
    train::SceneSample s = train::sample_from_bundle(b, scene_dir, data, fo);
    std::vector<fusion::ViewInput> inputs = train::view_inputs(s, b);
    Row r;
    const std::vector<geom::Camera> cams = fusion::register_views(inputs, ro, &r.report);
    std::vector<geom::Camera> est;
    for (const auto& v : s.views) est.push_back(v.camera);
    r.before = eval::camera_metrics(est, s.gt_cameras, eval::align_cameras(est, s.gt_cameras));
    r.after = eval::camera_metrics(cams, s.gt_cameras, eval::align_cameras(cams, s.gt_cameras));
    const auto& g = s.gt_cameras;
    for (std::size_t v = 0; v < cams.size(); ++v) {
      const Eigen::Matrix3d gt_rel = g[v].R * g[0].R.transpose();
      auto error = [&](const std::vector<geom::Camera>& c) {
        return geom::so3_log((c[v].R * c[0].R.transpose()) * gt_rel.transpose()).norm() * 180.0 / M_PI;
      };
      r.view_before.push_back(error(est));
      r.view_after.push_back(error(cams));
    }
    return r;
  });
  auto metrics_json = [](const eval::CameraMetrics& m) {
    return nlohmann::json{{"AE", m.AE}, {"sTE", m.sTE}, {"sCCA10", m.sCCA10}, {"AUC10", m.AUC10}};
  };
  nlohmann::json scenes = nlohmann::json::array();
  eval::CameraMetrics mb, ma;
  double seconds = 0;
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const Row& r = rows[k];
    scenes.push_back({{"scene", names[k]},
                      {"before", metrics_json(r.before)},
                      {"after", metrics_json(r.after)},
                      {"seconds", r.report.seconds},
                      {"iterations", r.report.iterations},
                      {"residuals", r.report.residuals},
                      {"accepted", r.report.accepted},
                      {"view_rotation_error_deg", {{"before", r.view_before}, {"after", r.view_after}}},
                      {"check", {r.report.check_before, r.report.check_after}}});
    for (auto [m, x] : {std::pair{&mb, &r.before}, std::pair{&ma, &r.after}}) {
      m->AE += x->AE / double(rows.size());
      m->sTE += x->sTE / double(rows.size());
      m->sCCA10 += x->sCCA10 / double(rows.size());
      m->AUC10 += x->AUC10 / double(rows.size());
    }
    seconds += r.report.seconds / double(rows.size());
  }
  nlohmann::json j = {{"dataset", dir},
                      {"split", a.get("split")},
                      {"scenes", scenes},
                      {"mean_before", metrics_json(mb)},
                      {"mean_after", metrics_json(ma)},
                      {"AE_change", mb.AE > 0 ? ma.AE / mb.AE - 1 : 0.0},
                      {"sTE_change", mb.sTE > 0 ? ma.sTE / mb.sTE - 1 : 0.0},
                      {"mean_seconds", seconds}};
  const std::string text = j.dump(1);
  if (auto out = a.get_optional("out")) write_file_atomic(*out, text + "\n");
  std::cout << text << std::endl;
  std::cerr << "register: AE " << mb.AE << " -> " << ma.AE << " deg, s-TE " << mb.sTE << " -> " << ma.sTE << " m, "
            << seconds << " s per scene\n";
  return 0;
}

}  // namespace mvhr::cli
