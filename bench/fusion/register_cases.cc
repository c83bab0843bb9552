#include "bench/fusion/register_cases.h"

#include <omp.h>

#include <cmath>
#include <utility>
#include <vector>

#include "eval/alignment.h"
#include "geom/se3.h"
#include "train/scene_data.h"

namespace mvhr::bench {

RegisterBenchResult run_register_bench(const RegisterBenchOptions& o) {
  fusion::AggregateOptions fo;  // the sample as fusion gives it, unregistered
  fusion::RegisterOptions ro = o.registration;
  ro.threads = 1;  // scenes run in parallel instead
  train::DataOptions data;
  const std::string& dir = o.dataset;
  const std::vector<std::string> names = train::read_split(dir, o.split, o.max_scenes);
  omp_set_num_threads(o.threads);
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
  RegisterBenchResult res;
  eval::CameraMetrics &mb = res.mean_before, &ma = res.mean_after;
  double& seconds = res.mean_seconds;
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
  res.json = {{"dataset", dir},
              {"split", o.split},
              {"scenes", scenes},
              {"mean_before", metrics_json(mb)},
              {"mean_after", metrics_json(ma)},
              {"AE_change", mb.AE > 0 ? ma.AE / mb.AE - 1 : 0.0},
              {"sTE_change", mb.sTE > 0 ? ma.sTE / mb.sTE - 1 : 0.0},
              {"mean_seconds", seconds}};
  return res;
}

}  // namespace mvhr::bench
