// mvhr view: one self-contained HTML page of inference outputs in 3D (viewer/page.h).
#include <filesystem>
#include <iostream>

#include "apps/args.h"
#include "apps/commands.h"
#include "viewer/page.h"

namespace mvhr::cli {

int cmd_view(std::span<const std::string> args) {
  ArgParser p("mvhr view",
              "Writes one HTML page showing inference outputs in 3D: the fused tokens as points (coloured by RGB,\n"
              "human confidence or instance), the predicted SMPL meshes and joints (one colour per person id, as in\n"
              "the instance maps and overlays), the estimated cameras as labelled frusta, the per-view overlays; with\n"
              "--gt the true joints and cameras too, everything in the frame mvhr eval scores in, and a click on a\n"
              "body shows its id, the views it was found in and its CA-/PA-MPJPE. The page holds its data and\n"
              "three.js (Debian libjs-three), so it opens from disk in a browser with no server or network.");
  p.positional("PRED_DIR", "one scene's folder of mvhr infer's output, or a folder of them (a scene picker)")
      .option("gt", "BUNDLE", "the scene bundle, or the dataset folder (paired by scene name)")
      .option("out", "FILE", "the page to write (default PRED_DIR/viewer.html)")
      .option("scenes", "A,B,...", "only these scenes of PRED_DIR (by name); a page holds about 0.4 MB per scene")
      .option("model", "SMPL.npz", "with --gt: a body model posing the true persons' SMPL parameters into meshes")
      .option("camera-alignment", "P", "with --gt: centres (default) | joint, as mvhr eval")
      .option("match-gate", "M", "with --gt: metres, as mvhr eval (default 1)")
      .option("overlay-size", "PX", "overlays shrunk to this long side, as JPEG; 0 leaves them out (default 384)");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  viewer::ViewerOptions o;
  if (auto gt = a.get_optional("gt")) o.gt = *gt;
  if (auto m = a.get_optional("model")) {
    if (o.gt.empty()) throw UsageError("--model poses the true persons: give --gt too");
    o.body_model = *m;
  }
  if (auto c = a.get_optional("camera-alignment"))
    if (!from_string(*c, o.score.camera_alignment))
      throw UsageError("--camera-alignment: expected centres or joint, got '" + *c + "'");
  if (a.get_optional("match-gate")) {
    o.score.match_gate = a.get_double("match-gate");
    if (!(o.score.match_gate > 0)) throw UsageError("--match-gate: expected a positive number of metres");
  }
  if (a.get_optional("overlay-size")) {
    const long long px = a.get_int("overlay-size");
    if (px < 0 || px > 4096) throw UsageError("--overlay-size: expected 0..4096 pixels, got " + std::to_string(px));
    o.overlay_long_side = int(px);
  }
  if (auto list = a.get_optional("scenes")) {
    std::size_t start = 0;
    while (start <= list->size()) {
      const std::size_t comma = std::min(list->find(',', start), list->size());
      if (comma > start) o.scenes.push_back(list->substr(start, comma - start));
      start = comma + 1;
    }
    if (o.scenes.empty()) throw UsageError("--scenes: expected scene names separated by commas");
  }
  const std::string pred = a.positional()[0];
  const std::string out = a.get_optional("out").value_or(pred + "/viewer.html");
  const viewer::ViewerWritten w = viewer::write_viewer(pred, out, o);
  if (w.bytes > std::size_t(200) << 20)
    std::cerr << "mvhr view: warning: the page is " << (w.bytes >> 20)
              << " MB, more than a browser opens comfortably; --scenes A,B,... keeps it to the scenes you look at\n";
  std::cout << "view: " << w.scenes << (w.scenes == 1 ? " scene, " : " scenes, ") << w.bytes / 1024
            << " KiB: " << w.path << "\n(open it in a browser: file://" << std::filesystem::absolute(w.path).string()
            << ")\n";
  return 0;
}

}  // namespace mvhr::cli
