#include "viewer/page.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <set>
#include <stdexcept>

#include "geom/kinematics.h"
#include "mvhr_viewer_assets.h"
#include "scene/exr.h"
#include "scene/ground_truth.h"
#include "scene/picture.h"
#include "scene/predictions.h"
#include "smpl/mesh_io.h"
#include "splat/ply.h"
#include "util/atomic_file.h"
#include "util/base64.h"
#include "util/json_file.h"

#ifndef MVHR_THREE_DIR_DEFAULT
#define MVHR_THREE_DIR_DEFAULT "/usr/share/javascript/three"
#endif

namespace mvhr::viewer {

namespace fs = std::filesystem;
using ad::Index;
using nlohmann::json;

namespace {

constexpr double kShC0 = 0.28209479177387814;  // the degree-0 SH basis constant of 3DGS

std::string f32(const std::vector<float>& v) { return base64_of(std::span<const float>(v)); }

json rgb_of_id(int id) {
  const cv::Scalar c = scene::id_colour(id);  // BGR
  return json::array({int(c[2]), int(c[1]), int(c[0])});
}

json camera_json(const geom::Camera& c) {
  std::vector<double> R(9);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) R[std::size_t(i * 3 + j)] = c.R(i, j);
  return {{"name", c.name}, {"width", c.width}, {"height", c.height},
          {"fx", c.fx},     {"fy", c.fy},       {"cx", c.cx},
          {"cy", c.cy},     {"R", R},           {"t", {c.t.x(), c.t.y(), c.t.z()}}};
}

// The camera seeing the world moved by `s`: the same image of the moved points (x' = s(x)).
geom::Camera moved(const geom::Camera& c, const geom::Sim3& s) {
  geom::Camera m = c;
  m.R = c.R * s.R.transpose();
  m.t = -m.R * s.apply(c.center());
  return m;
}

json joints_json(const Eigen::MatrixX3d& j) {
  json a = json::array();
  for (Eigen::Index r = 0; r < j.rows(); ++r) a.push_back({j(r, 0), j(r, 1), j(r, 2)});
  return a;
}

// An overlay picture as a JPEG data URL, its long side at most `long_side` px.
std::string overlay_data_url(const std::string& png, const ViewerOptions& o) {
  cv::Mat img = scene::read_png(png, cv::IMREAD_COLOR);
  const int long_side = std::max(img.cols, img.rows);
  if (long_side > o.overlay_long_side) {
    const double k = double(o.overlay_long_side) / long_side;
    cv::resize(img, img,
               cv::Size(std::max(1, int(std::lround(img.cols * k))), std::max(1, int(std::lround(img.rows * k)))), 0, 0,
               cv::INTER_AREA);
  }
  std::vector<std::uint8_t> jpg;
  if (!cv::imencode(".jpg", img, jpg, {cv::IMWRITE_JPEG_QUALITY, o.jpeg_quality}))
    throw std::runtime_error(png + ": could not re-encode the overlay as JPEG");
  return "data:image/jpeg;base64," + base64_encode(jpg);
}

// The tokens of gaussians.ply: positions, their colour seen head-on (degree-0 SH), human confidence, instance.
json tokens_json(const std::string& ply, const geom::Sim3& to_frame) {
  const splat::GaussianCloud g = splat::read_gaussians_ply(ply);
  const auto N = std::size_t(g.size());
  int h_col = -1, inst_col = -1;
  for (std::size_t e = 0; e < g.extra_names.size(); ++e) {
    if (g.extra_names[e] == "human_confidence") h_col = int(e);
    if (g.extra_names[e] == "instance") inst_col = int(e);
  }
  const auto E = g.extra_names.size();
  const auto K = std::size_t(g.sh.empty() ? 0 : g.sh.shape()[1]);
  std::vector<float> xyz(N * 3);
  std::vector<std::uint8_t> rgb(N * 3), h(N, 0);
  std::vector<std::uint16_t> inst(N, 0);
  for (std::size_t n = 0; n < N; ++n) {
    const Eigen::Vector3d x =
        to_frame.apply(Eigen::Vector3d(g.means[Index(n * 3)], g.means[Index(n * 3 + 1)], g.means[Index(n * 3 + 2)]));
    for (int k = 0; k < 3; ++k) {
      xyz[n * 3 + std::size_t(k)] = float(x[k]);
      const double c = 0.5 + kShC0 * double(g.sh[Index(n * K * 3 + std::size_t(k))]);
      rgb[n * 3 + std::size_t(k)] = std::uint8_t(std::lround(std::clamp(c, 0.0, 1.0) * 255));
    }
    if (h_col >= 0)
      h[n] = std::uint8_t(std::lround(std::clamp(double(g.extra[Index(n * E + std::size_t(h_col))]), 0.0, 1.0) * 255));
    if (inst_col >= 0) {
      const double v = g.extra[Index(n * E + std::size_t(inst_col))];
      if (!(v >= 0 && v <= 65535 && v == std::floor(v)))
        throw std::runtime_error(ply + ": property instance of Gaussian " + std::to_string(n) + " is " +
                                 std::to_string(v) + "; expected a whole number in 0..65535");
      inst[n] = std::uint16_t(v);
    }
  }
  return {{"count", N},
          {"xyz", f32(xyz)},
          {"rgb", base64_encode(rgb)},
          {"h", h_col >= 0 ? json(base64_encode(h)) : json(nullptr)},
          {"instance", inst_col >= 0 ? json(base64_of(std::span<const std::uint16_t>(inst))) : json(nullptr)}};
}

// The bundle of each scene name under `gt` (a bundle or a dataset folder).
std::map<std::string, std::string> bundles_by_name(const std::string& gt) {
  std::map<std::string, std::string> out;
  for (const std::string& b : scene::find_bundles(gt)) {
    const std::string name = scene::read_scene_ground_truth(b).name;
    if (!out.emplace(name, b).second)
      throw std::runtime_error(gt + ": two bundles are named '" + name + "' (" + out[name] + ", " + b + ")");
  }
  return out;
}

// Script text inside <script>…</script> must not close it: "</" becomes "<\\/" (the same in JavaScript strings,
// regular expressions and comments; three.js and the viewer's script hold no "</" elsewhere).
std::string script_safe(std::string text) {
  for (std::size_t p = 0; (p = text.find("</", p)) != std::string::npos; p += 3) text.replace(p, 2, "<\\/");
  return text;
}

// JSON inside a <script> element: every '<' (JSON has it only inside strings) written as \u003c, so that no text
// of the data ("</script>", "<!--") can reach the HTML parser; text that is not UTF-8 (a path, a name) is replaced
// by U+FFFD rather than refused.
std::string json_in_script(const json& j) {
  const std::string text = j.dump(-1, ' ', false, json::error_handler_t::replace);
  std::string out;
  out.reserve(text.size());
  for (const char c : text) {
    if (c == '<')
      out += "\\u003c";
    else
      out += c;
  }
  return out;
}

// The missing three.js file, or empty when both are there.
std::string missing_three_js() {
  const std::string dir = three_js_dir();
  for (const std::string& f : {dir + "/three.min.js", dir + "/examples/js/controls/OrbitControls.js"})
    if (!fs::is_regular_file(f)) return f;
  return "";
}

}  // namespace

std::string three_js_dir() {
  if (const char* env = std::getenv("MVHR_THREE_DIR"); env && *env) return env;
  return MVHR_THREE_DIR_DEFAULT;
}

std::vector<std::string> find_scene_dirs(const std::string& pred_dir) {
  if (!fs::is_directory(pred_dir)) throw std::runtime_error(pred_dir + ": not a folder (expected mvhr infer's output)");
  if (fs::exists(fs::path(pred_dir) / "predictions.json")) return {pred_dir};
  std::vector<std::string> dirs;
  for (const auto& e : fs::recursive_directory_iterator(pred_dir))
    if (e.is_regular_file() && e.path().filename() == "predictions.json")
      dirs.push_back(e.path().parent_path().string());
  std::sort(dirs.begin(), dirs.end());
  if (dirs.empty())
    throw std::runtime_error(pred_dir +
                             ": no predictions.json in it or below it (expected a scene folder of mvhr infer's output, "
                             "or the folder of them)");
  return dirs;
}

TrueBodies::TrueBodies(const std::string& npz) : data(smpl::load_smpl_model(npz)), model(data) {}

json scene_json(const std::string& dir, const std::string& gt_bundle, const ViewerOptions& o,
                const TrueBodies* bodies) {
  const std::string pred_path = dir + "/predictions.json";
  if (!fs::exists(pred_path))
    throw std::runtime_error(dir + ": no predictions.json (expected a scene folder of mvhr infer's output)");
  const scene::Predictions pred = scene::read_predictions(pred_path);
  json s;
  s["name"] = pred.scene;
  s["joint_set"] = pred.joint_set;
  geom::Sim3 to_frame = geom::Sim3::identity();
  std::optional<eval::SceneScore> score;
  if (!gt_bundle.empty()) {
    score = eval::score_scene(pred, gt_bundle, o.score);
    to_frame = score->align.sim;
    s["frame"] =
        "true (predictions moved by mvhr eval's camera alignment: " + std::string(to_string(o.score.camera_alignment)) +
        ")";
  } else {
    s["frame"] = "predicted";
  }
  if (pred.joint_set == "smpl24")
    s["parents"] = std::vector<int>(std::begin(geom::kSmplParents), std::end(geom::kSmplParents));
  else
    s["parents"] = nullptr;

  // Tokens.
  const std::string ply = dir + "/gaussians.ply";
  s["tokens"] = fs::exists(ply) ? tokens_json(ply, to_frame) : json(nullptr);

  // Which views each predicted id was found in, from the instance maps.
  std::map<int, std::vector<std::string>> found_in;
  for (const auto& [view, png] : pred.view_instances) {
    const scene::InstanceMap m = scene::read_instance_map(png);
    std::set<int> ids;
    for (Eigen::Index k = 0; k < m.size(); ++k)
      if (m.data()[k] != 0) ids.insert(m.data()[k]);
    for (const int id : ids) found_in[id].push_back(view);
  }

  // Persons: meshes (faces shared between persons with one topology), joints, matches and errors.
  json faces = json::array(), persons = json::array();
  std::vector<std::vector<std::int32_t>> face_sets;
  const auto face_index_of = [&](const std::vector<std::int32_t>& f) {  // each distinct face list stored once
    auto same = std::find(face_sets.begin(), face_sets.end(), f);
    if (same != face_sets.end()) return std::size_t(same - face_sets.begin());
    face_sets.push_back(f);
    faces.push_back(base64_of(std::span<const std::int32_t>(f)));
    return face_sets.size() - 1;
  };
  const auto& plist = pred.persons ? *pred.persons : std::vector<scene::PredictedPerson>{};
  std::map<int, int> pred_to_gt;  // predicted index → gt index
  if (score && score->persons)
    for (std::size_t p = 0; p < score->persons->gt_to_pred.size(); ++p)
      if (score->persons->gt_to_pred[p] >= 0) pred_to_gt[score->persons->gt_to_pred[p]] = int(p);
  for (std::size_t q = 0; q < plist.size(); ++q) {
    const scene::PredictedPerson& person = plist[q];
    const std::string obj = dir + "/meshes/person_" + std::to_string(person.id) + ".obj";
    if (!fs::exists(obj))
      throw std::runtime_error(pred_path + ": persons[" + std::to_string(q) + "] (id " + std::to_string(person.id) +
                               ") has no mesh: " + obj + " is missing");
    const smpl::ObjMesh mesh = smpl::read_obj(obj);
    std::vector<float> v(mesh.vertices.size());
    for (std::size_t i = 0; i < mesh.vertex_count(); ++i) {
      const Eigen::Vector3d x =
          to_frame.apply(Eigen::Vector3d(mesh.vertices[i * 3], mesh.vertices[i * 3 + 1], mesh.vertices[i * 3 + 2]));
      for (int k = 0; k < 3; ++k) v[i * 3 + std::size_t(k)] = float(x[k]);
    }
    const std::size_t face_index = face_index_of(mesh.faces);
    json pj = {{"id", person.id},
               {"colour", rgb_of_id(person.id)},
               {"vertices", f32(v)},
               {"faces", face_index},
               {"joints", joints_json(to_frame.apply_rows(person.joints3d))},
               {"views", found_in.count(person.id) ? json(found_in[person.id]) : json::array()}};
    if (score && score->persons) {
      auto it = pred_to_gt.find(int(q));
      if (it == pred_to_gt.end()) {
        pj["match"] = nullptr;
      } else {
        const auto p = std::size_t(it->second);
        pj["match"] = {{"gt_id", score->gt.persons[p].id},
                       {"CA_MPJPE_mm", 1000 * score->persons->CA_per_gt[p]},
                       {"PA_MPJPE_mm", 1000 * score->persons->PA_per_gt[p]}};
      }
    }
    persons.push_back(std::move(pj));
  }
  s["persons"] = std::move(persons);

  // Cameras, each with its overlay.
  json cams = json::array();
  for (const geom::Camera& c : pred.cameras) {
    json cj = camera_json(moved(c, to_frame));
    const std::string png = dir + "/overlays/" + c.name + ".png";
    cj["overlay"] = o.overlay_long_side > 0 && fs::exists(png) ? json(overlay_data_url(png, o)) : json(nullptr);
    cams.push_back(std::move(cj));
  }
  s["cameras"] = std::move(cams);

  if (score) {
    json g;
    g["bundle"] = gt_bundle;
    g["cameras"] = json::array();
    for (const geom::Camera& c : score->gt.cameras) g["cameras"].push_back(camera_json(c));
    g["persons"] = json::array();
    for (std::size_t p = 0; p < score->gt.persons.size(); ++p) {
      const scene::GtPerson& gp = score->gt.persons[p];
      const int q = score->persons ? score->persons->gt_to_pred[p] : -1;
      json gj = {{"id", gp.id},
                 {"joints", joints_json(gp.joints3d)},
                 {"valid", gp.joints_valid},
                 {"matched_pred_id", q >= 0 ? json(plist[std::size_t(q)].id) : json(nullptr)},
                 {"vertices", nullptr}};
      if (bodies && gp.smpl) {
        if (int(gp.smpl->betas.size()) > bodies->model.num_betas)
          throw std::runtime_error(gt_bundle + "/gt/persons.json: person " + std::to_string(gp.id) + " has " +
                                   std::to_string(gp.smpl->betas.size()) + " betas; the body model has " +
                                   std::to_string(bodies->model.num_betas));
        smpl::SmplParams sp;
        sp.pose = gp.smpl->global_orient;
        sp.pose.insert(sp.pose.end(), gp.smpl->body_pose.begin(), gp.smpl->body_pose.end());
        sp.betas = gp.smpl->betas;
        sp.transl = {gp.smpl->transl[0], gp.smpl->transl[1], gp.smpl->transl[2]};
        sp.scale = gp.smpl->scale.value_or(1.0);
        const smpl::PosedBody posed = smpl::pose_body(bodies->model, sp);
        std::vector<float> v(std::size_t(posed.vertices.numel()));
        for (std::size_t i = 0; i < v.size(); ++i) v[i] = float(posed.vertices[Index(i)]);
        gj["vertices"] = f32(v);
        gj["faces"] = face_index_of(bodies->data.faces);
      }
      g["persons"].push_back(std::move(gj));
    }
    const auto opt_mm = [](const std::optional<double>& v) { return v ? json(1000 * *v) : json(nullptr); };
    g["metrics"] = {{"AE_deg", score->cameras.pairs ? json(score->cameras.AE) : json(nullptr)},
                    {"s-TE", score->cameras.sTE},
                    {"CA_MPJPE_mm", score->persons ? opt_mm(score->persons->CA_MPJPE) : json(nullptr)},
                    {"PA_MPJPE_mm", score->persons ? opt_mm(score->persons->PA_MPJPE) : json(nullptr)},
                    {"persons_missed", score->persons ? json(score->persons->missed) : json(nullptr)},
                    {"persons_extra", score->persons ? json(score->persons->extra) : json(nullptr)}};
    s["gt"] = std::move(g);
  } else {
    s["gt"] = nullptr;
  }
  s["faces"] = std::move(faces);
  const std::string timing = dir + "/timing.json";
  if (fs::exists(timing)) {
    const json t = read_json_file(timing);
    if (!t.is_object()) throw std::runtime_error(timing + ": expected a JSON object (mvhr infer's timing.json)");
    const auto number = [&](const char* key) {
      if (!t.contains(key) || t[key].is_null()) return json(nullptr);
      if (!t[key].is_number())
        throw std::runtime_error(timing + ": \"" + std::string(key) + "\": expected a number, got " + t[key].dump());
      return t[key];
    };
    s["timing"] = {{"total_s", number("total_s")}, {"tokens", number("tokens")}};
  }
  return s;
}

std::string page_html(const std::vector<json>& scenes, const std::string& title) {
  const std::string dir = three_js_dir();
  const std::string three = dir + "/three.min.js", orbit = dir + "/examples/js/controls/OrbitControls.js";
  require_three_js();
  json palette = json::array();
  for (int id = 0; id < 8; ++id) palette.push_back(rgb_of_id(id));  // scene::id_colour repeats after eight
  const json data = {{"format", "mvhr-view 1"}, {"palette", palette}, {"scenes", scenes}};
  std::string html;
  html += "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n<title>";
  for (const char c : title)
    html += c == '<' ? std::string("&lt;") : c == '&' ? std::string("&amp;") : std::string(1, c);
  html += "</title>\n<meta name=\"generator\" content=\"mvhr view\">\n<style>\n";
  html += kViewerCss;
  html += "</style>\n<script>\n";
  html += kViewerErrorsJs;  // first, so it sees every later script's errors
  html += "</script>\n</head><body>\n";
  html += kViewerBodyHtml;
  html += "<script id=\"mvhr-data\" type=\"application/json\">";
  html += json_in_script(data);
  html += "</script>\n<script>\n";
  html += script_safe(read_file(three));
  html += "\n</script>\n<script>\n";
  html += script_safe(read_file(orbit));
  html += "\n</script>\n<script>\n";
  html += kViewerJs;
  html += "\n</script>\n</body></html>\n";
  return html;
}

void require_three_js() {
  if (const std::string f = missing_three_js(); !f.empty())
    throw std::runtime_error(f +
                             ": three.js is not installed (Debian package libjs-three: bash scripts/install-deps.sh; "
                             "or set MVHR_THREE_DIR to a folder holding three.min.js and "
                             "examples/js/controls/OrbitControls.js)");
}

bool three_js_installed() { return missing_three_js().empty(); }

ViewerWritten write_viewer(const std::string& pred_dir, const std::string& out, const ViewerOptions& o) {
  require_three_js();
  const std::vector<std::string> dirs = find_scene_dirs(pred_dir);
  std::map<std::string, std::string> bundles;
  if (!o.gt.empty()) bundles = bundles_by_name(o.gt);
  std::optional<TrueBodies> bodies;
  if (!o.body_model.empty()) {
    if (o.gt.empty())
      throw std::runtime_error("a body model (" + o.body_model + ") poses the true persons: give --gt too");
    bodies.emplace(o.body_model);
  }
  std::vector<json> scenes;
  std::set<std::string> names;
  std::set<std::string> wanted(o.scenes.begin(), o.scenes.end()), found;
  for (const std::string& d : dirs) {
    const std::string name = scene::read_predictions(d + "/predictions.json").scene;
    if (!wanted.empty() && !wanted.count(name)) continue;
    found.insert(name);
    std::string bundle;
    if (!o.gt.empty()) {
      auto it = bundles.find(name);
      if (it == bundles.end())
        throw std::runtime_error(d + "/predictions.json: scene '" + name + "' has no bundle under " + o.gt);
      bundle = it->second;
    }
    scenes.push_back(scene_json(d, bundle, o, bodies ? &*bodies : nullptr));
    if (!names.insert(scenes.back()["name"].get<std::string>()).second)
      throw std::runtime_error(d + "/predictions.json: a second scene named '" +
                               scenes.back()["name"].get<std::string>() + "' under " + pred_dir);
  }
  for (const std::string& w : wanted)
    if (!found.count(w)) throw std::runtime_error(pred_dir + ": no scene named '" + w + "' (--scenes)");
  const std::string title = !o.title.empty()
                                ? o.title
                                : "mvhr view: " + (scenes.size() == 1 ? scenes[0]["name"].get<std::string>()
                                                                      : std::to_string(scenes.size()) + " scenes");
  const std::string html = page_html(scenes, title);
  write_file_atomic(out, html);
  return {out, html.size(), int(scenes.size())};
}

}  // namespace mvhr::viewer
