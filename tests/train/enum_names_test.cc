// Every config enum has one name table (util/enum_names.h) naming each of its values once; the tables drive
// to_string, from_string and the config binder's messages.
#include "util/enum_names.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "scene/synth.h"
#include "smpl/regression.h"
#include "train/config.h"
#include "train/options.h"
#include "train/run_record.h"
#include "train/stage1.h"
#include "train/stage3.h"

namespace mvhr::enum_test {

// A table that forgets a value, and one that names a value twice: what the completeness check must catch.
enum class Partial { kA, kB, kC, kCount };
constexpr std::array<EnumName<Partial>, 2> enum_table(Partial) { return {{{Partial::kA, "a"}, {Partial::kB, "b"}}}; }
enum class Twice { kA, kB, kCount };
constexpr std::array<EnumName<Twice>, 2> enum_table(Twice) { return {{{Twice::kA, "a"}, {Twice::kA, "b"}}}; }

struct WithPartial {
  Partial p = Partial::kA;
  template <class V>
  void visit(V& v) {
    v("p", p, "a partial enum");
  }
};

}  // namespace mvhr::enum_test

namespace mvhr {
namespace {

using ::testing::HasSubstr;

template <class E>
void expect_round_trip() {
  for (int i = 0; i < static_cast<int>(E::kCount); ++i) {
    const E e = static_cast<E>(i);
    E back{};
    ASSERT_TRUE(from_string(to_string(e), back)) << to_string(e);
    EXPECT_EQ(back, e);
  }
  E out{};
  EXPECT_FALSE(from_string("no such name", out));
  EXPECT_EQ(to_string(E::kCount), "?");
}

TEST(EnumNames, EveryConfigEnumNamesEachValueOnce) {
  static_assert(enum_table_is_complete<Schedule>());
  static_assert(enum_table_is_complete<train::MaskMode>());
  static_assert(enum_table_is_complete<scene::NoisePreset>());
  static_assert(enum_table_is_complete<smpl::RootSource>());
  static_assert(enum_table_is_complete<smpl::PelvisSource>());
  static_assert(enum_table_is_complete<train::Stage3Ablation>());
  static_assert(enum_table_is_complete<train::TargetsFrame>());
  static_assert(enum_table_is_complete<train::BaselineKeypoints>());
  static_assert(enum_table_is_complete<train::RunKind>());
  expect_round_trip<Schedule>();
  expect_round_trip<train::MaskMode>();
  expect_round_trip<scene::NoisePreset>();
  expect_round_trip<smpl::RootSource>();
  expect_round_trip<smpl::PelvisSource>();
  expect_round_trip<train::Stage3Ablation>();
  expect_round_trip<train::TargetsFrame>();
  expect_round_trip<train::BaselineKeypoints>();
  expect_round_trip<train::RunKind>();
  EXPECT_EQ(to_string(smpl::RootSource::kMapsUpright), "maps_upright");
  EXPECT_EQ(to_string(Schedule::kCosine), "cosine");
}

TEST(EnumNames, TheCompletenessCheckCatchesAMissingOrRepeatedValue) {
  EXPECT_FALSE(enum_table_is_complete<enum_test::Partial>());
  EXPECT_FALSE(enum_table_is_complete<enum_test::Twice>());
  EXPECT_EQ(to_string(enum_test::Partial::kC), "?");
}

TEST(EnumNames, ConfigMessagesListTheNames) {
  train::Stage3Options o;
  try {
    bind(parse_config_string("init_from: x\nsmpl_head:\n  root: upright\n", "s3.yaml"), o);
    FAIL() << "expected a ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), HasSubstr("smpl_head.root"));
    EXPECT_THAT(e.what(), HasSubstr("regressed, maps, maps_upright"));
  }
  bind(parse_config_string("init_from: x\nablation: no_scl\nsmpl_head:\n  pelvis: maps\n", "s3.yaml"), o);
  EXPECT_EQ(o.ablation, train::Stage3Ablation::kNoScl);
  EXPECT_EQ(o.model.smpl_head.pelvis, smpl::PelvisSource::kMaps);
  EXPECT_THAT(to_yaml(o), HasSubstr("ablation: no_scl"));
  enum_test::WithPartial w;
  EXPECT_THROW(bind(parse_config_string("p: c\n", "w.yaml"), w), ConfigError);  // a value without a name
}

TEST(EnumNames, Stage3CrossFieldRulesAreCheckedWhenTheConfigIsRead) {
  train::Stage3Options o;
  try {
    bind(parse_config_string("init_from: x\nexperimental:\n  camera_corrections: true\nloss:\n  lambda_rgb: 0\n",
                             "s3.yaml"),
         o);
    FAIL() << "expected a ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), HasSubstr("experimental.camera_corrections = true"));
    EXPECT_THAT(e.what(), HasSubstr("loss.lambda_rgb > 0"));
  }
}

}  // namespace
}  // namespace mvhr
