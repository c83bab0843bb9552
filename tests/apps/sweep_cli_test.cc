// mvhr sweep end to end on a tiny dataset: two variants that share stages 1 and 2, run with --jobs 2 (child
// processes), then again (everything skipped), the report over the runs, --run for one run, and --emit-jobs.
#include <nlohmann/json.hpp>

#include "tests/apps/cli_fixture.h"

namespace mvhr::cli {
namespace {

using ::testing::HasSubstr;

TEST_F(CliTest, SweepSharesStagesResumesAndReports) {
  const std::string synth = write("synth.yaml", tiny_synth_yaml(4));
  const std::string base =
      write("base.yaml", "synth: " + synth + "\n" + tiny_pipeline_yaml("  train:\n    steps: 3\n"));
  const std::string out = (dir_ / "sw").string();
  const std::string sweep = write("sweep.yaml", "base: " + base + "\nout: " + out +
                                                    "\nthreads: 1\nvariants:\n  full: {}\n"
                                                    "  no_unified: {stage3.ablation: no_unified}\n");
  Result r = run({"sweep", "--config", sweep, "--jobs", "2"});
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("2 runs, 7 tasks"));  // data, stage 1, stage 2, 2 × stage 3, 2 runs
  for (const char* run : {"full_seed0", "no_unified_seed0"})
    for (const char* f : {"metrics.json", "association.json", "human_confidence.json", "sweep_run.json"})
      EXPECT_TRUE(fs::exists(dir_ / "sw" / run / f)) << run << "/" << f;
  int s1 = 0, s2 = 0, s3 = 0;
  for (const auto& e : fs::directory_iterator(dir_ / "sw" / "cache" / "stages")) {
    const std::string n = e.path().filename().string();
    s1 += n.rfind("s1_", 0) == 0, s2 += n.rfind("s2_", 0) == 0, s3 += n.rfind("s3_", 0) == 0;
  }
  EXPECT_EQ(s1, 1);
  EXPECT_EQ(s2, 1);
  EXPECT_EQ(s3, 2);
  const std::string report = read_file(out + "/report.md");
  EXPECT_THAT(report, HasSubstr("no_unified"));
  EXPECT_THAT(report, HasSubstr("CA non-severe"));
  const nlohmann::json meta = nlohmann::json::parse(read_file(out + "/no_unified_seed0/sweep_run.json"));
  EXPECT_EQ(meta["overrides"][0], "stage3.ablation=no_unified");
  // Again: nothing to do.
  r = run({"sweep", "--config", sweep});
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("0 tasks run, 7 already done, 0 failed"));
  // One run, in this process (finished already, so only checked).
  r = run({"sweep", "--config", sweep, "--run", "full_seed0"});
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("5 already done"));
  r = run({"sweep", "--config", sweep, "--run", "nope_seed0"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("no run 'nope_seed0' (runs: full_seed0, no_unified_seed0)"));
  // A new variant that only changes stage 3 trains stage 3 alone.
  const std::string more = write("more.yaml", "base: " + base + "\nout: " + out +
                                                  "\nthreads: 1\nvariants:\n  full: {}\n"
                                                  "  longer: {stage3.train.steps: 4, stage3.ablation: no_scl}\n");
  r = run({"sweep", "--config", more, "--no-report"});
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("2 tasks run, 5 already done"));
  // Emitted jobs: one command per run plus a Slurm array script.
  r = run({"sweep", "--config", more, "--emit-jobs", (dir_ / "jobs.txt").string()});
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_THAT(read_file((dir_ / "jobs.txt").string()), HasSubstr("--run longer_seed0"));
  EXPECT_THAT(read_file((dir_ / "jobs.txt.slurm").string()), HasSubstr("#SBATCH --array=0-1"));
}

}  // namespace
}  // namespace mvhr::cli
