// The stage registry and the chaining of a pipeline config (train/pipeline.h): what `mvhr train` and `mvhr sweep`
// share. (Running the stages end to end is in tests/apps/train_cli_test.cc.)
#include "train/pipeline.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <functional>

namespace mvhr::train {
namespace {

using ::testing::HasSubstr;

std::string config_error(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "no error";
}

TEST(Pipeline, TheRegistryHasEachStageOnceInOrder) {
  ASSERT_EQ(stages().size(), 3u);
  for (int k = 1; k <= 3; ++k) {
    EXPECT_EQ(stages()[std::size_t(k - 1)].stage, k);
    EXPECT_EQ(stage_info(k).name, "stage" + std::to_string(k));
    EXPECT_EQ(stage_info(k).done_marker, "run.json");
  }
  EXPECT_THAT(config_error([] { stage_info(4); }), HasSubstr("stage 4"));
  EXPECT_EQ(stage_of(parse_config_string("name: x\n", "s.yaml")), 1);
  EXPECT_EQ(stage_of(parse_config_string("stage: 3\n", "s.yaml")), 3);
  EXPECT_THAT(config_error([] { stage_of(parse_config_string("name: x\nstage: 5\n", "s.yaml")); }),
              HasSubstr("s.yaml:2: stage must be 1, 2 or 3"));
}

TEST(Pipeline, StagesChainEachFromThePreviousCheckpoint) {
  const ConfigTree p = parse_config_string(
      "stages: [1, 2, 3]\n"
      "stage1: {name: a, train: {out_dir: /tmp/runs_a}}\n"
      "stage2: {name: b}\n"
      "stage3: {name: c, init_from: elsewhere.ckpt}\n",
      "pipe.yaml");
  const std::vector<ChainedStage> c = chain_pipeline(p, std::vector<std::string>{"stage2.train.steps=7"});
  ASSERT_EQ(c.size(), 3u);
  EXPECT_EQ(c[0].resolved.run_dir, "/tmp/runs_a/a");
  EXPECT_EQ(c[1].tree.root["init_from"].Scalar(), "/tmp/runs_a/a/checkpoint.ckpt");
  EXPECT_EQ(c[1].tree.root["stage"].Scalar(), "2");
  EXPECT_THAT(c[1].resolved.yaml, HasSubstr("steps: 7"));
  EXPECT_EQ(c[2].tree.root["init_from"].Scalar(), "elsewhere.ckpt") << "a config's own init_from is kept";
  // The sweep replaces it: its cache decides where each stage is.
  ConfigTree t = parse_config_string("init_from: mine.ckpt\n", "s2.yaml");
  chain_stage(t, 2, "cache/s1/checkpoint.ckpt", /*replace_init_from=*/true);
  EXPECT_EQ(t.root["init_from"].Scalar(), "cache/s1/checkpoint.ckpt");
  // Errors name the file and the key.
  EXPECT_THAT(
      config_error([] { chain_pipeline(parse_config_string("stages: [2, 1]\nstage1: {}\nstage2: {}\n", "p"), {}); }),
      HasSubstr("stages must be increasing"));
  EXPECT_THAT(
      config_error([] { chain_pipeline(parse_config_string("stages: [1]\nstage1: {}\nstagee: {}\n", "p"), {}); }),
      HasSubstr("unknown key 'stagee'"));
  EXPECT_THAT(config_error([] { chain_pipeline(parse_config_string("stages: [1, 2]\nstage1: {}\n", "p"), {}); }),
              HasSubstr("stage2: expected a section"));
  EXPECT_THAT(config_error([] {
                chain_pipeline(parse_config_string("stages: [1]\nstage1: {}\n", "p"), std::vector<std::string>{"x=1"});
              }),
              HasSubstr("overrides start with stageK."));
  EXPECT_THAT(config_error([] { chain_pipeline(parse_config_string("stages: [1]\nstage1: {stage: 2}\n", "p"), {}); }),
              HasSubstr("stage: 2 under stage1"));
}

}  // namespace
}  // namespace mvhr::train
