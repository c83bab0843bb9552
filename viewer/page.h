// `mvhr view`: one self-contained HTML page showing inference outputs in 3D — the fused tokens, the predicted SMPL
// meshes and joints, the cameras, the per-view overlays, and with ground truth the true joints and cameras in the
// frame `mvhr eval` scores in. The page carries its data (base64 float32 / uint8 arrays in a JSON block) and the 3D
// library (three.js, read from Debian's libjs-three at generation time), so it opens from disk with no server and
// no network. Page layout and controls: docs/viewer.md.
#pragma once

#include <cstddef>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "eval/evaluate.h"
#include "smpl/lbs.h"
#include "smpl/model_io.h"

namespace mvhr::viewer {

struct ViewerOptions {
  std::string gt;  // a scene bundle or a dataset folder of bundles (paired by scene name); empty: no ground truth
  eval::ScoreOptions score;         // the alignment and matching gate, as `mvhr eval` takes them
  int overlay_long_side = 384;      // overlays are shrunk to this many pixels on the long side (0: left out)
  int jpeg_quality = 80;            // and re-encoded as JPEG of this quality
  std::string title;                // the page's title (default: "mvhr view: <scene>" or "<n> scenes")
  std::string body_model;           // with gt: an SMPL-layout .npz that poses the true persons' "smpl" into meshes
  std::vector<std::string> scenes;  // only these scenes (by name); empty: every scene under the folder
};

// A body model and its faces, for the true meshes.
struct TrueBodies {
  explicit TrueBodies(const std::string& npz);
  smpl::SmplModelData data;
  smpl::BodyModel<double> model;
};

// The folder holding three.min.js and examples/js/controls/OrbitControls.js: $MVHR_THREE_DIR, else the path CMake
// found (Debian: /usr/share/javascript/three).
std::string three_js_dir();
// Whether both files are there; require_three_js throws std::runtime_error naming the missing one and the package.
bool three_js_installed();
void require_three_js();

// One scene's data as the page reads it. `pred_scene_dir` holds predictions.json (required), meshes/person_<id>.obj
// for every person (required), gaussians.ply, overlays/<view>.png and the view_instances maps (each optional);
// `gt_bundle` (may be empty) its scene bundle. With ground truth every predicted thing is moved into the true frame
// by the camera alignment of `mvhr eval`, and each person carries its matched true id and its CA- and PA-MPJPE;
// with `bodies` too, every true person with SMPL parameters gets its posed mesh.
// Throws std::runtime_error naming the file and field on any problem.
nlohmann::json scene_json(const std::string& pred_scene_dir, const std::string& gt_bundle, const ViewerOptions& options,
                          const TrueBodies* bodies = nullptr);

// The scene folders under `pred_dir`: itself when it holds predictions.json, else every folder below it that does
// (sorted). Throws std::runtime_error when there is none.
std::vector<std::string> find_scene_dirs(const std::string& pred_dir);

// The whole page for `scenes` (scene_json values): HTML with the data, three.js and the viewer's own script inline.
std::string page_html(const std::vector<nlohmann::json>& scenes, const std::string& title);

struct ViewerWritten {
  std::string path;
  std::size_t bytes = 0;
  int scenes = 0;
};

// scene_json for every scene of `pred_dir` (find_scene_dirs), paired with options.gt by scene name, then page_html
// written atomically to `out`.
ViewerWritten write_viewer(const std::string& pred_dir, const std::string& out, const ViewerOptions& options = {});

}  // namespace mvhr::viewer
