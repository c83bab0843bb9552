// mvhr bench pipeline: the runtime study — per-stage time and peak memory of feed-forward inference (no backbone,
// no test-time refinement) on generated scenes with 1, 2, 4, ... views, as JSON.
#include <omp.h>

#include <algorithm>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "apps/args.h"
#include "apps/commands.h"
#include "scene/synth.h"
#include "smpl/model_io.h"
#include "smpl/test_body.h"
#include "train/config.h"
#include "train/stage3.h"
#include "util/atomic_file.h"
#include "util/json_file.h"
#include "util/memory.h"

namespace mvhr::cli {

namespace {
std::vector<int> parse_views(const std::string& s) {
  std::vector<int> v;
  std::stringstream in(s);
  for (std::string tok; std::getline(in, tok, ',');) {
    std::size_t used = 0;
    int n = 0;
    try {
      n = std::stoi(tok, &used);
    } catch (...) {
      used = 0;
    }
    if (used != tok.size() || n < 1 || n > 32) throw UsageError("--views: '" + tok + "' is not a count in 1..32");
    v.push_back(n);
  }
  if (v.empty()) throw UsageError("--views: no view counts given");
  return v;
}

double median(std::vector<double> x) {
  std::sort(x.begin(), x.end());
  return x.empty() ? 0 : x[x.size() / 2];
}
}  // namespace

int bench_pipeline(std::span<const std::string> args) {
  ArgParser p("mvhr bench pipeline",
              "The runtime study: feed-forward inference (lift + aggregate + decode | sampling, fusion, embeddings,\n"
              "clusters, instance maps | pooling + SMPL), without the backbone and without test-time refinement, on\n"
              "one generated scene (mvhr synth defaults otherwise, 2 persons, seeded) with as many cameras as the\n"
              "largest count, evenly spaced on a ring; each count uses an evenly spread subset. Medians of\n"
              "--reps runs per stage, peak RSS per view count, and t(max)/t(min). With --checkpoint the trained\n"
              "model runs (its --config is required); without, untrained networks of the default config.");
  p.option("views", "LIST", "view counts", "1,2,4,8,16,32")
      .option("config", "FILE", "stage-3 config of --checkpoint (e.g. runs/<name>/config.yaml)")
      .option("checkpoint", "C", "a stage-3 checkpoint")
      .option("size", "PX", "image width and height", "256")
      .option("reps", "N", "timed repetitions", "3")
      .option("warmup", "N", "untimed repetitions first", "1")
      .option("threads", "N", "OpenMP threads", "2")
      .option("synth", "FILE",
              "synth config of the generated scene (default: the synth.json of --config's dataset when it has one, "
              "so that the maps have the channels the model was trained on; else the defaults)")
      .option("scenes-dir", "DIR", "where the generated scenes go (kept; default: a temporary folder, removed)")
      .option("out", "FILE", "also write the JSON here")
      .overrides("override a key of --config (dotted path), e.g. data.registration.enabled=false");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  const std::vector<int> views = parse_views(a.get("views"));
  const long long reps = a.get_int("reps"), warmup = a.get_int("warmup"), threads = a.get_int("threads");
  const long long size = a.get_int("size");
  if (reps < 1 || warmup < 0 || threads < 1) throw UsageError("--reps >= 1, --warmup >= 0, --threads >= 1");
  if (size < 16 || size % 8 != 0) throw UsageError("--size must be a multiple of 8 and >= 16");
  if (a.has("checkpoint") != a.has("config")) throw UsageError("--checkpoint and --config go together");
  omp_set_num_threads(int(threads));
  const bool temp = !a.has("scenes-dir");
  const std::string root =
      temp ? (std::filesystem::temp_directory_path() / ("mvhr_bench_pipeline_" + std::to_string(::getpid()))).string()
           : a.get("scenes-dir");
  train::Stage3Options o;
  if (a.has("config")) {
    ConfigTree tree = load_config_file(a.get("config"));
    apply_overrides(tree, a.overrides());
    bind(tree, o);
  } else if (!a.overrides().empty()) {
    throw UsageError("key=value overrides change --config: give one");
  }
  o.test_time.refine.enabled = false;
  o.train.threads = int(threads);
  const smpl::SmplModelData body = smpl::make_test_body();
  nlohmann::json results = nlohmann::json::array();
  std::optional<train::Pipeline> pipe;
  double t_first = 0, t_last = 0;
  // One generated scene with the most cameras (evenly spaced on a ring); each view count takes an evenly spread
  // subset of them, so every count sees the same people and occluders.
  const int vmax = *std::max_element(views.begin(), views.end());
  scene::SynthConfigFile synth;
  if (auto path = a.get_optional("synth")) {
    bind(load_config_file(*path), synth);
  } else if (a.has("config") && std::filesystem::exists(o.data.dir + "/synth.json")) {
    const std::string meta_path = o.data.dir + "/synth.json";
    const nlohmann::json meta = read_json_file(meta_path);
    if (!meta.is_object() || !meta.contains("config") || !meta["config"].is_string())
      throw std::runtime_error(meta_path + ": \"config\": expected the generator's YAML config as a string");
    bind(parse_config_string(meta["config"].get<std::string>(), meta_path), synth);
  }
  scene::SynthOptions so = synth.synth;
  so.scenes = 1;
  so.min_views = so.max_views = vmax;
  so.min_persons = so.max_persons = 2;
  so.width = so.height = int(size);
  so.split = {1, 0, 0};
  so.threads = int(threads);
  const std::string dir = root + "/views_" + std::to_string(vmax) + "_" + config_hash(so);
  if (!std::filesystem::exists(dir + "/splits.json")) {
    std::filesystem::create_directories(dir);
    smpl::write_smpl_model(dir + "/test_body.npz", body, false);
    scene::generate_dataset(so, body, dir, to_yaml(so), config_hash(so));
  }
  const std::string bundle_dir = dir + "/" + scene::synth_scene_name(0);
  for (int V : views) {
    if (!pipe) {
      if (!a.has("config")) o.data.dir = dir;  // the generated body model
      pipe.emplace(o, a.has("checkpoint") ? a.get("checkpoint") : std::string());
    }
    // Read the whole bundle, keep V of its views and drop the rest before the memory high-water mark is reset.
    scene::SceneBundle bundle = train::Pipeline::read(bundle_dir);
    std::vector<scene::BundleView> all_views = std::move(bundle.views);
    const std::vector<geom::Camera> all_cameras = std::move(bundle.cameras);
    bundle.views.clear();
    bundle.cameras.clear();
    std::vector<std::string> used;
    for (int k = 0; k < V; ++k) {
      const std::size_t i = static_cast<std::size_t>(static_cast<long long>(k) * vmax / V);
      bundle.views.push_back(std::move(all_views[i]));
      bundle.cameras.push_back(all_cameras[i]);
      used.push_back(all_cameras[i].name);
    }
    all_views.clear();
    all_views.shrink_to_fit();
    reset_peak_rss();
    std::map<std::string, std::vector<double>> stages;
    std::vector<double> totals, feedforward;
    int persons = 0;
    long long tokens = 0, human_tokens = 0;
    nlohmann::json maps;
    for (long long r = 0; r < warmup + reps; ++r) {
      const train::PipelineOutput out = pipe->run(bundle, bundle_dir, "");
      if (r < warmup) continue;
      persons = out.persons;
      tokens = out.timing["tokens"].get<long long>();
      human_tokens = out.timing["human_tokens"].get<long long>();
      maps = out.timing["instance_maps"];
      totals.push_back(out.timing["total_s"].get<double>());
      feedforward.push_back(totals.back() - out.timing["stages_s"]["refinement"].get<double>());
      for (const auto& [k, v] : out.timing["stages_s"].items()) stages[k].push_back(v.get<double>());
    }
    nlohmann::json st = nlohmann::json::object();
    for (const auto& [k, v] : stages) st[k] = median(v);
    const double t = median(totals);
    if (results.empty()) t_first = t;
    t_last = t;
    results.push_back({{"views", V},
                       {"cameras", used},
                       {"stages_s", st},
                       {"total_s", t},
                       {"feedforward_s", median(feedforward)},
                       {"persons", persons},
                       {"tokens", tokens},
                       {"human_tokens", human_tokens},
                       // per view: what each view's instance-map render projected and blended
                       {"instance_maps_per_view",
                        {{"gaussians", maps["gaussians"].get<double>() / V},
                         {"tile_pairs", maps["tile_pairs"].get<double>() / V},
                         {"pixel_pairs", maps["pixel_pairs"].get<double>() / V}}},
                       {"peak_rss_mb", peak_rss_mb()}});
    std::cerr << "pipeline: " << V << " views: " << t << " s\n";
  }
  if (temp) std::filesystem::remove_all(root);
  nlohmann::json j = {{"results", results},
                      {"ratio_last_first", t_first > 0 ? t_last / t_first : 0.0},
                      {"threads", threads},
                      {"trained", a.has("checkpoint")}};
  const std::string text = j.dump(1);
  if (auto out = a.get_optional("out")) write_file_atomic(*out, text + "\n");
  std::cout << text << std::endl;
  return 0;
}

}  // namespace mvhr::cli
