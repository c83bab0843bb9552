#include "train/options.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace mvhr {
namespace {

using ::testing::HasSubstr;

TEST(TrainOptions, DefaultsAreValid) {
  TrainOptions o;
  EXPECT_EQ(o.validate(), "");
  TrainOptions bound;
  bind(parse_config_string("", "empty.yaml"), bound);
  EXPECT_EQ(bound, o);
  EXPECT_EQ(o.lr, 1e-3);
  EXPECT_EQ(o.steps, 1000);
  EXPECT_EQ(o.out_dir, "runs/default");
}

TEST(TrainOptions, ScheduleNames) {
  for (Schedule s : {Schedule::kConstant, Schedule::kStep, Schedule::kCosine}) {
    Schedule back = Schedule::kConstant;
    ASSERT_TRUE(from_string(to_string(s), back));
    EXPECT_EQ(back, s);
  }
  Schedule s = Schedule::kStep;
  EXPECT_FALSE(from_string("linear", s));
  EXPECT_EQ(s, Schedule::kStep);
}

TEST(TrainOptions, BindsAndValidates) {
  ConfigTree tree = parse_config_string("lr: 0.01\nschedule: step\nadam:\n  beta2: 0.99\n", "t.yaml");
  const std::vector<std::string> overrides = {"steps=200", "warmup_steps=20", "out_dir=runs/x"};
  apply_overrides(tree, overrides);
  TrainOptions o;
  bind(tree, o);
  EXPECT_EQ(o.lr, 0.01);
  EXPECT_EQ(o.schedule, Schedule::kStep);
  EXPECT_EQ(o.adam.beta2, 0.99);
  EXPECT_EQ(o.steps, 200);
  EXPECT_EQ(o.warmup_steps, 20);
  EXPECT_EQ(o.out_dir, "runs/x");

  TrainOptions bad;
  try {
    bind(parse_config_string("steps: 10\nwarmup_steps: 11\n", "t.yaml"), bad);
    FAIL() << "expected a ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_STREQ(e.what(),
                 "t.yaml: Invalid configuration. warmup_steps = 11. Violated constraint: warmup_steps <= steps (10)");
  }
  try {
    bind(parse_config_string("out_dir: ''\n", "t.yaml"), bad);
    FAIL() << "expected a ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), HasSubstr("Violated constraint: out_dir is not empty"));
  }
}

TEST(TrainOptions, RoundTrip) {
  TrainOptions o;
  o.lr = 2.5e-4;
  o.seed = 1234567890123;
  o.schedule = Schedule::kConstant;
  o.adam.weight_decay = 0.01;
  TrainOptions back;
  bind(parse_config_string(to_yaml(o, true), "dump.yaml"), back);
  EXPECT_EQ(back, o);
  EXPECT_EQ(config_hash(back), config_hash(o));
}

}  // namespace
}  // namespace mvhr
