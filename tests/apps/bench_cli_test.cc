// mvhr bench pipeline end to end on a tiny generated scene: one result per view count, each an evenly spread
// subset of the same scene's cameras, the per-stage times, and errors for bad --views. mvhr bench register on a
// tiny dataset: per-scene camera metrics before and after, and their means. mvhr bench stream: every use read
// within the reader's capacity, the cache holding the asked number of entries.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <set>

#include "tests/apps/cli_fixture.h"
#include "train/prepared_cache.h"
#include "util/atomic_file.h"

namespace mvhr::cli {
namespace {

using ::testing::HasSubstr;

TEST_F(CliTest, BenchPipelineUsesSubsetsOfOneScene) {
  const std::string out = (dir_ / "runtime.json").string();
  const Result r = run({"bench", "pipeline", "--views", "1,2,4", "--size", "128", "--reps", "1", "--warmup", "0",
                        "--threads", "1", "--out", out});
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(read_file(out));
  ASSERT_EQ(j["results"].size(), 3u);
  std::vector<std::string> four;
  for (std::size_t k = 0; k < 3; ++k) {
    const nlohmann::json& e = j["results"][k];
    const int v = e["views"].get<int>();
    EXPECT_EQ(v, 1 << k);
    ASSERT_EQ(e["cameras"].size(), std::size_t(v));
    const std::set<std::string> distinct(e["cameras"].begin(), e["cameras"].end());
    EXPECT_EQ(distinct.size(), std::size_t(v));
    for (const char* s : {"reconstruction", "segmentation", "regression", "refinement"})
      EXPECT_TRUE(e["stages_s"].contains(s)) << s;
    EXPECT_GT(e["total_s"].get<double>(), 0);
    EXPECT_GT(e["peak_rss_mb"].get<double>(), 0);
    if (v == 4) four = e["cameras"].get<std::vector<std::string>>();
  }
  // The 2-view subset is every other camera of the 4-view scene: opposite sides of the ring.
  EXPECT_EQ(j["results"][1]["cameras"], nlohmann::json({four[0], four[2]}));
  EXPECT_NEAR(j["ratio_last_first"].get<double>(),
              j["results"][2]["total_s"].get<double>() / j["results"][0]["total_s"].get<double>(), 1e-9);
  EXPECT_FALSE(j["trained"].get<bool>());
  const Result bad = run({"bench", "pipeline", "--views", "1,x"});
  EXPECT_EQ(bad.status, 2);
  EXPECT_THAT(bad.err, HasSubstr("--views: 'x' is not a count in 1..32"));
}

TEST_F(CliTest, BenchRegisterScoresTheCamerasBeforeAndAfter) {
  const std::string cfg = write("synth.yaml",
                                "synth:\n  scenes: 4\n  width: 128\n  height: 128\n  max_persons: 2\n"
                                "  geo_channels: 4\n  pose_channels: 0\n  app_channels: 0\n  split: [0.5, 0, 0.5]\n");
  const std::string data = (dir_ / "data").string(), out = (dir_ / "register.json").string();
  Result r = run({"synth", "--config", cfg, "--out", data});
  ASSERT_EQ(r.status, 0) << r.err;
  r = run({"bench", "register", "--dataset", data, "--split", "test", "--out", out, "iterations=5"});
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(read_file(out));
  ASSERT_EQ(j["scenes"].size(), 2u);
  double before = 0;
  for (const nlohmann::json& s : j["scenes"]) {
    before += s["before"]["AE"].get<double>() / 2;
    EXPECT_GT(s["iterations"].get<int>(), 0);
    EXPECT_EQ(s["residuals"].size(), 3u);  // one count per blur level
  }
  EXPECT_NEAR(j["mean_before"]["AE"].get<double>(), before, 1e-9);
  EXPECT_NEAR(j["AE_change"].get<double>(),
              j["mean_after"]["AE"].get<double>() / j["mean_before"]["AE"].get<double>() - 1, 1e-9);
  const Result bad = run({"bench", "register", "--dataset", data, "blur_px=[2,-1]"});
  EXPECT_EQ(bad.status, 2);
  EXPECT_THAT(bad.err, HasSubstr("blur_px"));
}

TEST_F(CliTest, BenchStreamReadsEveryUseWithinTheReadersCapacity) {
  train::Stage3Scene scene;
  scene.name = "x";
  scene.ft = ad::Tensorf(ad::Shape{5, 3});
  for (ad::Index i = 0; i < scene.ft.numel(); ++i) scene.ft[i] = 0.5f + float(i);
  scene.labels3d = {1, 1, 2, 2, 2};
  train::PreparedSummary sm;
  sm.name = "x", sm.views = 2, sm.token_features = 3, sm.persons = 2;
  const train::PreparedCache source((dir_ / "src").string(), "k");
  source.store("x", scene, sm);
  const std::string out = (dir_ / "stream.json").string(), bench = (dir_ / "bench").string();
  const Result r = run({"bench", "stream", "--entry", source.path("x"), "--scenes", "30", "--uses", "70",
                        "--read-ahead", "3", "--batch", "2", "--dir", bench, "--out", out});
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(read_file(out));
  EXPECT_EQ(j["scenes"].get<int>(), 30);
  EXPECT_EQ(j["uses"].get<int>(), 70);
  // Each use of one of 30 scenes through a window of 6 is a read, but for a scene met again within the window.
  EXPECT_LE(j["reads"].get<int>(), 70 + 3);
  EXPECT_GE(j["reads"].get<int>(), 70 - 6 * 3);
  EXPECT_LE(j["peak_resident_scenes"].get<int>(), 3 + 2 + 1);
  EXPECT_DOUBLE_EQ(j["checksum"].get<double>(), 70 * 0.5);
  int entries = 0;
  for (const auto& e : std::filesystem::directory_iterator(bench + "/bench"))
    entries += e.path().extension() == ".scene";
  EXPECT_EQ(entries, 30);
  const Result bad = run({"bench", "stream", "--entry", (dir_ / "nothing.scene").string()});
  EXPECT_EQ(bad.status, 2);
  EXPECT_THAT(bad.err, HasSubstr("expected a prepared entry file"));
}

}  // namespace
}  // namespace mvhr::cli
