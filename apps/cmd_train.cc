// mvhr train: run a training stage from a YAML config (the config's `stage:` key picks it; 1 by default), or the
// stages of a pipeline config (`stages: [1, 2, 3]`) in a row.
#include <filesystem>
#include <iostream>

#include "apps/args.h"
#include "apps/commands.h"
#include "train/config.h"
#include "train/run_record.h"
#include "train/stage1.h"
#include "train/stage2.h"
#include "train/stage3.h"

namespace mvhr::cli {

namespace {

// One stage from its config tree; the exit status (130 when interrupted).
int run_stage(int stage, const ConfigTree& tree, bool resume, long long stop_after) {
  if (stage == 2) {
    train::Stage2Options options;
    bind(tree, options);
    const train::Stage2Result r = train::run_stage2(options, to_yaml(options), resume, stop_after);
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
    const train::Stage3Result r = train::run_stage3(options, to_yaml(options), resume, stop_after);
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
  const train::Stage1Result r = train::run_stage1(options, to_yaml(options), resume, stop_after);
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

int stage_of(const ConfigTree& tree) {
  int stage = 1;
  if (tree.root.IsMap() && tree.root["stage"]) {
    const YAML::Node s = tree.root["stage"];
    if (!s.IsScalar() || (s.Scalar() != "1" && s.Scalar() != "2" && s.Scalar() != "3"))
      throw ConfigError(tree.where("stage", s.Mark().line) + ": stage must be 1, 2 or 3");
    stage = std::stoi(s.Scalar());
  }
  return stage;
}

// The run folder a stage config trains into (finished when it holds run.json, the record written last).
std::string run_folder(int stage, const ConfigTree& tree) {
  if (stage == 1) {
    train::Stage1Options o;
    bind(tree, o);
    return o.train.out_dir + "/" + o.name;
  }
  if (stage == 2) {
    train::Stage2Options o;
    bind(tree, o);
    return o.train.out_dir + "/" + o.name;
  }
  train::Stage3Options o;
  bind(tree, o);
  return o.train.out_dir + "/" + o.name;
}

// A pipeline config: `stages: [1, 2, 3]` and a section (or a config file path) per stage, `stage1:`, `stage2:`,
// `stage3:`. A stage without init_from starts from the previous stage's checkpoint. Overrides are
// `stageK.key=value`. With --resume, finished stages are skipped and an unfinished one continues.
int run_pipeline(const ConfigTree& tree, std::span<const std::string> overrides, bool resume) {
  const YAML::Node list = tree.root["stages"];
  if (!list.IsSequence() || list.size() == 0)
    throw ConfigError(tree.where("stages", list.Mark().line) + ": stages must be a list such as [1, 2, 3]");
  std::vector<int> stages;
  for (const YAML::Node& n : list) {
    if (!n.IsScalar() || (n.Scalar() != "1" && n.Scalar() != "2" && n.Scalar() != "3"))
      throw ConfigError(tree.where("stages", n.Mark().line) + ": stages: each entry must be 1, 2 or 3");
    const int k = std::stoi(n.Scalar());
    if (!stages.empty() && k <= stages.back())
      throw ConfigError(tree.where("stages", n.Mark().line) + ": stages must be increasing");
    stages.push_back(k);
  }
  for (const auto& kv : tree.root) {
    const std::string key = kv.first.Scalar();
    if (key != "stages" && key != "stage1" && key != "stage2" && key != "stage3")
      throw ConfigError(tree.where(key, kv.first.Mark().line) + ": unknown key '" + key +
                        "' in a pipeline config (known keys: stages, stage1, stage2, stage3)");
  }
  for (const std::string& ov : overrides)
    if (ov.rfind("stage1.", 0) != 0 && ov.rfind("stage2.", 0) != 0 && ov.rfind("stage3.", 0) != 0)
      throw ConfigError("command line: override '" + ov + "': in a pipeline, overrides start with stageK.");
  std::string previous_checkpoint;
  for (int k : stages) {
    const std::string key = "stage" + std::to_string(k);
    const YAML::Node node = tree.root[key];
    ConfigTree sub;
    if (node && node.IsScalar()) {
      sub = load_config_file(node.Scalar());
    } else if (node && node.IsMap()) {
      sub.root = YAML::Clone(node);
      sub.source = tree.source + " (" + key + ")";
    } else {
      throw ConfigError(tree.source + ": " + key + ": expected a section or the path of a stage config (stages lists " +
                        std::to_string(k) + ")");
    }
    if (sub.root["stage"] && sub.root["stage"].Scalar() != std::to_string(k))
      throw ConfigError(sub.source + ": stage: " + sub.root["stage"].Scalar() + " under " + key);
    sub.root["stage"] = k;
    if (k > 1 && !sub.root["init_from"] && !previous_checkpoint.empty()) sub.root["init_from"] = previous_checkpoint;
    std::vector<std::string> mine;
    for (const std::string& ov : overrides)
      if (ov.rfind(key + ".", 0) == 0) mine.push_back(ov.substr(key.size() + 1));
    apply_overrides(sub, mine);
    const std::string dir = run_folder(k, sub);
    previous_checkpoint = dir + "/checkpoint.ckpt";
    if (resume && std::filesystem::exists(dir + "/" + train::kRunRecordFile)) {  // written last, with the results
      std::cout << "pipeline: stage " << k << " already finished in " << dir << "\n";
      continue;
    }
    const bool continue_run = resume && std::filesystem::exists(dir + "/checkpoint.ckpt");
    std::cout << "pipeline: stage " << k << (continue_run ? " (resumed)" : "") << " -> " << dir << "\n";
    const int rc = run_stage(k, sub, continue_run, -1);
    if (rc != 0) return rc;
  }
  return 0;
}

}  // namespace

int cmd_train(std::span<const std::string> args) {
  ArgParser p("mvhr train",
              "Trains one stage of the method from a YAML config (configs/stage1.yaml, ...): seeded scene order,\n"
              "Adam with the schedule, checkpoints, a JSONL log of every loss term, validation on the val split,\n"
              "then the stage's evaluation on eval_split. Run folder: <train.out_dir>/<name>/. Ctrl-C writes a\n"
              "checkpoint; --resume continues exactly (same config, seed and thread count).\n"
              "A pipeline config (`stages: [1, 2, 3]` with a section or config path per stage, stage1: ...) runs\n"
              "the stages in a row, each starting from the previous one's checkpoint; overrides are stageK.key=value;\n"
              "--resume skips finished stages and continues an unfinished one.");
  p.option("config", "FILE", "YAML config (required)")
      .flag("resume", "continue the run in its folder from its checkpoint")
      .option("stop-after", "N", "stop after N steps as Ctrl-C does (checkpoint, exit 130); for testing resume")
      .overrides();
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  if (!a.has("config")) throw UsageError("--config FILE is required");
  ConfigTree tree = load_config_file(a.get("config"));
  if (tree.root.IsMap() && tree.root["stages"]) {
    if (a.has("stop-after")) throw UsageError("--stop-after is for single-stage configs");
    return run_pipeline(tree, a.overrides(), a.flag("resume"));
  }
  apply_overrides(tree, a.overrides());
  const long long stop_after = a.has("stop-after") ? a.get_int("stop-after") : -1;
  return run_stage(stage_of(tree), tree, a.flag("resume"), stop_after);
}

}  // namespace mvhr::cli
