// Runs the built mvhr binary (env MVHR_BINARY, else "mvhr" next to this test program) and checks exit status,
// stdout and stderr.
#include <fcntl.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "apps/commands.h"
#include "tests/apps/cli_fixture.h"
#include "util/atomic_file.h"

namespace mvhr::cli {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::IsEmpty;
using ::testing::Not;
using ::testing::StartsWith;

TEST_F(CliTest, HelpListsCommands) {
  for (const char* flag : {"--help", "help", "-h"}) {
    const Result r = run({flag});
    EXPECT_EQ(r.status, 0) << flag;
    EXPECT_THAT(r.out, AllOf(StartsWith("usage: mvhr <command>"), HasSubstr("\n  config  ")));
    for (const CommandInfo& c : commands()) EXPECT_THAT(r.out, HasSubstr(std::string(c.summary)));
    EXPECT_THAT(r.err, IsEmpty());
  }
  const Result none = run({});
  EXPECT_EQ(none.status, 2);
  EXPECT_THAT(none.err, StartsWith("usage: mvhr <command>"));
}

TEST_F(CliTest, Version) {
  const Result r = run({"--version"});
  EXPECT_EQ(r.status, 0);
  EXPECT_EQ(r.out, "mvhr " + std::string(kVersion) + "\n");
  // kVersion must match the CMake project version.
  const char* src = std::getenv("MVHR_SOURCE_DIR");
  const fs::path root = src ? fs::path(src) : fs::path(__FILE__).parent_path().parent_path().parent_path();
  const std::string cmake = read_file((root / "CMakeLists.txt").string());
  std::smatch m;
  ASSERT_TRUE(std::regex_search(cmake, m, std::regex("project\\(mvhr VERSION ([0-9.]+)")));
  EXPECT_EQ(m[1].str(), std::string(kVersion));
}

TEST_F(CliTest, UnknownCommand) {
  const Result r = run({"trian"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.out, IsEmpty());
  EXPECT_THAT(r.err, HasSubstr("mvhr: unknown command 'trian'"));
  EXPECT_THAT(run({"--frobnicate"}).status, 2);
  const Result suggest = run({"confg"});
  EXPECT_THAT(suggest.err, HasSubstr("did you mean 'config'?"));
}

TEST_F(CliTest, CommandHelp) {
  for (std::vector<std::string> args : {std::vector<std::string>{"config", "--help"}, {"help", "config"}}) {
    const Result r = run(args);
    EXPECT_EQ(r.status, 0);
    EXPECT_THAT(r.out, AllOf(StartsWith("usage: mvhr config"), HasSubstr("--config FILE"), HasSubstr("--schema NAME"),
                             HasSubstr("key=value"), HasSubstr("schemas:\n  train")));
    EXPECT_THAT(r.err, IsEmpty());
  }
}

TEST_F(CliTest, ConfigGoodFile) {
  const std::string cfg = write("good.yaml", "lr: 0.01\nschedule: step\nadam:\n  beta1: 0.8\n");
  const Result r = run({"config", "--config", cfg});
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.err, IsEmpty());
  EXPECT_THAT(r.out, StartsWith("# mvhr config: schema train, source " + cfg + ", hash "));
  EXPECT_THAT(r.out,
              AllOf(HasSubstr("\nlr: 0.01\n"), HasSubstr("\nschedule: step\n"), HasSubstr("\nsteps: 1000\n"),
                    HasSubstr("\nout_dir: runs/default\n"), HasSubstr("\nadam:\n  beta1: 0.8\n  beta2: 0.999\n")));

  // The output is itself a valid config that resolves to the same thing (same hash).
  const std::string again = write("again.yaml", r.out);
  const Result r2 = run({"config", "--config", again, "--hash"});
  EXPECT_EQ(r2.status, 0) << r2.err;
  const Result r1 = run({"config", "--config=" + cfg, "--hash"});
  EXPECT_EQ(r1.out, r2.out);
  EXPECT_THAT(r1.out, ::testing::MatchesRegex("[0-9a-f]{16}\n"));

  const Result commented = run({"config", "--config", cfg, "--comments"});
  EXPECT_EQ(commented.status, 0);
  EXPECT_THAT(commented.out, HasSubstr("lr: 0.01  # peak learning rate; lr > 0"));
}

TEST_F(CliTest, ConfigDefaultsWithoutFile) {
  const Result r = run({"config"});
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, AllOf(HasSubstr("source defaults"), HasSubstr("\nlr: 0.001\n")));
}

TEST_F(CliTest, ConfigOverrides) {
  const std::string cfg = write("good.yaml", "lr: 0.01\n");
  const Result r = run({"config", "--config", cfg, "lr=3e-4", "adam.beta2=0.99", "steps=20", "warmup_steps=5"});
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, AllOf(HasSubstr(cfg + " + command line"), HasSubstr("\nlr: 0.0003\n"), HasSubstr("\nsteps: 20\n"),
                           HasSubstr("  beta2: 0.99\n"), HasSubstr("\nwarmup_steps: 5\n")));
  EXPECT_THAT(run({"config", "--config", cfg, "lr=3e-4", "--hash"}).out,
              Not(run({"config", "--config", cfg, "--hash"}).out));
}

TEST_F(CliTest, ConfigBadKey) {
  const std::string cfg = write("bad.yaml", "lr: 0.01\nlearning_rat: 3\n");
  const Result r = run({"config", "--config", cfg});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.out, IsEmpty());
  EXPECT_THAT(r.err, StartsWith("mvhr config: " + cfg + ":2: unknown key 'learning_rat'"));

  const Result o = run({"config", "--config", write("ok.yaml", "lr: 0.01\n"), "adam.beta3=0.5"});
  EXPECT_EQ(o.status, 2);
  EXPECT_THAT(o.err, HasSubstr("mvhr config: command line: unknown key 'adam.beta3' (did you mean 'adam.beta1'?)"));
}

TEST_F(CliTest, ConfigBadValues) {
  const Result t = run({"config", "--config", write("t.yaml", "steps: many\n")});
  EXPECT_EQ(t.status, 2);
  EXPECT_THAT(t.err, HasSubstr("t.yaml:1: steps: expected an integer, got 'many'"));
  const Result c = run({"config", "lr=-1"});
  EXPECT_EQ(c.status, 2);
  EXPECT_THAT(c.err,
              HasSubstr("mvhr config: command line: Invalid configuration. lr = -1. Violated constraint: lr > 0"));
  const Result v = run({"config", "steps=10", "warmup_steps=20"});
  EXPECT_EQ(v.status, 2);
  EXPECT_THAT(v.err, HasSubstr("Violated constraint: warmup_steps <= steps (10)"));
  const Result y = run({"config", "--config", write("y.yaml", "lr: [1,\n")});
  EXPECT_EQ(y.status, 2);
  EXPECT_THAT(y.err, HasSubstr("YAML syntax error"));
}

TEST_F(CliTest, ConfigMissingFile) {
  const std::string missing = (dir_ / "nope.yaml").string();
  const Result r = run({"config", "--config", missing});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, AllOf(StartsWith("mvhr config: "), HasSubstr(missing)));
}

TEST_F(CliTest, ConfigUsageErrors) {
  const Result r = run({"config", "--confg", "x.yaml"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("mvhr config: unknown option --confg (did you mean --config?)"),
                           HasSubstr("mvhr config --help")));
  const Result v = run({"config", "--config"});
  EXPECT_EQ(v.status, 2);
  EXPECT_THAT(v.err, HasSubstr("option --config needs a value"));
  const Result s = run({"config", "--schema", "nope"});
  EXPECT_EQ(s.status, 2);
  EXPECT_THAT(s.err, HasSubstr("unknown schema 'nope'; known schemas: train"));
}

}  // namespace
}  // namespace mvhr::cli
