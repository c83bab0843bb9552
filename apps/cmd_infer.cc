// mvhr infer: feed-forward inference of a trained stage-3 model on scene bundles.
#include <filesystem>
#include <iostream>

#include "apps/args.h"
#include "apps/commands.h"
#include "train/config.h"
#include "train/scene_data.h"
#include "train/stage3.h"
#include "util/mpi.h"

namespace mvhr::cli {

int cmd_infer(std::span<const std::string> args) {
  ArgParser p("mvhr infer",
              "Feed-forward inference with a trained stage-3 model: fusion -> decoding -> instances -> SMPL\n"
              "(+ the test-time steps of test_time: the person fit, camera refinement when enabled). Writes per scene\n"
              "PRED_DIR/<scene>/predictions.json (cameras, persons with SMPL, scale and joints3d, view_instances),\n"
              "meshes/person_<id>.obj, gaussians.ply, overlays/<view>.png, timing.json and viewer.html (mvhr view).\n"
              "The predictions use nothing under gt/; when a bundle has gt/keypoints2d.json, the overlays show its 2D "
              "joints beside them.\n"
              "The config's model sections must match the checkpoint's (the run's config.yaml does).");
  p.required_option("config", "FILE", "the stage-3 YAML config (e.g. runs/<name>/config.yaml)")
      .required_option("checkpoint", "C", "a stage-3 checkpoint (runs/<name>/checkpoint.ckpt)")
      .option("scene", "DIR", "one scene bundle")
      .option("dataset", "DIR", "a dataset folder: every scene of --split")
      .option("split", "NAME", "with --dataset: train | val | test (default test; all scenes without splits.json)")
      .required_option("out", "PRED_DIR", "output folder")
      .flag("no-viewer", "do not write PRED_DIR/<scene>/viewer.html (the 3D page of mvhr view, about 1 MB a scene)")
      .overrides("override a key of the stage-3 config, e.g. test_time.person_fit.enabled=false");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  if (a.has("scene") == a.has("dataset")) throw UsageError("give exactly one of --scene DIR and --dataset DIR");
  if (a.has("split")) {
    const std::string split = a.get("split");
    if (split != "train" && split != "val" && split != "test") {
      const std::string near = closest_name(split, {"train", "val", "test"});
      throw UsageError("--split " + split + ": expected train, val or test" +
                       (near.empty() ? "" : " (did you mean " + near + "?)"));
    }
  }
  ConfigTree tree = load_config_file(a.get("config"));
  apply_overrides(tree, a.overrides());
  train::Stage3Options options;
  bind(tree, options);
  std::vector<std::string> dirs;
  if (a.has("scene")) {
    dirs.push_back(a.get("scene"));
  } else {
    const std::string ds = a.get("dataset");
    if (std::filesystem::exists(ds + "/splits.json")) {
      for (const std::string& n : train::read_split(ds, a.has("split") ? a.get("split") : "test"))
        dirs.push_back(ds + "/" + n);
    } else {
      if (a.has("split")) throw UsageError(ds + ": --split given but the dataset has no splits.json");
      for (const auto& e : std::filesystem::directory_iterator(ds))
        if (std::filesystem::exists(e.path() / "scene.json")) dirs.push_back(e.path().string());
      std::sort(dirs.begin(), dirs.end());
    }
  }
  const train::InferResult r =
      train::run_inference(options, a.get("checkpoint"), dirs, a.get("out"), !a.flag("no-viewer"));
  if (!mpi::is_root()) return 0;  // under mpirun the ranks divided the scenes; rank 0 reports them all
  std::cout << "infer: " << r.scenes << " scenes, " << r.mean_feedforward_s << " s feed-forward and " << r.mean_total_s
            << " s with refinement per scene on average\n"
            << "predictions: " << r.out_dir << " (score with: mvhr eval --pred " << r.out_dir << " --gt ...)\n";
  if (!r.viewers.empty())
    std::cout << "3D view: " << r.viewers.front() << (r.viewers.size() > 1 ? " (and one per scene)" : "")
              << " opens in a browser; mvhr view " << r.out_dir << " --gt DATASET shows the ground truth too\n";
  return 0;
}

}  // namespace mvhr::cli
