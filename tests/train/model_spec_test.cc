// The model spec: its round trip through a checkpoint, the frozen keys of later stages, the parts a checkpoint
// must hold, and the conversion of checkpoints written before specs.
#include "train/model_spec.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <string>

namespace mvhr::train {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

std::string tmp(const std::string& name) {
  return (fs::temp_directory_path() / ("mvhr_model_spec_test_" + std::to_string(::getpid()) + "_" + name)).string();
}

ModelSpec a_spec(int stages) {
  ModelSpec s;
  s.stages = stages;
  s.fusion.sigma = 0.04;
  s.head.hidden = {16, 8};
  s.head.sh_degree = 2;
  s.sampling.tau_h = 0.3;
  s.enhance = false;
  s.embed.dim = 12;
  s.pooling.token_dim = 24;
  s.pooling.moments = true;
  s.smpl_head.hidden = {32};
  return s;
}

// The message of the ConfigError that `fn` throws ("" when it throws none).
template <class F>
std::string config_error(F fn) {
  try {
    fn();
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

TEST(ModelSpec, RoundTripsThroughACheckpoint) {
  for (int stages : {1, 2, 3}) {
    ad::Checkpoint c;
    c.meta["model_spec"] = model_spec_json(a_spec(stages));
    const std::string path = tmp("rt.ckpt");
    c.save(path);
    const ModelSpec back = read_model_spec(path);
    fs::remove(path);
    EXPECT_EQ(back.stages, stages);
    EXPECT_EQ(to_yaml(back), to_yaml(a_spec(stages)));
    // Only the parts it has are stored: a later part keeps its defaults.
    if (stages < 3) {
      EXPECT_EQ(back.pooling.token_dim, ModelSpec{}.pooling.token_dim);
    }
    if (stages >= 2) {
      EXPECT_FALSE(back.enhance);
    }
    EXPECT_EQ(back.head.hidden, (std::vector<int>{16, 8}));
  }
}

TEST(ModelSpec, ACheckpointWithoutOrWithABadSpecIsAnErrorNamingTheFile) {
  ad::Checkpoint old;
  old.meta["config_hash"] = "0123456789abcdef";
  try {
    read_model_spec(old, "runs/x/checkpoint.ckpt");
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("runs/x/checkpoint.ckpt: no \"model_spec\""));
    EXPECT_THAT(e.what(), HasSubstr("mvhr ckpt upgrade runs/x/checkpoint.ckpt --config"));
  }
  ad::Checkpoint bad;
  bad.meta["model_spec"] = {{"stages", 4}, {"yaml", ""}};
  EXPECT_THROW(
      {
        try {
          read_model_spec(bad, "b.ckpt");
        } catch (const std::runtime_error& e) {
          EXPECT_THAT(e.what(), HasSubstr("b.ckpt: model_spec.stages = 4"));
          throw;
        }
      },
      std::runtime_error);
  bad.meta["model_spec"] = {{"stages", 1}, {"yaml", 3}};
  EXPECT_THROW(read_model_spec(bad, "b.ckpt"), std::runtime_error);
  bad.meta["model_spec"] = {{"stages", 1}, {"yaml", "fusion:\n  sigmaa: 1\n"}};
  EXPECT_THAT(config_error([&] { read_model_spec(bad, "b.ckpt"); }), HasSubstr("fusion.sigmaa"));
  // A key of a part the spec does not hold is unknown to it.
  bad.meta["model_spec"] = {{"stages", 1}, {"yaml", "pooling:\n  gamma: 2\n"}};
  EXPECT_THAT(config_error([&] { read_model_spec(bad, "b.ckpt"); }), HasSubstr("pooling"));
}

TEST(ModelSpec, LaterStagesCannotSetFrozenKeys) {
  const std::string ck = tmp("frozen.ckpt");
  ad::Checkpoint c;
  c.meta["model_spec"] = model_spec_json(a_spec(2));
  c.save(ck);
  // Stage 2 setting a stage-1 key: named with its line, the checkpoint and the value there.
  std::string e = config_error([&] {
    check_frozen_keys(parse_config_string("stage: 2\ninit_from: " + ck + "\nhead:\n  sh_degree: 1\n", "s2.yaml"), 2);
  });
  EXPECT_THAT(e, HasSubstr("s2.yaml:4: head.sh_degree is part of the model spec of stage 1"));
  EXPECT_THAT(e, HasSubstr(ck + " (there: head.sh_degree = 2)"));
  // Stage 3 setting stage-2 keys, a bare key and a whole section.
  e = config_error(
      [&] { check_frozen_keys(parse_config_string("init_from: " + ck + "\nenhance: true\n", "s3.yaml"), 3); });
  EXPECT_THAT(e, HasSubstr("s3.yaml:2: enhance is part of the model spec of stage 2"));
  EXPECT_THAT(e, HasSubstr("(there: enhance = false)"));
  e = config_error([&] { check_frozen_keys(parse_config_string("fusion: {}\n", "s3.yaml"), 3); });
  EXPECT_THAT(e, HasSubstr("fusion is part of the model spec of stage 1"));
  // Without a readable checkpoint the message says so.
  e = config_error([&] {
    check_frozen_keys(parse_config_string("init_from: /nonexistent.ckpt\nsampling:\n  tau_h: 0.2\n", "s3.yaml"), 3);
  });
  EXPECT_THAT(e, HasSubstr("sampling.tau_h is part of the model spec of stage 2"));
  EXPECT_THAT(e, HasSubstr("cannot be read now"));
  // A stage's own part and later parts are not frozen (later ones are unknown keys for bind).
  EXPECT_EQ(config_error([&] { check_frozen_keys(parse_config_string("sampling: {}\npooling: {}\n", "s2"), 2); }), "");
  EXPECT_EQ(config_error([&] { check_frozen_keys(parse_config_string("fusion: {}\n", "s1"), 1); }), "");
  fs::remove(ck);
}

TEST(ModelSpec, AStageTakesTheEarlierPartsFromItsInitFrom) {
  const std::string ck = tmp("parts.ckpt");
  ad::Checkpoint c;
  c.meta["model_spec"] = model_spec_json(a_spec(2));
  c.save(ck);
  ModelSpec own;  // defaults everywhere, its own part 3 changed
  own.pooling.gamma = 2;
  const ModelSpec s = stage_model_spec(own, 3, ck);
  EXPECT_EQ(s.stages, 3);
  EXPECT_EQ(s.fusion.sigma, 0.04);
  EXPECT_EQ(s.head.sh_degree, 2);
  EXPECT_FALSE(s.enhance);
  EXPECT_EQ(s.embed.dim, 12);
  EXPECT_EQ(s.pooling.gamma, 2);                                  // its own part
  EXPECT_EQ(s.pooling.token_dim, ModelSpec{}.pooling.token_dim);  // not the checkpoint's (it has no part 3)
  // A stage-1 checkpoint is not where stage 3 starts.
  c.meta["model_spec"] = model_spec_json(a_spec(1));
  c.save(ck);
  try {
    stage_model_spec(own, 3, ck);
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(ck + ": its model spec holds 1 stage part(s); stage 3 starts from a stage-2"));
  }
  EXPECT_EQ(stage_model_spec(own, 2, ck).head.sh_degree, 2);
  fs::remove(ck);
}

TEST(ModelSpec, ACheckpointMustHoldEveryPartItsSpecSays) {
  ModelSpec s = a_spec(2);
  s.enhance = true;
  // The fuse_mlp case: a spec with enhance: true over a checkpoint without fuse_mlp parameters.
  try {
    check_checkpoint_parts(s, 2, {"fuse_mlp.layers.0.weight", "pool_mlp.layers.0.weight"}, "s2.ckpt");
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("s2.ckpt: the checkpoint lacks 'fuse_mlp.layers.0.weight'"));
    EXPECT_THAT(e.what(), HasSubstr("enhance: true"));
  }
  // Parameters of later parts may be new; without enhance fuse_mlp is no part of the model.
  EXPECT_NO_THROW(check_checkpoint_parts(s, 2, {"pool_mlp.layers.0.weight"}, "s2.ckpt"));
  s.enhance = false;
  EXPECT_NO_THROW(check_checkpoint_parts(s, 2, {"fuse_mlp.layers.0.weight"}, "s2.ckpt"));
  EXPECT_THROW(check_checkpoint_parts(s, 1, {"gaussian_head.layers.1.bias"}, "s1.ckpt"), std::runtime_error);
}

TEST(ModelSpec, DifferencesOfAPartNameKeyAndBothValues) {
  ModelSpec a = a_spec(3), b = a_spec(3);
  EXPECT_TRUE(model_part_differences(a, b, 3).empty());
  b.pooling.token_dim = 8;
  b.fusion.sigma = 1;  // another part: not compared
  EXPECT_THAT(model_part_differences(a, b, 3), ::testing::ElementsAre("pooling.token_dim (config 24, checkpoint 8)"));
}

TEST(ModelSpec, OlderConfigsGiveTheSpecOfTheirCheckpoints) {
  // The older layout: a stage's config repeated the earlier stages' model sections, registration under fusion.
  const ConfigTree old = parse_config_string(
      "stage: 2\nname: s2\ninit_from: x\nfusion:\n  sigma: 0.04\n  registration:\n    enabled: true\nhead:\n"
      "  sh_degree: 2\nsampling:\n  tau_h: 0.3\nenhance: false\nloss:\n  lambda_iv: 2\n",
      "old.yaml");
  const ModelSpec s = legacy_model_spec(old);
  EXPECT_EQ(s.stages, 2);
  EXPECT_EQ(s.fusion.sigma, 0.04);
  EXPECT_EQ(s.head.sh_degree, 2);
  EXPECT_EQ(s.sampling.tau_h, 0.3);
  EXPECT_FALSE(s.enhance);
  EXPECT_THAT(config_error([] { legacy_model_spec(parse_config_string("stage: 1\nhead:\n  hiden: [2]\n", "o.yaml")); }),
              HasSubstr("head.hiden"));
  // Stage 3's older booleans become its choices.
  const ModelSpec s3 = legacy_model_spec(parse_config_string(
      "stage: 3\nsmpl_head:\n  root_from_maps: true\n  upright_roots: true\n  centre_from_maps: true\n", "o3.yaml"));
  EXPECT_EQ(s3.smpl_head.root, smpl::RootSource::kMapsUpright);
  EXPECT_EQ(s3.smpl_head.pelvis, smpl::PelvisSource::kMaps);
  EXPECT_EQ(
      legacy_model_spec(parse_config_string("stage: 3\nsmpl_head:\n  root_from_maps: true\n", "o")).smpl_head.root,
      smpl::RootSource::kMaps);
}

}  // namespace
}  // namespace mvhr::train
