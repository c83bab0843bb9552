// mvhr bench: performance cases printed as JSON {"results": [{"name", "median_ms", ...}]}, comparable across
// commits and against the reference programs in bench/reference/ (run them in the same minute).
#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <functional>
#include <iostream>
#include <sstream>

#include "apps/args.h"
#include "apps/commands.h"
#include "bench/autodiff/autodiff_cases.h"
#include "bench/bench_util.h"
#include "bench/smpl/smpl_cases.h"
#include "bench/train/stage1_cases.h"
#include "util/atomic_file.h"
#include "util/log.h"

namespace mvhr::cli {

namespace {

std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string item; std::getline(ss, item, ',');)
    if (!item.empty()) out.push_back(item);
  return out;
}

// A suite of named cases, each built by make(name) as a step closure, timed by bench::time_it.
struct CaseSuite {
  std::string name, summary;
  std::vector<std::string> cases;
  std::function<std::function<void()>(const std::string&)> make;
  std::string default_reps, default_warmup;
};

int run_case_suite(const CaseSuite& suite, std::span<const std::string> args) {
  std::string names;
  for (const auto& n : suite.cases) names += "  " + n + "\n";
  ArgParser p("mvhr bench " + suite.name, suite.summary);
  p.option("cases", "A,B", "comma-separated case names (default: all)")
      .option("reps", "N", "timed repetitions per case", suite.default_reps)
      .option("warmup", "N", "untimed repetitions first", suite.default_warmup)
      .option("threads", "N", "OpenMP/Eigen threads", "2")
      .option("out", "FILE", "also write the JSON here")
      .epilog("cases:\n" + names);
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  const long long reps = a.get_int("reps"), warmup = a.get_int("warmup"), threads = a.get_int("threads");
  if (reps < 1) throw UsageError("--reps must be >= 1, got " + std::to_string(reps));
  if (warmup < 0) throw UsageError("--warmup must be >= 0, got " + std::to_string(warmup));
  if (threads < 1) throw UsageError("--threads must be >= 1, got " + std::to_string(threads));
  const std::vector<std::string> cases = a.has("cases") ? split_commas(a.get("cases")) : suite.cases;
  for (const auto& c : cases)
    if (std::find(suite.cases.begin(), suite.cases.end(), c) == suite.cases.end())
      throw UsageError("--cases: unknown case '" + c + "'; known:\n" + names);
  bench::set_threads(int(threads));
  nlohmann::json results = nlohmann::json::array();
  for (const auto& name : cases) {
    MVHR_LOG(INFO) << "bench " << suite.name << ": " << name << " (" << reps << " reps)";
    auto step = suite.make(name);
    results.push_back(bench::time_it(name, step, int(reps), int(warmup)).to_json());
  }
  nlohmann::json out = {{"suite", suite.name},
                        {"threads", threads},
                        {"eigen_simd", Eigen::SimdInstructionSetsInUse()},
                        {"results", results}};
  const std::string text = out.dump(1);
  std::cout << text << std::endl;
  if (auto path = a.get_optional("out")) write_file_atomic(*path, text + "\n");
  return 0;
}

int bench_autodiff(std::span<const std::string> args) {
  return run_case_suite({"autodiff",
                         "Times the autodiff cases (float32): MLP 128-256-256-64 training steps, the prototype "
                         "contrastive\nloss, and 6D rotations + the SMPL kinematic chain; medians after a warm-up.",
                         bench::autodiff_case_names(), bench::make_autodiff_case, "7", "2"},
                        args);
}

int bench_smpl(std::span<const std::string> args) {
  return run_case_suite(
      {"smpl",
       "Times the SMPL body model (float32, random SMPL-shaped arrays: 6890 vertices, 207 pose blend "
       "shapes,\n10 betas; 6D pose, translation, scale) for 1, 4 and 16 persons, forward and forward + "
       "backward.",
       bench::smpl_case_names(), bench::make_smpl_case, "20", "3"},
      args);
}

int bench_stage1(std::span<const std::string> args) {
  return run_case_suite({"stage1",
                         "Times one stage-1 training step (GaussianHead on the tokens of a synthetic 4-view 256x256\n"
                         "scene, 4 splats, losses; forward + backward) and the forward pass alone; medians.",
                         bench::stage1_case_names(), bench::make_stage1_case, "20", "3"},
                        args);
}

}  // namespace

int cmd_bench(std::span<const std::string> args) {
  const std::string suites = "autodiff, smpl, splat, stage1, pipeline, register, stream";
  if (args.empty() || args[0] == "--help" || args[0] == "-h") {
    std::cout << "usage: mvhr bench SUITE [options]\n\nRuns a benchmark suite and prints JSON results.\n\n"
                 "suites:\n  autodiff  the autodiff engine (mvhr bench autodiff --help)\n"
                 "  smpl      the SMPL body model (mvhr bench smpl --help)\n"
                 "  splat     the Gaussian splatting rasterizer (mvhr bench splat --help)\n"
                 "  stage1    one stage-1 training step (mvhr bench stage1 --help)\n"
                 "  pipeline  feed-forward inference by number of views (mvhr bench pipeline --help)\n"
                 "  register  camera registration before fusion, metrics before/after (mvhr bench register --help)\n"
                 "  stream    stage 3's prepared scenes streamed at N scenes (mvhr bench stream --help)\n";
    return args.empty() ? 2 : 0;
  }
  if (args[0] == "autodiff") return bench_autodiff(args.subspan(1));
  if (args[0] == "smpl") return bench_smpl(args.subspan(1));
  if (args[0] == "splat") return bench_splat(args.subspan(1));
  if (args[0] == "stage1") return bench_stage1(args.subspan(1));
  if (args[0] == "pipeline") return bench_pipeline(args.subspan(1));
  if (args[0] == "register") return bench_register(args.subspan(1));
  if (args[0] == "stream") return bench_stream(args.subspan(1));
  throw UsageError("unknown benchmark suite '" + args[0] + "'; known: " + suites);
}

}  // namespace mvhr::cli
