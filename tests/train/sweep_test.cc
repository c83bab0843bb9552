// Sweep planning: which variants share which datasets and stages, seeds, evaluation-only datasets, markers,
// resume checks, emitted job files and error messages. (The end-to-end run is in tests/apps/sweep_cli_test.cc.)
#include "train/sweep.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <map>
#include <set>
#include <string>

#include "train/config.h"
#include "train/run_record.h"
#include "train/stage3.h"
#include "util/atomic_file.h"

namespace mvhr::train {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

class SweepPlanTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("mvhr_sweep_test_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    write("synth.yaml", "synth:\n  scenes: 4\n  width: 64\n  height: 64\n");
    write("s3.yaml", "stage: 3\ntrain:\n  steps: 3\n");
    base_ = write("base.yaml", "synth: " + path("synth.yaml") +
                                   "\nstages: [1, 2, 3]\nstage1:\n  train:\n    steps: 2\nstage2:\n  train:\n"
                                   "    steps: 2\nstage3: " +
                                   path("s3.yaml") + "\n");
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  std::string write(const std::string& name, const std::string& text) {
    write_file_atomic(path(name), std::string_view(text));
    return path(name);
  }
  SweepPlan plan(const std::string& variants, const std::string& extra = "") {
    const std::string f =
        write("sweep.yaml", "base: " + base_ + "\nout: " + path("out") + "\n" + extra + "variants:\n" + variants);
    return plan_sweep(load_sweep(f));
  }
  static std::map<std::string, std::string> stage_of(const SweepPlan& p, int k) {
    std::map<std::string, std::string> m;  // run → its stage-k dir
    for (const SweepRun& r : p.runs)
      for (std::size_t i = 0; i < r.stages.size(); ++i)
        if (r.stages[i] == k) m[r.name] = r.stage_dirs[i];
    return m;
  }
  fs::path dir_;
  std::string base_;
};

TEST_F(SweepPlanTest, VariantsShareTheStagesTheyAgreeOn) {
  const SweepPlan p = plan(
      "  a: {}\n  b: {stage3.ablation: no_unified}\n  c: {stage2.enhance: false}\n"
      "  d: {synth.scenes: 5}\n  e: {stage1.loss.mask: literal}\n");
  ASSERT_EQ(p.runs.size(), 5u);
  const auto s1 = stage_of(p, 1), s2 = stage_of(p, 2), s3 = stage_of(p, 3);
  EXPECT_EQ(s1.at("a_seed0"), s1.at("b_seed0"));
  EXPECT_EQ(s1.at("a_seed0"), s1.at("c_seed0"));
  EXPECT_NE(s1.at("a_seed0"), s1.at("d_seed0")) << "another dataset, another stage 1";
  EXPECT_NE(s1.at("a_seed0"), s1.at("e_seed0"));
  EXPECT_EQ(s2.at("a_seed0"), s2.at("b_seed0"));
  EXPECT_NE(s2.at("a_seed0"), s2.at("c_seed0"));
  EXPECT_NE(s2.at("a_seed0"), s2.at("e_seed0")) << "a different stage 1 changes every later stage";
  std::set<std::string> threes;
  for (const auto& [run, d] : s3) threes.insert(d);
  EXPECT_EQ(threes.size(), 5u);
  const std::string data_a = p.runs[0].data;
  EXPECT_EQ(p.runs[1].data, data_a);
  EXPECT_NE(p.runs[3].data, data_a);
  // Tasks: 2 datasets, stage 1 ×3 (a/b/c, d, e), stage 2 ×4 (a/b, c, d, e), stage 3 ×5, 5 runs; deps come first.
  std::map<SweepTaskKind, int> kinds;
  std::set<std::string> seen;
  for (const SweepTask& t : p.tasks) {
    ++kinds[t.kind];
    for (const std::string& d : t.deps) EXPECT_TRUE(seen.count(d)) << t.id << " listed before " << d;
    seen.insert(t.id);
  }
  EXPECT_EQ(kinds[SweepTaskKind::kData], 2);
  EXPECT_EQ(kinds[SweepTaskKind::kStage], 3 + 4 + 5);
  EXPECT_EQ(kinds[SweepTaskKind::kRun], 5);
  // The stage-2 config starts from the stage-1 folder of the same runs and reads their dataset.
  const SweepTask& t2 = p.task(p.task("run:b_seed0").deps[0]);  // b's stage 3
  const std::string& cfg3 = t2.config_yaml;
  EXPECT_THAT(cfg3, HasSubstr(s2.at("b_seed0") + "/checkpoint.ckpt"));
  EXPECT_THAT(cfg3, HasSubstr("ablation: no_unified"));
  // Without the unified space there is no feed-forward inference: b's run takes stage 3's own evaluation.
  EXPECT_TRUE(p.task("run:b_seed0").commands.empty());
  EXPECT_TRUE(p.run("b_seed0").stage3_metrics);
  // A run evaluated on its own dataset's test split takes stage 3's evaluation too (with the feed-forward and
  // mean-pose baselines); one whose stage 3 evaluates another split infers and scores the test split.
  EXPECT_TRUE(p.run("a_seed0").stage3_metrics);
  EXPECT_TRUE(p.task("run:a_seed0").commands.empty());
  const SweepPlan pv = plan("  a: {stage3.eval_split: val}\n");
  EXPECT_FALSE(pv.run("a_seed0").stage3_metrics);
  ASSERT_EQ(pv.task("run:a_seed0").commands.size(), 2u);
  EXPECT_EQ(pv.task("run:a_seed0").commands[0][0], "infer");
  EXPECT_THAT(p.task(t2.deps[0]).config_yaml, HasSubstr(data_a));
}

TEST_F(SweepPlanTest, SeedsMultiplyRunsAndDoNotShareTraining) {
  const SweepPlan p = plan("  a: {}\n  b: {stage3.ablation: no_unified}\n", "seeds: [3, 7]\n");
  ASSERT_EQ(p.runs.size(), 4u);
  EXPECT_EQ(p.runs[0].name, "a_seed3");
  EXPECT_EQ(p.runs[3].name, "b_seed7");
  const auto s1 = stage_of(p, 1);
  EXPECT_NE(s1.at("a_seed3"), s1.at("a_seed7"));
  EXPECT_EQ(s1.at("a_seed7"), s1.at("b_seed7"));
  EXPECT_EQ(p.runs[0].data, p.runs[1].data) << "the dataset does not depend on the training seed";
  EXPECT_THAT(p.task(p.task("run:a_seed7").deps[0]).config_yaml, HasSubstr("seed: 7"));
}

TEST_F(SweepPlanTest, EvaluationOverridesMakeOnlyAnotherEvaluationDataset) {
  const SweepPlan p = plan("  v4: {}\n  v2: {eval.synth.min_views: 2, eval.synth.max_views: 2}\n  again: {}\n");
  const SweepRun &v4 = p.run("v4_seed0"), &v2 = p.run("v2_seed0"), &again = p.run("again_seed0");
  EXPECT_EQ(again.data, v4.data) << "an earlier variant's overrides must not leak into the base";
  EXPECT_EQ(again.stage_dirs, v4.stage_dirs);
  EXPECT_EQ(v4.stage_dirs, v2.stage_dirs) << "trained once";
  EXPECT_EQ(v4.eval_data, v4.data);
  EXPECT_EQ(v2.data, v4.data);
  EXPECT_NE(v2.eval_data, v2.data);
  const SweepTask& r2 = p.task("run:v2_seed0");
  ASSERT_EQ(r2.deps.size(), 2u);
  EXPECT_THAT(p.task(r2.deps[1]).config_yaml, HasSubstr("max_views: 2"));
  ASSERT_EQ(r2.commands.size(), 2u);
  EXPECT_EQ(r2.commands[0][0], "infer");
  EXPECT_THAT(r2.commands[0], ::testing::Contains(v2.eval_data));
  EXPECT_THAT(r2.commands[1], ::testing::Contains(v2.dir + "/metrics.json"));
}

TEST_F(SweepPlanTest, SweepOverridesApplyToEveryVariantAndAVariantsOwnValueWins) {
  const SweepPlan p =
      plan("  a: {}\n  b: {stage3.train.steps: 5}\n", "overrides:\n  stage3.train.steps: 4\n  stage2.train.steps: 3\n");
  EXPECT_THAT(p.run("a_seed0").overrides, ::testing::ElementsAre("stage3.train.steps=4", "stage2.train.steps=3"));
  EXPECT_THAT(p.task(p.task("run:a_seed0").deps[0]).config_yaml, HasSubstr("steps: 4"));
  EXPECT_THAT(p.task(p.task("run:b_seed0").deps[0]).config_yaml, HasSubstr("steps: 5"));
  const auto s2 = stage_of(p, 2);
  EXPECT_EQ(s2.at("a_seed0"), s2.at("b_seed0")) << "both have the sweep's stage-2 override";
  const SweepPlan plain = plan("  a: {}\n");
  EXPECT_NE(stage_of(plain, 2).at("a_seed0"), s2.at("a_seed0"));
  const std::string bad = write("bad_overrides.yaml", "base: " + base_ + "\nout: " + path("out") +
                                                          "\noverrides:\n  train.steps: 3\nvariants:\n  a: {}\n");
  EXPECT_THAT([&] { plan_sweep(load_sweep(bad)); },
              ::testing::ThrowsMessage<ConfigError>(
                  ::testing::AllOf(HasSubstr("bad_overrides.yaml:4"), HasSubstr("overrides: train.steps"))));
}

TEST_F(SweepPlanTest, RunsScoredOnTheValSplitTakeStageThreesOwnEvaluation) {
  const SweepPlan val = plan("  a: {}\n", "overrides:\n  stage3.eval_split: val\n  stage3.data.max_val_scenes: 0\n");
  EXPECT_TRUE(val.run("a_seed0").stage3_metrics);
  EXPECT_EQ(val.run("a_seed0").split, "val");
  EXPECT_TRUE(val.task("run:a_seed0").commands.empty()) << "no inference on the test split";
  const SweepPlan part = plan("  a: {}\n", "overrides:\n  stage3.eval_split: val\n");
  EXPECT_FALSE(part.run("a_seed0").stage3_metrics) << "stage 3 evaluates 8 val scenes by default, not the split";
  EXPECT_EQ(part.run("a_seed0").split, "test");
  ASSERT_EQ(part.task("run:a_seed0").commands.size(), 2u);
  const SweepPlan test = plan("  a: {}\n");
  EXPECT_TRUE(test.run("a_seed0").stage3_metrics);
  EXPECT_EQ(test.run("a_seed0").split, "test");
}

TEST_F(SweepPlanTest, MarkersDecideWhatIsDoneAndRunsCheckTheirStages) {
  const SweepPlan p = plan("  a: {}\n");
  const SweepTask& data = p.tasks.front();
  ASSERT_EQ(data.kind, SweepTaskKind::kData);
  EXPECT_FALSE(task_done(p, data));
  fs::create_directories(data.dir);
  finish_task(p, data, 1.0);
  EXPECT_TRUE(task_done(p, data));
  // A run is done when its sweep_run.json names the same stages; the stages' reports are gathered.
  const SweepRun& run = p.runs[0];
  fs::create_directories(run.stage_dirs[0]);
  fs::create_directories(run.stage_dirs[1]);
  write_file_atomic(run.stage_dirs[0] + "/human_confidence.json", std::string_view("{\"learned\": {}}\n"));
  write_file_atomic(run.stage_dirs[1] + "/association.json", std::string_view("{\"methods\": {}}\n"));
  fs::create_directories(run.stage_dirs[2] + "/baselines/feed_forward");
  write_file_atomic(run.stage_dirs[2] + "/metrics.json", std::string_view("{\"mean\": {}}\n"));
  write_file_atomic(run.stage_dirs[2] + "/baselines/feed_forward/metrics.json", std::string_view("{\"ff\": 1}\n"));
  const SweepTask& rt = p.task("run:a_seed0");
  EXPECT_FALSE(task_done(p, rt));
  finish_task(p, rt, 2.0);
  EXPECT_TRUE(task_done(p, rt));
  EXPECT_TRUE(fs::exists(run.dir + "/human_confidence.json"));
  EXPECT_TRUE(fs::exists(run.dir + "/association.json"));
  EXPECT_THAT(read_file(run.dir + "/sweep_run.json"), HasSubstr("\"variant_index\": 0"));  // report order
  const RunRecord rec = read_run_record(run.dir);  // names the stage folders and the gathered files
  EXPECT_EQ(rec.kind, RunKind::kSweepRun);
  ASSERT_EQ(rec.stages.size(), run.stage_dirs.size());
  EXPECT_EQ(rec.stages[0].dir, run.stage_dirs[0]);
  EXPECT_EQ(rec.results.at(result::kHumanConfidence), "human_confidence.json");
  // Stage 3's metrics and its feed-forward baseline are copied and recorded; the mean pose was not written.
  EXPECT_EQ(rec.results.at(result::kFeedForward), "metrics_feed_forward.json");
  EXPECT_EQ(read_file(run.dir + "/metrics_feed_forward.json"), "{\"ff\": 1}\n");
  EXPECT_FALSE(rec.results.count(result::kMeanPose));
  fs::remove(run.dir + "/run.json");
  EXPECT_FALSE(task_done(p, rt)) << "a run folder from before run records is gathered again";
  finish_task(p, rt, 2.0);
  const SweepPlan other = plan("  a: {stage3.train.steps: 4}\n");
  EXPECT_FALSE(task_done(other, other.task("run:a_seed0"))) << "same run name, another stage 3: not done";
  // A stage folder with a checkpoint resumes; one without is started again.
  const SweepTask& s3 = p.task(rt.deps[0]);
  fs::create_directories(s3.dir);
  EXPECT_EQ(task_commands(s3)[0].back(), s3.config_path);
  EXPECT_FALSE(fs::exists(s3.dir)) << "removed: nothing to resume from";
  fs::create_directories(s3.dir);
  write_file_atomic(s3.dir + "/checkpoint.ckpt", std::string_view("x"));
  EXPECT_EQ(task_commands(s3)[0].back(), "--resume");
}

TEST_F(SweepPlanTest, TaskConfigsAndEmittedJobs) {
  const SweepPlan p = plan("  a: {}\n  b: {stage3.ablation: no_unified}\n", "seeds: [0, 1]\nthreads: 1\n");
  write_task_configs(p);
  for (const SweepTask& t : p.tasks)
    if (!t.config_path.empty()) {
      EXPECT_EQ(read_file(t.config_path), t.config_yaml) << t.id;
    }
  // A task config binds back to the same options (it is what `mvhr train --config` reads).
  const SweepTask& s3 = p.task(p.task("run:b_seed1").deps[0]);
  Stage3Options o;
  bind(load_config_file(s3.config_path), o);
  EXPECT_EQ(o.ablation, Stage3Ablation::kNoUnified);
  EXPECT_EQ(o.train.seed, 1);
  EXPECT_EQ(o.train.threads, 1);
  const std::string jobs = path("jobs.txt");
  emit_jobs(p, jobs, "/opt/mvhr");
  const std::string list = read_file(jobs);
  EXPECT_EQ(std::count(list.begin(), list.end(), '\n'), 4);
  EXPECT_THAT(list, HasSubstr("/opt/mvhr sweep --config " + path("sweep.yaml") + " --run b_seed1\n"));
  const std::string slurm = read_file(jobs + ".slurm");
  EXPECT_THAT(slurm, HasSubstr("#SBATCH --array=0-3"));
  EXPECT_THAT(slurm, HasSubstr("#SBATCH --cpus-per-task=1"));
  EXPECT_THAT(slurm, HasSubstr("SLURM_ARRAY_TASK_ID + 1"));
}

TEST_F(SweepPlanTest, ErrorsNameTheFileTheVariantAndTheKey) {
  auto error_of = [&](const std::string& body) -> std::string {
    try {
      plan_sweep(load_sweep(write("bad.yaml", body)));
    } catch (const ConfigError& e) {
      return e.what();
    }
    return "no error";
  };
  const std::string head = "base: " + base_ + "\nout: " + path("out") + "\n";
  EXPECT_THAT(error_of(head + "variants:\n  a: {train.steps: 3}\n"),
              ::testing::AllOf(HasSubstr("bad.yaml:4"), HasSubstr("variant 'a'"), HasSubstr("stage1.")));
  EXPECT_THAT(error_of(head + "variants:\n  a: {stage2.train.stepz: 3}\n"),
              ::testing::AllOf(HasSubstr("variant a"), HasSubstr("stepz")));
  EXPECT_THAT(error_of(head + "variants:\n  a: {stage2.train.steps: -3}\n"),
              ::testing::AllOf(HasSubstr("variant a"), HasSubstr("steps")));
  EXPECT_THAT(error_of(head + "variants:\n  a_seed1: {}\n"), HasSubstr("_seed<k>"));
  EXPECT_THAT(error_of(head + "variants:\n  a: {stage3.ablation: no_unified, eval.synth.scenes: 3}\n"),
              ::testing::AllOf(HasSubstr("variant 'a'"), HasSubstr("feed-forward inference")));
  EXPECT_THAT(error_of(head + "varients:\n  a: {}\n"), HasSubstr("unknown key 'varients'"));
  EXPECT_THAT(error_of(head + "seeds: [1, 1]\nvariants:\n  a: {}\n"), HasSubstr("listed twice"));
  EXPECT_THAT(error_of("out: x\nvariants:\n  a: {}\n"), HasSubstr("base: missing"));
  EXPECT_THAT(error_of(head + "variants:\n  a: {synth.scenes: 0}\n"),
              ::testing::AllOf(HasSubstr("variant a"), HasSubstr("scenes")));
  // stage 3 takes the model of stages 1 and 2 from its init_from: a variant cannot set it there.
  EXPECT_THAT(error_of(head + "variants:\n  a: {stage3.enhance: false}\n"),
              ::testing::AllOf(HasSubstr("variant a"), HasSubstr("enhance is part of the model spec of stage 2")));
}

}  // namespace
}  // namespace mvhr::train
