// mvhr train end to end on a tiny generated dataset: a run stopped like Ctrl-C exits 130 and --resume finishes it;
// bad configs exit 2 naming the key; an existing run is not overwritten without --resume.
#include <algorithm>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "tests/apps/cli_fixture.h"
#include "util/atomic_file.h"

namespace mvhr::cli {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

TEST_F(CliTest, TrainStopsResumesAndReports) {
  const std::string data = (dir_ / "data").string();
  Result r = run({"synth", "--out", data, "synth.scenes=4", "synth.width=64", "synth.height=64", "synth.stride=4",
                  "synth.max_persons=2", "synth.geo_channels=4", "synth.split=[0.5, 0.25, 0.25]"});
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string cfg = write("s1.yaml", "stage: 1\nname: t\ndata:\n  dir: " + data +
                                               "\nfusion:\n  sigma: 0.04\n  min_weight: 0.05\nhead:\n  hidden: [8]\n"
                                               "train:\n  steps: 6\n  log_every: 1\n  threads: 2\n  out_dir: " +
                                               (dir_ / "runs").string() + "\nval_every: 3\n");
  r = run({"train", "--config", cfg, "--stop-after", "3"});
  EXPECT_EQ(r.status, 130) << r.err;
  EXPECT_THAT(r.out, HasSubstr("--resume"));
  r = run({"train", "--config", cfg});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("--resume"));
  r = run({"train", "--config", cfg, "--resume"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("human awareness"));
  const std::string run_dir = (dir_ / "runs" / "t").string();
  const nlohmann::json hc = nlohmann::json::parse(read_file(run_dir + "/human_confidence.json"));
  EXPECT_TRUE(hc.contains("learned"));
  EXPECT_TRUE(fs::exists(run_dir + "/report.md"));
  const std::string config_before = read_file(run_dir + "/config.yaml");
  r = run({"train", "--config", cfg, "--resume", "train.lr=0.5"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("config hash"));
  // Refused before anything is written: the run's config.yaml is still the one its checkpoint was made with.
  EXPECT_EQ(read_file(run_dir + "/config.yaml"), config_before);
}

TEST_F(CliTest, TrainBadConfigNamesTheKey) {
  const std::string cfg = write("bad.yaml", "stage: 1\nloss:\n  lambda_msk: 2\n");
  Result r = run({"train", "--config", cfg});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("loss.lambda_msk"));
  EXPECT_THAT(r.err, HasSubstr("lambda_mask"));  // did you mean
  r = run({"train", "--config", write("s4.yaml", "stage: 4\n")});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("stage"));
  r = run({"train", "--config",
           write("nodata.yaml",
                 "stage: 1\ndata:\n  dir: /nonexistent/data\ntrain:\n  out_dir: " + (dir_ / "runs").string() + "\n")});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("/nonexistent/data/splits.json"));
  EXPECT_FALSE(fs::exists(dir_ / "runs")) << "no run folder for bad data";
}

TEST_F(CliTest, PipelineRunsTheStagesInARowThenInferAndEval) {
  const std::string data = (dir_ / "data").string();
  Result r = run({"synth", "--out", data, "synth.scenes=4", "synth.width=64", "synth.height=64", "synth.stride=4",
                  "synth.max_persons=2", "synth.geo_channels=4", "synth.pose_channels=4", "synth.app_channels=4",
                  "synth.split=[0.5, 0.25, 0.25]"});
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string runs = (dir_ / "runs").string();
  const std::string common =
      "data:\n    dir: " + data + "\n  train:\n    steps: 3\n    threads: 2\n    out_dir: " + runs + "\n";
  const std::string model1 = "  fusion:\n    sigma: 0.04\n    min_weight: 0.05\n  head:\n    hidden: [8]\n";
  const std::string small =
      "  sampling:\n    tau_h: 0.3\n  embed:\n    hidden: [8]\n  projection:\n    hidden: [8]\n"
      "  cross_modal:\n    hidden: [8]\n";
  // Stage 3 from a file path, stages 1 and 2 inline.
  // Each stage's config names its own model sections only.
  const std::string s3 = write("s3.yaml", "name: p3\n" + std::string("data:\n  dir: ") + data +
                                              "\npooling:\n  hidden: [8]\n  token_dim: 8\n  s_min: 0.1\n"
                                              "smpl_head:\n  hidden: [8]\ntrain:\n  steps: 3\n  threads: 2\n"
                                              "  out_dir: " +
                                              runs + "\n");
  const std::string cfg = write("pipe.yaml", "stages: [1, 2, 3]\nstage1:\n  name: p1\n  val_every: 0\n  " + common +
                                                 model1 + "stage2:\n  name: p2\n  loss:\n    pixels_per_view: 16\n  " +
                                                 common + small + "stage3: " + s3 + "\n");
  r = run({"train", "--config", cfg, "stage3.train.steps=4"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("stage 3: 4 steps"));
  for (const char* f : {"p1/human_confidence.json", "p2/association.json", "p3/metrics.json", "p1/run.json",
                        "p2/run.json", "p3/run.json"})
    EXPECT_TRUE(fs::exists(dir_ / "runs" / f)) << f;
  const nlohmann::json p3 = nlohmann::json::parse(read_file(runs + "/p3/provenance.json"));
  EXPECT_THAT(p3.dump(), HasSubstr("p2/checkpoint.ckpt")) << "stage 3 started from stage 2";
  // --resume: all stages finished, nothing retrains.
  r = run({"train", "--config", cfg, "--resume", "stage3.train.steps=4"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("stage 3 already finished"));
  // A pipeline override must name its stage.
  r = run({"train", "--config", cfg, "train.steps=2"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("stageK."));
  // Inference from the stage-3 run, then eval of its predictions.
  const std::string pred = (dir_ / "pred").string();
  r = run({"infer", "--config", runs + "/p3/config.yaml", "--checkpoint", runs + "/p3/checkpoint.ckpt", "--dataset",
           data, "--out", pred});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("3D view: " + pred + "/"));
  for (const auto& e : fs::directory_iterator(pred))
    if (e.is_directory()) {
      EXPECT_TRUE(fs::exists(e.path() / "viewer.html")) << e.path();
    }
  r = run({"eval", "--pred", pred, "--gt", data});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("CA-MPJPE"));
  // The page of every scene against the truth; infer --no-viewer writes none.
  r = run({"view", pred, "--gt", data, "--out", (dir_ / "all.html").string()});
  ASSERT_EQ(r.status, 0) << r.err;
  r = run({"infer", "--config", runs + "/p3/config.yaml", "--checkpoint", runs + "/p3/checkpoint.ckpt", "--dataset",
           data, "--out", pred + "_bare", "--no-viewer"});
  ASSERT_EQ(r.status, 0) << r.err;
  for (const auto& e : fs::directory_iterator(pred + "_bare"))
    if (e.is_directory()) {
      EXPECT_FALSE(fs::exists(e.path() / "viewer.html")) << e.path();
    }
  // A model that differs from the checkpoint's is refused, naming the key.
  r = run({"infer", "--config", runs + "/p3/config.yaml", "--checkpoint", runs + "/p3/checkpoint.ckpt", "--dataset",
           data, "--out", pred, "pooling.token_dim=4"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("pooling.token_dim"));
  // A later stage that sets a frozen key (part of an earlier stage's model spec) is refused before anything runs,
  // naming the key, the checkpoint and its value there.
  const std::string frozen =
      write("frozen.yaml", "stage: 3\ninit_from: " + runs + "/p2/checkpoint.ckpt\nfusion:\n  sigma: 0.05\n");
  r = run({"config", "--schema", "stage3", "--config", frozen});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("frozen.yaml:4: fusion.sigma is part of the model spec of stage 1"));
  EXPECT_THAT(r.err, HasSubstr(runs + "/p2/checkpoint.ckpt (there: fusion.sigma = 0.04)"));
  r = run({"train", "--config",
           write("frozen2.yaml", "stage: 2\ninit_from: " + runs + "/p1/checkpoint.ckpt\nhead:\n  hidden: [8]\n")});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("head.hidden is part of the model spec of stage 1"));
  EXPECT_THAT(r.err, HasSubstr("(there: head.hidden = [8])"));
  // The stage-3 checkpoint stores the whole spec (mvhr ckpt info shows it).
  r = run({"ckpt", "info", runs + "/p3/checkpoint.ckpt"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("\"model_spec\""));
}

TEST_F(CliTest, ConfigSchemaPrintsTheStageDefaults) {
  for (const char* s : {"stage1", "stage2", "stage3"}) {
    const Result r = run({"config", "--schema", s, "--comments"});
    EXPECT_EQ(r.status, 0) << s << ": " << r.err;
    if (std::string(s) != "stage1") {
      EXPECT_THAT(r.out, HasSubstr("init_from")) << s;
    }
    EXPECT_THAT(r.out, HasSubstr("train:")) << s;
  }
  EXPECT_THAT(run({"config", "--schema", "stage1"}).out, HasSubstr("fusion:"));
  EXPECT_THAT(run({"config", "--schema", "stage3"}).out, HasSubstr("smpl_head:"));
  EXPECT_THAT(run({"config", "--schema", "stage3"}).out, ::testing::Not(HasSubstr("cross_modal:")));
}

// Every config the project ships passes `mvhr config --config FILE` with the schema taken from the file (a stage
// config's stage:, a pipeline, a sweep and its base, a synth config, the fit demo), run from the source folder as
// their relative paths expect.
TEST_F(CliTest, EveryShippedConfigPassesConfigCheck) {
  const char* src = std::getenv("MVHR_SOURCE_DIR");
  ASSERT_NE(src, nullptr) << "MVHR_SOURCE_DIR is set by ctest";
  std::vector<fs::path> files;
  for (const auto& e : fs::recursive_directory_iterator(fs::path(src) / "configs"))
    if (e.is_regular_file() && e.path().extension() == ".yaml") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  ASSERT_GT(files.size(), 10u);
  const fs::path before = fs::current_path();
  fs::current_path(src);
  std::map<std::string, int> kinds;
  for (const fs::path& f : files) {
    const Result r = run({"config", "--config", fs::relative(f, src).string()});
    EXPECT_EQ(r.status, 0) << f << ": " << r.err;
    const std::size_t at = r.out.find("# mvhr config: ");
    if (at != std::string::npos) ++kinds[r.out.substr(at + 15, r.out.find_first_of(" ,", at + 15) - at - 15)];
  }
  fs::current_path(before);
  // The shapes seen: schema lines ("schema stageN"), pipelines and sweeps.
  EXPECT_GT(kinds["sweep"], 0);
  EXPECT_GT(kinds["pipeline"], 0);
  EXPECT_GT(kinds["schema"], 0);
  // A file that is none of them names what it tried.
  const std::string bad = write("bad.yaml", "stage: 2\nnot_a_key: 1\n");
  const Result r = run({"config", "--config", bad});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("not_a_key"));
}

// The key=value examples each command's --help gives are real: they bind against the configs the command takes.
TEST_F(CliTest, HelpExamplesAreReal) {
  const char* src = std::getenv("MVHR_SOURCE_DIR");
  ASSERT_NE(src, nullptr);
  const fs::path before = fs::current_path();
  fs::current_path(src);
  // command → the `mvhr config` arguments its examples are checked with.
  const std::vector<std::pair<std::string, std::vector<std::string>>> cases = {
      {"train", {"--config", "configs/stage1.yaml"}},
      {"fit", {"--schema", "fit"}},
      {"synth", {"--schema", "synth"}},
      {"config", {"--config", "configs/stage2.yaml"}},
      {"infer", {"--config", "configs/stage3.yaml"}}};
  for (const auto& [cmd, check] : cases) {
    const Result help = run({cmd, "--help"});
    ASSERT_EQ(help.status, 0) << cmd;
    std::size_t at = help.out.find("e.g. ");
    ASSERT_NE(at, std::string::npos) << cmd << " --help gives no example";
    std::vector<std::string> plain, staged;
    for (; at != std::string::npos; at = help.out.find("e.g. ", at + 1)) {
      std::istringstream words(help.out.substr(at + 5, help.out.find('\n', at) - at - 5));
      std::string w;
      while (words >> w && w.find('=') != std::string::npos) {
        while (!w.empty() && (w.back() == ';' || w.back() == ',' || w.back() == ')')) w.pop_back();
        (w.rfind("stage", 0) == 0 && w[5] >= '1' && w[5] <= '3' ? staged : plain).push_back(w);
      }
    }
    ASSERT_FALSE(plain.empty()) << cmd;
    std::vector<std::string> args = {"config"};
    args.insert(args.end(), check.begin(), check.end());
    args.insert(args.end(), plain.begin(), plain.end());
    const Result r = run(args);
    EXPECT_EQ(r.status, 0) << cmd << ": " << r.err;
    if (!staged.empty()) {
      std::vector<std::string> p = {"config", "--config", "configs/demo/pipeline.yaml"};
      p.insert(p.end(), staged.begin(), staged.end());
      const Result rp = run(p);
      EXPECT_EQ(rp.status, 0) << cmd << " (pipeline example): " << rp.err;
    }
  }
  fs::current_path(before);
  // A mistyped option gets a suggestion, an abbreviation too.
  EXPECT_THAT(run({"train", "--cfg", "x.yaml"}).err, HasSubstr("did you mean --config?"));
  EXPECT_THAT(
      run({"infer", "--config", "c.yaml", "--checkpoint", "c.ckpt", "--dataset", "d", "--out", "o", "--split", "tset"})
          .err,
      HasSubstr("did you mean test?"));
  EXPECT_THAT(run({"report", "--help"}).out, Not(HasSubstr("(repeatable) (repeatable)")));
  EXPECT_THAT(run({"train", "--help"}).out, HasSubstr("--config FILE"));
  EXPECT_THAT(run({"train", "--help"}).out, Not(HasSubstr("[--config FILE]")));
}

}  // namespace
}  // namespace mvhr::cli
