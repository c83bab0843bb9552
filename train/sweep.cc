#include "train/sweep.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <stdexcept>

#include "scene/synth.h"
#include "train/config.h"
#include "train/pipeline.h"
#include "train/run_record.h"
#include "train/stage1.h"
#include "train/stage2.h"
#include "train/stage3.h"
#include "util/atomic_file.h"
#include "util/json_file.h"

namespace mvhr::train {

namespace fs = std::filesystem;

namespace {

constexpr const char* kMarker = ".sweep_done";

std::string where(const std::string& source, const YAML::Node& n) {
  return n.Mark().line >= 0 ? source + ":" + std::to_string(n.Mark().line + 1) : source;
}

// A YAML value as the right-hand side of an override ("3", "[64, 64]", "literal").
std::string override_value(const YAML::Node& v, const std::string& at) {
  if (v.IsScalar()) return v.Scalar();
  if (v.IsSequence()) {
    YAML::Emitter e;
    e << YAML::Flow << v;
    return e.c_str();
  }
  throw ConfigError(at + ": an override value must be a scalar or a list (use dotted keys for sections)");
}

// A pipeline section: a map inline, or the path of a config file.
ConfigTree section_tree(const ConfigTree& base, const std::string& key) {
  const YAML::Node node = base.root[key];
  ConfigTree sub;
  if (node && node.IsScalar()) {
    sub = load_config_file(node.Scalar());
  } else if (node && node.IsMap()) {
    sub.root.reset(YAML::Clone(node));
    sub.source = base.source + " (" + key + ")";
  } else {
    throw ConfigError(where(base.source, node) + ": " + key + ": expected a section or the path of a config file");
  }
  return sub;
}

std::vector<std::string> with_prefix(const std::vector<std::string>& overrides, const std::string& prefix, bool strip) {
  std::vector<std::string> out;
  for (const std::string& o : overrides)
    if (o.rfind(prefix, 0) == 0) out.push_back(strip ? o.substr(prefix.size()) : o);
  return out;
}

std::string short_hash(const std::string& h) { return h.substr(0, 12); }

// Binds a stage tree named by its hash (taken with the name "sweep", so that the name does not change it) and
// returns {hash, resolved yaml}.
std::pair<std::string, std::string> resolve_stage(ConfigTree tree, int k) {
  apply_overrides(tree, {"name=sweep"});
  const std::string h = short_hash(stage_info(k).resolve(tree).hash);
  apply_overrides(tree, {"name=s" + std::to_string(k) + "_" + h});
  return {h, stage_info(k).resolve(tree).yaml};
}

}  // namespace

SweepSpec load_sweep(const std::string& path) {
  const ConfigTree tree = load_config_file(path);
  SweepSpec s;
  s.source = path;
  if (!tree.root.IsMap()) throw ConfigError(path + ": a sweep file holds a map (base, out, variants, ...)");
  for (const auto& kv : tree.root) {
    const std::string key = kv.first.Scalar();
    static const std::set<std::string> known = {"base", "out", "cache", "threads", "seeds", "overrides", "variants"};
    if (!known.count(key))
      throw ConfigError(where(path, kv.first) + ": unknown key '" + key +
                        "' in a sweep file (known keys: base, out, cache, threads, seeds, overrides, variants)");
  }
  auto text = [&](const char* key, bool required) -> std::string {
    const YAML::Node n = tree.root[key];
    if (!n) {
      if (required) throw ConfigError(path + ": " + key + ": missing (expected a path)");
      return "";
    }
    if (!n.IsScalar() || n.Scalar().empty()) throw ConfigError(where(path, n) + ": " + key + ": expected a path");
    return n.Scalar();
  };
  s.base = text("base", true);
  s.out = text("out", true);
  s.cache = text("cache", false);
  if (const YAML::Node n = tree.root["threads"]) {
    try {
      s.threads = n.as<int>();
    } catch (const YAML::Exception&) {
      s.threads = 0;
    }
    if (s.threads < 1 || s.threads > 256)
      throw ConfigError(where(path, n) + ": threads: expected an integer in [1, 256]");
  }
  if (const YAML::Node n = tree.root["seeds"]) {
    s.seeds.clear();
    const auto parse_seed = [&](const YAML::Node& x) {
      try {
        s.seeds.push_back(x.as<std::int64_t>());
      } catch (const YAML::Exception&) {
        throw ConfigError(where(path, x) + ": seeds: expected integers, got '" + (x.IsScalar() ? x.Scalar() : "?") +
                          "'");
      }
    };
    if (n.IsSequence()) {
      for (const YAML::Node& x : n) parse_seed(x);
    } else {
      parse_seed(n);
    }
    if (s.seeds.empty()) throw ConfigError(where(path, n) + ": seeds: expected at least one seed");
    std::set<std::int64_t> uniq(s.seeds.begin(), s.seeds.end());
    if (uniq.size() != s.seeds.size()) throw ConfigError(where(path, n) + ": seeds: a seed is listed twice");
  }
  // Overrides of a variant (or, under `overrides:`, of every variant) into v, reported as `what`.
  const auto parse_overrides = [&](const YAML::Node& ov, const std::string& at, const std::string& what,
                                   SweepVariant& v) {
    if (ov && !ov.IsNull() && !ov.IsMap())
      throw ConfigError(at + ": " + what + ": expected a map of overrides such as {stage3.ablation: no_unified}");
    if (!ov || !ov.IsMap()) return;
    for (const auto& o : ov) {
      const std::string key = o.first.Scalar();
      const std::string oat = where(path, o.first) + ": " + what + ": " + key;
      const std::string value = override_value(o.second, oat);
      if (key.rfind("eval.synth.", 0) == 0) {
        v.eval_overrides.push_back(key.substr(5) + "=" + value);
      } else if (key.rfind("synth.", 0) == 0 || key.rfind("stage1.", 0) == 0 || key.rfind("stage2.", 0) == 0 ||
                 key.rfind("stage3.", 0) == 0) {
        v.overrides.push_back(key + "=" + value);
      } else {
        throw ConfigError(oat + ": override keys start with synth., stage1., stage2., stage3. or eval.synth.");
      }
    }
  };
  SweepVariant common;  // applied to every variant first, so a variant's own value of a key wins
  if (const YAML::Node n = tree.root["overrides"]) parse_overrides(n, where(path, n), "overrides", common);
  const YAML::Node vars = tree.root["variants"];
  if (!vars || !vars.IsMap() || vars.size() == 0)
    throw ConfigError(path + ": variants: expected a map of variant names to overrides (e.g. full: {})");
  const std::regex name_re("[A-Za-z0-9][A-Za-z0-9_.-]*");
  for (const auto& kv : vars) {
    SweepVariant v;
    v.name = kv.first.Scalar();
    const std::string at = where(path, kv.first);
    if (!std::regex_match(v.name, name_re))
      throw ConfigError(at + ": variant '" + v.name + "': names use letters, digits, '_', '.' and '-'");
    if (std::regex_search(v.name, std::regex("_seed[0-9]+$")))
      throw ConfigError(at + ": variant '" + v.name + "': a name must not end in _seed<k> (run folders do)");
    v.overrides = common.overrides;
    v.eval_overrides = common.eval_overrides;
    parse_overrides(kv.second, at, "variant '" + v.name + "'", v);
    s.variants.push_back(std::move(v));
  }
  return s;
}

const SweepTask& SweepPlan::task(const std::string& id) const {
  for (const SweepTask& t : tasks)
    if (t.id == id) return t;
  throw std::out_of_range("sweep: no task " + id);
}

const SweepRun& SweepPlan::run(const std::string& name) const {
  std::string names;
  for (const SweepRun& r : runs) {
    if (r.name == name) return r;
    names += (names.empty() ? "" : ", ") + r.name;
  }
  throw std::invalid_argument(spec.source + ": no run '" + name + "' (runs: " + names + ")");
}

SweepPlan plan_sweep(const SweepSpec& spec) {
  SweepPlan plan;
  plan.spec = spec;
  if (plan.spec.cache.empty()) plan.spec.cache = spec.out + "/cache";
  const ConfigTree base = load_config_file(spec.base);
  if (!base.root.IsMap()) throw ConfigError(spec.base + ": expected a pipeline config (stages, stage1, ..., synth)");
  for (const auto& kv : base.root) {
    const std::string key = kv.first.Scalar();
    if (key != "stages" && key != "stage1" && key != "stage2" && key != "stage3" && key != "synth")
      throw ConfigError(where(spec.base, kv.first) + ": unknown key '" + key +
                        "' in a sweep's base config (known keys: stages, stage1, stage2, stage3, synth)");
  }
  std::vector<int> stages;
  const YAML::Node list = base.root["stages"];
  if (!list || !list.IsSequence() || list.size() == 0)
    throw ConfigError(spec.base + ": stages: expected a list such as [1, 2, 3]");
  for (const YAML::Node& n : list) {
    if (!n.IsScalar() || (n.Scalar() != "1" && n.Scalar() != "2" && n.Scalar() != "3"))
      throw ConfigError(where(spec.base, n) + ": stages: each entry must be 1, 2 or 3");
    const int k = std::stoi(n.Scalar());
    if (!stages.empty() && k <= stages.back()) throw ConfigError(where(spec.base, n) + ": stages: must be increasing");
    stages.push_back(k);
  }
  // The base's synth section: inline (synth: {scenes: ...}) or a synth config file (holding synth:).
  ConfigTree synth_base;
  {
    const YAML::Node n = base.root["synth"];
    if (n && n.IsScalar()) {
      synth_base = load_config_file(n.Scalar());
    } else if (n && n.IsMap()) {
      synth_base.root = YAML::Node(YAML::NodeType::Map);
      synth_base.root["synth"] = YAML::Clone(n);
      synth_base.source = spec.base + " (synth)";
    } else {
      throw ConfigError(spec.base + ": synth: expected the dataset's synth section or the path of a synth config");
    }
  }
  const std::string cache = plan.spec.cache;
  const std::string threads = std::to_string(spec.threads);
  std::map<std::string, std::size_t> index;  // task id → position
  auto add_task = [&](SweepTask t, const std::string& run) -> const SweepTask& {
    auto it = index.find(t.id);
    if (it == index.end()) {
      it = index.emplace(t.id, plan.tasks.size()).first;
      plan.tasks.push_back(std::move(t));
    }
    SweepTask& kept = plan.tasks[it->second];
    kept.runs.push_back(run);
    return kept;
  };
  // A dataset from the synth base plus "synth.x=v" overrides.
  auto data_task = [&](const std::vector<std::string>& overrides, const std::string& label,
                       const std::string& run) -> std::string {
    ConfigTree t = synth_base;
    t.root.reset(YAML::Clone(synth_base.root));  // a copied Node shares the base: rebind, do not assign
    t.override_source = label;
    std::vector<std::string> ov = {"synth.threads=" + threads};
    ov.insert(ov.end(), overrides.begin(), overrides.end());
    apply_overrides(t, ov);
    scene::SynthConfigFile c;
    bind(t, c);
    const std::string h = short_hash(config_hash(c));
    SweepTask task;
    task.id = "data:" + h;
    task.kind = SweepTaskKind::kData;
    task.dir = cache + "/data/" + h;
    task.config_path = cache + "/configs/data_" + h + ".yaml";
    task.config_yaml = to_yaml(c);
    task.commands = {{"synth", "--config", task.config_path, "--out", task.dir}};
    return add_task(std::move(task), run).dir;
  };
  for (const SweepVariant& v : spec.variants)
    for (std::int64_t seed : spec.seeds) {
      SweepRun run;
      run.variant = v.name;
      run.seed = seed;
      run.name = v.name + "_seed" + std::to_string(seed);
      run.dir = spec.out + "/" + run.name;
      run.stages = stages;
      run.overrides = v.overrides;
      run.eval_overrides = v.eval_overrides;
      const std::string label = spec.source + " (variant " + v.name + ")";
      run.data = data_task(with_prefix(v.overrides, "synth.", false), label, run.name);
      const std::string data_id = "data:" + fs::path(run.data).filename().string();
      std::vector<std::string> eval_ov = with_prefix(v.overrides, "synth.", false);
      eval_ov.insert(eval_ov.end(), v.eval_overrides.begin(), v.eval_overrides.end());
      run.eval_data = v.eval_overrides.empty() ? run.data : data_task(eval_ov, label + " eval", run.name);
      const std::string eval_id = "data:" + fs::path(run.eval_data).filename().string();
      std::string previous;  // the previous stage's folder
      std::string prev_id = data_id;
      SweepTask last_stage;
      for (int k : stages) {
        const std::string key = "stage" + std::to_string(k);
        ConfigTree t = section_tree(base, key);
        t.override_source = spec.source + " (variant " + v.name + ", " + key + ")";
        chain_stage(t, k, previous.empty() ? "" : previous + "/checkpoint.ckpt", /*replace_init_from=*/true);
        std::vector<std::string> ov = {"data.dir=" + run.data, "train.seed=" + std::to_string(seed),
                                       "train.threads=" + threads, "train.out_dir=" + cache + "/stages"};
        for (const std::string& o : with_prefix(v.overrides, key + ".", true)) ov.push_back(o);
        apply_overrides(t, ov);
        auto [h, yaml] = resolve_stage(t, k);
        SweepTask task;
        task.id = key + ":" + h;
        task.kind = SweepTaskKind::kStage;
        task.stage = k;
        task.dir = cache + "/stages/s" + std::to_string(k) + "_" + h;
        task.config_path = cache + "/configs/s" + std::to_string(k) + "_" + h + ".yaml";
        task.config_yaml = yaml;
        task.commands = {{"train", "--config", task.config_path}};
        task.deps = {prev_id};
        if (k == 3) {
          Stage3Options o3;
          bind(t, o3);
          // Stage 3 evaluates its eval_split itself (the feed-forward model, its test-time steps and the baselines); a
          // run scored on the whole of that split of the same data takes its metrics instead of inferring again.
          // no_unified has no other way.
          const bool whole_split = (o3.eval_split == "test" && o3.data.max_test_scenes == 0) ||
                                   (o3.eval_split == "val" && o3.data.max_val_scenes == 0);
          run.stage3_metrics = o3.ablation == Stage3Ablation::kNoUnified || (v.eval_overrides.empty() && whole_split);
          if (run.stage3_metrics) run.split = o3.eval_split;
          if (run.stage3_metrics && !v.eval_overrides.empty())
            throw ConfigError(spec.source + ": variant '" + v.name +
                              "': eval.synth overrides need feed-forward inference, which stage3.ablation: no_unified "
                              "(evaluated inside stage 3) does not have");
        }
        const SweepTask& kept = add_task(std::move(task), run.name);
        previous = kept.dir;
        prev_id = kept.id;
        run.stage_dirs.push_back(kept.dir);
        last_stage = kept;
      }
      SweepTask rt;
      rt.id = "run:" + run.name;
      rt.kind = SweepTaskKind::kRun;
      rt.dir = run.dir;
      rt.deps = {prev_id};
      if (eval_id != prev_id && run.eval_data != run.data) rt.deps.push_back(eval_id);
      if (stages.back() == 3 && !run.stage3_metrics) {
        const std::string pred = run.dir + "/predictions";
        rt.commands = {{"infer", "--config", last_stage.config_path, "--checkpoint", previous + "/checkpoint.ckpt",
                        "--dataset", run.eval_data, "--split", "test", "--out", pred,
                        "--no-viewer"},  // pages of every test scene of every run: mvhr view makes them on demand
                       {"eval", "--pred", pred, "--gt", run.eval_data, "--out", run.dir + "/metrics.json"}};
      }
      add_task(std::move(rt), run.name);
      plan.runs.push_back(std::move(run));
    }
  return plan;
}

void write_task_configs(const SweepPlan& plan) {
  for (const SweepTask& t : plan.tasks) {
    if (t.config_path.empty()) continue;
    if (fs::exists(t.config_path) && read_file(t.config_path) == t.config_yaml) continue;
    fs::create_directories(fs::path(t.config_path).parent_path());
    write_file_atomic(t.config_path, std::string_view(t.config_yaml));
  }
}

bool task_done(const SweepPlan& plan, const SweepTask& task) {
  if (task.kind != SweepTaskKind::kRun) return fs::exists(task.dir + "/" + kMarker);
  const std::string marker = task.dir + "/sweep_run.json";
  if (!fs::exists(marker) || !fs::exists(task.dir + "/" + kRunRecordFile)) return false;  // no run.json: gather again
  const SweepRun& run = plan.run(task.id.substr(4));
  try {
    const nlohmann::json j = read_json_file(marker);
    return j.value("stage_dirs", std::vector<std::string>{}) == run.stage_dirs &&
           j.value("eval_data", std::string()) == run.eval_data;
  } catch (const std::exception&) {
    return false;
  }
}

std::vector<std::vector<std::string>> task_commands(const SweepTask& task) {
  std::vector<std::vector<std::string>> cmds = task.commands;
  if (task.kind == SweepTaskKind::kStage && fs::exists(task.dir)) {
    if (fs::exists(task.dir + "/checkpoint.ckpt"))
      cmds[0].push_back("--resume");
    else
      fs::remove_all(task.dir);  // killed before its first checkpoint: nothing to keep
  }
  if (task.kind == SweepTaskKind::kRun) {
    fs::remove(task.dir + "/sweep_run.json");
    fs::remove(task.dir + "/" + kRunRecordFile);
    fs::remove_all(task.dir + "/predictions");
    fs::create_directories(task.dir);
  }
  return cmds;
}

void finish_task(const SweepPlan& plan, const SweepTask& task, double seconds) {
  nlohmann::json j = {{"task", task.id}, {"seconds", seconds}, {"runs", task.runs}};
  if (task.kind != SweepTaskKind::kRun) {
    write_file_atomic(task.dir + "/" + kMarker, j.dump(1) + "\n");
    return;
  }
  const SweepRun& run = plan.run(task.id.substr(4));
  fs::create_directories(run.dir);
  // The stages' own reports, so the run folder is complete for `mvhr report`.
  for (std::size_t i = 0; i < run.stages.size(); ++i) {
    const char* file = run.stages[i] == 1 ? "human_confidence.json" : run.stages[i] == 2 ? "association.json" : nullptr;
    if (!file) continue;
    const std::string src = run.stage_dirs[i] + "/" + file;
    if (!fs::exists(src))
      throw std::runtime_error(src + ": missing (stage " + std::to_string(run.stages[i]) +
                               " finished without its report)");
    write_file_atomic(run.dir + "/" + file, std::string_view(read_file(src)));
  }
  if (run.stage3_metrics) {
    const std::string src = run.stage_dirs.back() + "/metrics.json";
    if (!fs::exists(src)) throw std::runtime_error(src + ": missing (stage 3 finished without its evaluation)");
    write_file_atomic(run.dir + "/metrics.json", std::string_view(read_file(src)));
    j["metrics_from"] = src;
    const std::map<std::string, std::string> from = {{result::kFeedForward, "baselines/feed_forward/metrics.json"},
                                                     {result::kMeanPose, "baselines/mean_pose/metrics.json"},
                                                     {result::kTriangulation, "baselines/triangulation/metrics.json"}};
    for (const auto& [key, file] : sweep_run_baselines()) {
      const std::string b = run.stage_dirs.back() + "/" + from.at(key);
      if (fs::exists(b)) write_file_atomic(run.dir + "/" + file, std::string_view(read_file(b)));
    }
  }
  j["variant"] = run.variant;
  for (std::size_t k = 0; k < plan.spec.variants.size(); ++k)  // the sweep file's order, for mvhr report
    if (plan.spec.variants[k].name == run.variant) j["variant_index"] = k;
  j["seed"] = run.seed;
  j["split"] = run.split;
  j["sweep"] = plan.spec.source;
  j["base"] = plan.spec.base;
  j["overrides"] = run.overrides;
  j["eval_overrides"] = run.eval_overrides;
  j["data"] = run.data;
  j["eval_data"] = run.eval_data;
  j["stages"] = run.stages;
  j["stage_dirs"] = run.stage_dirs;
  write_file_atomic(run.dir + "/sweep_run.json", j.dump(1) + "\n");
  write_sweep_run_record(run);
}

void emit_jobs(const SweepPlan& plan, const std::string& file, const std::string& program, int ranks) {
  std::string list;
  std::string extra;
  for (const std::string& x : plan.spec.cli_args) extra += " " + x;
  const std::string launch = ranks > 1 ? "mpirun -np " + std::to_string(ranks) + " " : "";
  for (const SweepRun& r : plan.runs)
    list += launch + program + " sweep --config " + plan.spec.source + extra + " --run " + r.name + "\n";
  write_file_atomic(file, std::string_view(list));
  const std::string slurm =
      "#!/bin/bash\n"
      "# Generated by mvhr sweep --emit-jobs from " +
      plan.spec.source +
      ": one array task per run; runs that share a stage wait for each other through lock files in " + plan.spec.cache +
      ".\n"
      "# Submit from the working directory the sweep's paths are relative to:  sbatch " +
      file + ".slurm\n#SBATCH --job-name=mvhr-sweep\n#SBATCH --array=0-" + std::to_string(plan.runs.size() - 1) + "\n" +
      (ranks > 1 ? "#SBATCH --ntasks=" + std::to_string(ranks) + "\n" : std::string()) +
      "#SBATCH --cpus-per-task=" + std::to_string(plan.spec.threads) + "\n#SBATCH --output=" + plan.spec.cache +
      "/logs/slurm_%A_%a.log\nset -euo pipefail\nexport OMP_NUM_THREADS=" + std::to_string(plan.spec.threads) +
      "\nmkdir -p " + plan.spec.cache + "/logs\ncmd=$(sed -n \"$((SLURM_ARRAY_TASK_ID + 1))p\" " + file + ")\n" +
      (ranks > 1 ? "cmd=\"srun -n " + std::to_string(ranks) + " ${cmd#" + launch + "}\"  # the array task's ranks\n"
                 : std::string()) +
      "echo \"$cmd\"\neval \"$cmd\"\n";
  write_file_atomic(file + ".slurm", std::string_view(slurm));
}

nlohmann::json describe_plan(const SweepPlan& plan) {
  nlohmann::json tasks = nlohmann::json::array();
  for (const SweepTask& t : plan.tasks)
    tasks.push_back({{"id", t.id}, {"dir", t.dir}, {"done", task_done(plan, t)}, {"deps", t.deps}, {"runs", t.runs}});
  nlohmann::json runs = nlohmann::json::array();
  for (const SweepRun& r : plan.runs)
    runs.push_back({{"name", r.name},
                    {"dir", r.dir},
                    {"data", r.data},
                    {"eval_data", r.eval_data},
                    {"stage_dirs", r.stage_dirs},
                    {"overrides", r.overrides},
                    {"eval_overrides", r.eval_overrides}});
  return {{"sweep", plan.spec.source},    {"out", plan.spec.out}, {"cache", plan.spec.cache},
          {"threads", plan.spec.threads}, {"runs", runs},         {"tasks", tasks}};
}

}  // namespace mvhr::train
