// run.json: the typed record of a run — round trips, a sweep run's record, and errors naming the file and field.
#include "train/run_record.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "train/sweep.h"
#include "util/atomic_file.h"

namespace mvhr::train {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

std::string tmp(const std::string& what) {
  const std::string d =
      (fs::temp_directory_path() / ("mvhr_run_record_test_" + what + "_" + std::to_string(::getpid()))).string();
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

TEST(RunRecord, KindNames) {
  for (RunKind k : {RunKind::kStage1, RunKind::kStage2, RunKind::kStage3, RunKind::kSweepRun}) {
    RunKind back = RunKind::kStage1;
    ASSERT_TRUE(from_string(to_string(k), back)) << to_string(k);
    EXPECT_EQ(back, k);
  }
  EXPECT_EQ(to_string(RunKind::kSweepRun), "sweep_run");
  RunKind k = RunKind::kStage2;
  EXPECT_FALSE(from_string("stage4", k));
  EXPECT_FALSE(from_string("Stage1", k));
  EXPECT_EQ(k, RunKind::kStage2) << "left as it was";
}

TEST(RunRecord, RoundTrip) {
  const std::string dir = tmp("round");
  const RunRecord stage{RunKind::kStage2,
                        2,
                        "demo_s2",
                        {{result::kAssociation, "association.json"}, {result::kPredictions, "predictions"}},
                        {}};
  write_run_record(dir, stage);
  EXPECT_EQ(read_run_record(dir), stage);
  const nlohmann::json j = nlohmann::json::parse(read_file(dir + "/run.json"));
  EXPECT_EQ(j["kind"], "stage2");
  EXPECT_EQ(j["stage"], 2);
  EXPECT_EQ(j["results"]["association"], "association.json");
  EXPECT_FALSE(j.contains("stages"));

  const RunRecord sweep{
      RunKind::kSweepRun,
      3,
      "full_seed0",
      {{result::kSweepRun, "sweep_run.json"}, {result::kMetrics, "metrics.json"}},
      {{1, "cache/stages/s1_a", "cache/stages/s1_a/log.jsonl"}, {3, "/abs/s3_b", "/abs/s3_b/log.jsonl"}}};
  write_run_record(dir, sweep);  // replaces the first
  EXPECT_EQ(read_run_record(dir), sweep);
  fs::remove_all(dir);
}

TEST(RunRecord, WriterRefusesWhatTheReaderWould) {
  const std::string dir = tmp("refuse");
  EXPECT_THROW(write_run_record(dir, {RunKind::kStage1, 3, "x", {}, {}}), std::invalid_argument);  // stage ≠ kind
  EXPECT_THROW(write_run_record(dir, {RunKind::kStage1, 1, "", {}, {}}), std::invalid_argument);   // no name
  EXPECT_THROW(write_run_record(dir, {RunKind::kStage1, 1, "x", {{"metrics", "/abs/metrics.json"}}, {}}),
               std::invalid_argument);                                                               // not relative
  EXPECT_THROW(write_run_record(dir, {RunKind::kSweepRun, 3, "x", {}, {}}), std::invalid_argument);  // no stages
  EXPECT_FALSE(fs::exists(dir + "/run.json"));
  fs::remove_all(dir);
}

// Each bad run.json is an error naming the file, the field and what was expected.
TEST(RunRecord, BadFilesNameFileAndField) {
  const std::string dir = tmp("bad");
  const std::string file = dir + "/run.json";
  const std::string good = R"("version": 1, "stage": 1, "name": "n", "results": {"log": "log.jsonl"})";
  const std::vector<std::pair<std::string, std::vector<std::string>>> cases = {
      {"{" + good + "}", {"field 'kind'", "missing", "stage1, stage2, stage3, sweep_run"}},
      {R"({"kind": "stage4", )" + good + "}", {"field 'kind'", "\"stage4\""}},
      {R"({"kind": 1, )" + good + "}", {"field 'kind'", "got 1"}},
      {R"({"kind": "stage1", "version": 1, "stage": "1", "name": "n", "results": {}})",
       {"field 'stage'", "an integer 1, 2 or 3", "got \"1\""}},
      {R"({"kind": "stage2", )" + good + "}", {"field 'stage'", "expected 2"}},
      {R"({"kind": "stage1", "version": 1, "stage": 1, "name": "n", "results": {"metrics": 3}})",
       {"field 'results.metrics'", "relative to the run folder", "got 3"}},
      {R"({"kind": "stage1", "version": 1, "stage": 1, "name": "n", "results": []})", {"field 'results'"}},
      {R"({"kind": "stage1", "version": 2, "stage": 1, "name": "n", "results": {}})", {"field 'version'", "got 2"}},
      {R"({"kind": "sweep_run", )" + good + "}", {"field 'stages'", "missing"}},
      {R"({"kind": "sweep_run", "stages": [{"stage": 1, "dir": "d"}], )" + good + "}",
       {"field 'stages[0].log'", "missing"}},
      {R"({"kind": "stage1", "stages": [], )" + good + "}", {"field 'stages'", "only a sweep_run"}},
      {"[1, 2]", {"(top level)", "an object"}},
      {"{not json", {"not valid JSON"}},
  };
  for (const auto& [text, wanted] : cases) {
    write_file_atomic(file, text);
    try {
      read_run_record(dir);
      ADD_FAILURE() << "expected an error for " << text;
    } catch (const std::runtime_error& e) {
      EXPECT_THAT(e.what(), HasSubstr(file + ": ")) << text;
      for (const std::string& w : wanted) EXPECT_THAT(e.what(), HasSubstr(w)) << text;
    }
  }
  fs::remove(file);
  try {
    read_run_record(dir);
    ADD_FAILURE() << "expected an error for a missing run.json";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(file));
  }
  fs::remove_all(dir);
}

TEST(RunRecord, SweepRunNamesItsStagesAndGatheredFiles) {
  const std::string dir = tmp("sweep");
  SweepRun run;
  run.name = "no_scl_seed1";
  run.dir = dir + "/no_scl_seed1";
  run.stages = {1, 2, 3};
  run.stage_dirs = {"c/s1_a", "c/s2_b", "c/s3_c"};
  write_sweep_run_record(run);
  const RunRecord r = read_run_record(run.dir);
  EXPECT_EQ(r.kind, RunKind::kSweepRun);
  EXPECT_EQ(r.stage, 3);
  EXPECT_EQ(r.name, "no_scl_seed1");
  const std::map<std::string, std::string> want = {{"sweep_run", "sweep_run.json"},
                                                   {"human_confidence", "human_confidence.json"},
                                                   {"association", "association.json"},
                                                   {"metrics", "metrics.json"},
                                                   {"predictions", "predictions"}};
  EXPECT_EQ(r.results, want);
  ASSERT_EQ(r.stages.size(), 3u);
  EXPECT_EQ(r.stages[1], (RunStage{2, "c/s2_b", "c/s2_b/log.jsonl"}));
  // Stage 3 evaluated inside itself (ablation: no_unified): metrics copied, no predictions; stages 1–2 only: neither.
  run.stage3_metrics = true;
  write_sweep_run_record(run);
  EXPECT_EQ(read_run_record(run.dir).results.count("predictions"), 0u);
  EXPECT_EQ(read_run_record(run.dir).results.count("metrics"), 1u);
  run.stages = {1, 2};
  run.stage_dirs = {"c/s1_a", "c/s2_b"};
  write_sweep_run_record(run);
  EXPECT_THAT(read_run_record(run.dir).results.count("metrics"), 0u);
  EXPECT_EQ(read_run_record(run.dir).stage, 2);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mvhr::train
