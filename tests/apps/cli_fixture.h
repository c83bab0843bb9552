// Test fixture that runs the built mvhr binary (env MVHR_BINARY, else "mvhr" next to the test program) in a
// fresh temporary folder and captures its exit status, stdout and stderr.
#pragma once

#include <fcntl.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "util/atomic_file.h"

extern char** environ;

namespace mvhr::cli {

namespace fs = std::filesystem;

inline std::string binary_path() {
  if (const char* env = std::getenv("MVHR_BINARY"); env != nullptr && env[0] != '\0') return env;
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("mvhr") : (self.parent_path() / "mvhr").string();
}

struct Result {
  int status = -1;
  std::string out, err;
};

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("mvhr_cli_test_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    ASSERT_TRUE(fs::exists(binary_path()))
        << "mvhr binary not found at " << binary_path() << " (set MVHR_BINARY or build the mvhr target)";
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string write(const std::string& name, const std::string& text) {
    const std::string p = (dir_ / name).string();
    write_file_atomic(p, std::string_view(text));
    return p;
  }

  // posix_spawn with stdout and stderr redirected to files in the temp folder; `env` entries ("K=V") are added to
  // (or replace) the test's environment.
  Result run(const std::vector<std::string>& args, const std::vector<std::string>& env = {}) {
    return run_program(binary_path(), args, env);
  }

  // The same for any program (e.g. mpirun).
  Result run_program(const std::string& bin, const std::vector<std::string>& args,
                     const std::vector<std::string>& env = {}) {
    const pid_t pid = start_program(bin, args, env);
    Result r;
    if (pid <= 0) return r;
    int wstatus = 0;
    waitpid(pid, &wstatus, 0);
    r.status = WIFEXITED(wstatus) ? WEXITSTATUS(wstatus) : 128 + WTERMSIG(wstatus);
    r.out = read_file((dir_ / "stdout.txt").string());
    r.err = read_file((dir_ / "stderr.txt").string());
    return r;
  }

  // Starts `bin` without waiting (stdout and stderr to the temp folder's stdout.txt / stderr.txt); the pid, or −1.
  pid_t start_program(const std::string& bin, const std::vector<std::string>& args,
                      const std::vector<std::string>& env = {}) {
    const std::string out_path = (dir_ / "stdout.txt").string(), err_path = (dir_ / "stderr.txt").string();
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&actions, 2, err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    std::vector<std::string> argv_s = {bin};
    argv_s.insert(argv_s.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& s : argv_s) argv.push_back(s.data());
    argv.push_back(nullptr);
    pid_t pid = 0;
    std::vector<std::string> env_s;
    for (char** e = environ; *e != nullptr; ++e) {
      const std::string kv = *e;
      bool replaced = false;
      for (const std::string& add : env)
        if (kv.compare(0, add.find('=') + 1, add, 0, add.find('=') + 1) == 0) replaced = true;
      if (!replaced) env_s.push_back(kv);
    }
    env_s.insert(env_s.end(), env.begin(), env.end());
    std::vector<char*> envp;
    for (std::string& s : env_s) envp.push_back(s.data());
    envp.push_back(nullptr);
    const int rc = posix_spawn(&pid, bin.c_str(), &actions, nullptr, argv.data(), envp.data());
    posix_spawn_file_actions_destroy(&actions);
    if (rc != 0) {
      ADD_FAILURE() << "posix_spawn " << bin << " failed: " << rc;
      return -1;
    }
    return pid;
  }

  fs::path dir_;
};

// The tiniest generated dataset the stages run on: `scenes` scenes of 64 × 64 with 4-channel maps.
inline std::string tiny_synth_yaml(int scenes) {
  return "synth:\n  scenes: " + std::to_string(scenes) +
         "\n  width: 64\n  height: 64\n  stride: 4\n  max_persons: 2\n"
         "  geo_channels: 4\n  pose_channels: 4\n  app_channels: 4\n  split: [0.5, 0.25, 0.25]\n";
}

// A pipeline config of stages 1–3, each with its smallest model; `common` (keys indented by two spaces, e.g.
// "  train:\n    steps: 3\n") goes into every stage, and names[k] (when not empty) names stage k + 1's run.
inline std::string tiny_pipeline_yaml(const std::string& common, const std::array<std::string, 3>& names = {}) {
  const auto name = [&](int k) {
    return names[std::size_t(k)].empty() ? "" : "  name: " + names[std::size_t(k)] + "\n";
  };
  return "stages: [1, 2, 3]\nstage1:\n" + name(0) + "  val_every: 0\n" + common +
         "  fusion:\n    sigma: 0.04\n    min_weight: 0.05\n  head:\n    hidden: [8]\n"
         "stage2:\n" +
         name(1) + "  loss:\n    pixels_per_view: 16\n" + common +
         "  sampling:\n    tau_h: 0.3\n  embed:\n    hidden: [8]\n  projection:\n    hidden: [8]\n"
         "  cross_modal:\n    hidden: [8]\n"
         "stage3:\n" +
         name(2) + common +
         "  pooling:\n    hidden: [8]\n    token_dim: 8\n    s_min: 0.1\n  smpl_head:\n    hidden: [8]\n";
}

}  // namespace mvhr::cli
