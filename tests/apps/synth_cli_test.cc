// mvhr synth end to end: a small dataset from a config with overrides, validated by mvhr check; a rerun skips the
// finished scenes; bad keys and a config mismatch exit 2 naming the key or the file.
#include <nlohmann/json.hpp>

#include "tests/apps/cli_fixture.h"
#include "util/atomic_file.h"

namespace mvhr::cli {
namespace {

using ::testing::HasSubstr;

TEST_F(CliTest, SynthWritesAValidDatasetAndResumes) {
  const std::string cfg = write("synth.yaml",
                                "synth:\n  scenes: 3\n  width: 64\n  height: 64\n  max_persons: 2\n"
                                "  geo_channels: 4\n  pose_channels: 2\n  app_channels: 2\n");
  const std::string out = (dir_ / "data").string();
  Result r = run({"synth", "--config", cfg, "--out", out, "synth.seed=5"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("3 scenes generated"));
  for (const char* f :
       {"splits.json", "synth.json", "test_body.npz", "scene_0000/scene.json", "scene_0002/views/cam03/backbone.exr",
        "scene_0001/gt/frame.json", "scene_0001/gt/occlusion.json"})
    EXPECT_TRUE(fs::exists(dir_ / "data" / f)) << f;
  const nlohmann::json meta = nlohmann::json::parse(read_file(out + "/synth.json"));
  EXPECT_THAT(meta["config"].get<std::string>(), HasSubstr("seed: 5"));
  r = run({"check", out, "--no-previews"});
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("3 of 3 bundles valid"));
  r = run({"synth", "--config", cfg, "--out", out, "synth.seed=5"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("0 scenes generated, 3 already there"));
  r = run({"synth", "--config", cfg, "--out", out, "synth.seed=6"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("synth.json"));
}

// A synth.json from before a key was added (its config lacks pose_maps and noise.pose_rad, so its hash differs)
// describes the same dataset when the missing keys are at their defaults: the rerun adopts the folder and
// rewrites synth.json. The same old file with another setting is still refused.
TEST_F(CliTest, SynthAdoptsAFolderWrittenBeforeKeysWereAdded) {
  const std::string out = (dir_ / "data").string();
  Result r = run({"synth", "--out", out, "synth.scenes=2", "synth.width=64", "synth.height=64"});
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json now = nlohmann::json::parse(read_file(out + "/synth.json"));
  auto older = [&](const std::string& seed_line) {
    std::string config = now["config"].get<std::string>();
    for (const std::string line : {"  pose_maps: heatmaps\n", "    pose_rad: 0.15\n", "  seed: 0\n"}) {
      const std::size_t at = config.find(line);
      EXPECT_NE(at, std::string::npos) << line;
      if (at != std::string::npos) config.erase(at, line.size());
    }
    config.insert(config.find("  min_persons:"), seed_line);
    nlohmann::json meta = now;
    meta["config"] = config;
    meta["config_hash"] = "0123456789abcdef";
    write_file_atomic(out + "/synth.json", meta.dump(2) + "\n");
  };
  older("  seed: 0\n");
  r = run({"synth", "--out", out, "synth.scenes=2", "synth.width=64", "synth.height=64"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("0 scenes generated, 2 already there"));
  EXPECT_EQ(nlohmann::json::parse(read_file(out + "/synth.json")), now);
  older("  seed: 3\n");
  r = run({"synth", "--out", out, "synth.scenes=2", "synth.width=64", "synth.height=64"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("different config (hash 0123456789abcdef"));
}

TEST_F(CliTest, SynthBadConfigNamesTheKey) {
  Result r = run({"synth", "--out", (dir_ / "d").string(), "synth.scenes=0"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("synth.scenes"));
  r = run({"synth", "--out", (dir_ / "d").string(), "synth.min_views=5", "synth.max_views=3"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("min_views <= max_views"));
  r = run({"synth", "--out", (dir_ / "d").string(), "synth.noise.preset=medium"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("default, hard, custom"));
  r = run({"synth"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("--out"));
}

// With no occluders the masks rendered from the ground-truth bodies are the generator's masks, bit for bit.
TEST_F(CliTest, MasksFromGroundTruthBodiesReproduceTheGeneratorsMasks) {
  const std::string out = (dir_ / "data").string();
  Result r = run({"synth", "--out", out, "synth.scenes=2", "synth.width=64", "synth.height=64", "synth.min_occluders=0",
                  "synth.max_occluders=0", "synth.min_persons=3", "synth.max_persons=3"});
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string view = out + "/scene_0001/views/cam02/instances.png";
  const std::string original = read_file(view);
  fs::remove(view);
  r = run({"masks", out, "--model", out + "/test_body.npz"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("1 masks written, 7 existing kept"));
  EXPECT_EQ(read_file(view), original);
  r = run({"masks", out, "--model", out + "/test_body.npz", "--overwrite"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("8 masks written"));
  EXPECT_EQ(read_file(view), original);
  r = run({"masks", out});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("--model"));
}

}  // namespace
}  // namespace mvhr::cli
