// mvhr train: run a training stage from a YAML config (the config's `stage:` key picks it; 1 by default).
#include <iostream>

#include "apps/args.h"
#include "apps/commands.h"
#include "train/config.h"
#include "train/stage1.h"
#include "train/stage2.h"
#include "train/stage3.h"

namespace mvhr::cli {

int cmd_train(std::span<const std::string> args) {
  ArgParser p("mvhr train",
              "Trains one stage of the method from a YAML config (configs/stage1.yaml, ...): seeded scene order,\n"
              "Adam with the schedule, checkpoints, a JSONL log of every loss term, validation on the val split,\n"
              "then the stage's evaluation on eval_split. Run folder: <train.out_dir>/<name>/. Ctrl-C writes a\n"
              "checkpoint; --resume continues exactly (same config, seed and thread count).");
  p.option("config", "FILE", "YAML config (required)")
      .flag("resume", "continue the run in its folder from its checkpoint")
      .option("stop-after", "N", "stop after N steps as Ctrl-C does (checkpoint, exit 130); for testing resume")
      .overrides();
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  if (!a.has("config")) throw UsageError("--config FILE is required");
  ConfigTree tree = load_config_file(a.get("config"));
  apply_overrides(tree, a.overrides());
  int stage = 1;
  if (tree.root.IsMap() && tree.root["stage"]) {
    const YAML::Node s = tree.root["stage"];
    if (!s.IsScalar() || (s.Scalar() != "1" && s.Scalar() != "2" && s.Scalar() != "3"))
      throw ConfigError(tree.where("stage", s.Mark().line) + ": stage must be 1, 2 or 3");
    stage = std::stoi(s.Scalar());
  }
  const long long stop_after = a.has("stop-after") ? a.get_int("stop-after") : -1;
  if (stage == 2) {
    train::Stage2Options options;
    bind(tree, options);
    const train::Stage2Result r = train::run_stage2(options, to_yaml(options), a.flag("resume"), stop_after);
    if (r.interrupted) {
      std::cout << "interrupted after step " << r.steps_done << "; resume with: mvhr train --config ... --resume\n";
      return 130;
    }
    auto show = [](const std::optional<double>& v) { return v ? std::to_string(*v) : std::string("n/a"); };
    std::cout << "stage 2: " << r.steps_done << " steps in " << r.seconds << " s\n"
              << "association (" << options.eval_split << "): ours AIDP " << show(r.ours.AIDP) << " id_coverage "
              << show(r.ours.id_coverage) << " purity " << r.ours.purity << "; pose-ReID AIDP "
              << show(r.pose_reid.AIDP) << "; w/o SCL AIDP " << show(r.no_scl.AIDP) << "\n"
              << "run folder: " << r.run_dir << " (association.md)\n";
    return 0;
  }
  if (stage == 3) {
    train::Stage3Options options;
    bind(tree, options);
    const train::Stage3Result r = train::run_stage3(options, to_yaml(options), a.flag("resume"), stop_after);
    if (r.interrupted) {
      std::cout << "interrupted after step " << r.steps_done << "; resume with: mvhr train --config ... --resume\n";
      return 130;
    }
    auto mm = [](const std::optional<double>& v) { return v ? std::to_string(1000 * *v) + " mm" : std::string("n/a"); };
    auto show = [](const std::optional<double>& v) { return v ? std::to_string(*v) : std::string("n/a"); };
    std::cout << "stage 3: " << r.steps_done << " steps in " << r.seconds << " s\n"
              << "persons (" << options.eval_split << "): CA-MPJPE " << mm(r.ca_mpjpe) << " GA " << mm(r.ga_mpjpe)
              << " PA " << mm(r.pa_mpjpe) << "; triangulation CA " << mm(r.tri_ca_mpjpe) << " PA " << mm(r.tri_pa_mpjpe)
              << "\n"
              << "cameras: AE " << show(r.ae_before) << " -> " << show(r.ae_after) << " deg, s-TE "
              << show(r.ste_before) << " -> " << show(r.ste_after) << " m\n"
              << "run folder: " << r.run_dir << " (metrics.md)\n";
    return 0;
  }
  train::Stage1Options options;
  bind(tree, options);
  const train::Stage1Result r = train::run_stage1(options, to_yaml(options), a.flag("resume"), stop_after);
  if (r.interrupted) {
    std::cout << "interrupted after step " << r.steps_done << "; resume with: mvhr train --config ... --resume\n";
    return 130;
  }
  std::cout << "stage 1: " << r.steps_done << " steps in " << r.seconds << " s, " << r.mean_tokens
            << " tokens per scene\n"
            << "human awareness (" << options.eval_split << "): learned PR-AUC " << r.learned.PR_AUC << " F1 "
            << r.learned.F1 << "; mask fusion PR-AUC " << r.mask_fusion.PR_AUC << " F1 " << r.mask_fusion.F1 << "\n"
            << "run folder: " << r.run_dir << " (report.md)\n";
  return 0;
}

}  // namespace mvhr::cli
