// mvhr fit end to end: it learns, an interrupted + resumed run ends bit-identical to an unbroken one, Ctrl-C
// writes a checkpoint, bad configs are rejected, and ckpt export writes a numpy archive of the parameters.
#include <csignal>
#include <thread>

#include "autodiff/checkpoint.h"
#include "tests/apps/cli_fixture.h"
#include "util/npz.h"

namespace mvhr::cli {
namespace {

using ::testing::HasSubstr;

class FitTest : public CliTest {
 protected:
  std::vector<std::string> fit_args(const std::string& out_dir, int steps) {
    return {"fit",
            "train.out_dir=" + out_dir,
            "train.steps=" + std::to_string(steps),
            "train.threads=2",
            "train.checkpoint_every=0",
            "train.log_every=5",
            "data.train_points=3000",
            "data.test_points=2000",
            "batch_points=512",
            "model.hidden=[32, 32]"};
  }
};

TEST_F(FitTest, LearnsTheOccupancy) {
  auto args = fit_args((dir_ / "runs").string(), 500);
  args.insert(args.end(), {"data.train_points=8000", "batch_points=1024", "model.hidden=[64, 64]"});
  const Result r = run(args);
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json m = nlohmann::json::parse(read_file((dir_ / "runs/fit_demo/metrics.json").string()));
  // About a third of the points are human: calling everything human scores F1 ≈ 0.5, nothing human 0. This
  // small run reaches ≈ 0.80 (the demo config ≈ 0.95); 0.7 leaves room for seeds and thread counts.
  EXPECT_GT(m["F1"].get<double>(), 0.7) << m.dump();
  for (const char* f : {"config.yaml", "provenance.json", "log.jsonl", "checkpoint.ckpt", "human_points.ply"})
    EXPECT_TRUE(fs::exists(dir_ / "runs/fit_demo" / f)) << f;
  EXPECT_THAT(read_file((dir_ / "runs/fit_demo/human_points.ply").string()),
              HasSubstr("property float human_confidence"));
  // A second run into the same folder without --resume is refused rather than mixing logs.
  const Result again = run(args);
  EXPECT_EQ(again.status, 2);
  EXPECT_THAT(again.err, HasSubstr("--resume"));
}

TEST_F(FitTest, InterruptedAndResumedRunEqualsUnbrokenRun) {
  const Result whole = run(fit_args((dir_ / "a").string(), 60));
  ASSERT_EQ(whole.status, 0) << whole.err;
  auto b = fit_args((dir_ / "b").string(), 60);
  b.push_back("--stop-after");
  b.push_back("25");
  const Result first = run(b);
  ASSERT_EQ(first.status, 130) << first.err;
  b.resize(b.size() - 2);
  b.push_back("--resume");
  const Result second = run(b);
  ASSERT_EQ(second.status, 0) << second.err;
  const auto ca = ad::Checkpoint::load((dir_ / "a/fit_demo/checkpoint.ckpt").string());
  const auto cb = ad::Checkpoint::load((dir_ / "b/fit_demo/checkpoint.ckpt").string());
  ASSERT_EQ(ca.tensors().size(), cb.tensors().size());
  for (const auto& [name, t] : ca.tensors()) {
    ASSERT_TRUE(cb.has(name)) << name;
    EXPECT_EQ(t.data, cb.tensors().at(name).data) << name << " differs after resume";
  }
  EXPECT_EQ(ca.meta["trainer"], cb.meta["trainer"]);
  // Resuming with a different config is refused, naming the hash mismatch.
  auto c = fit_args((dir_ / "b").string(), 70);
  c.push_back("--resume");
  const Result wrong = run(c);
  EXPECT_EQ(wrong.status, 2);
  EXPECT_THAT(wrong.err, HasSubstr("config hash"));
}

TEST_F(FitTest, CtrlCWritesACheckpointAndExitsCleanly) {
  const std::string bin = binary_path();
  auto args = fit_args((dir_ / "runs").string(), 1000000);
  std::vector<std::string> argv_s = {bin};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& s : argv_s) argv.push_back(s.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  const std::string err_path = (dir_ / "err.txt").string();
  posix_spawn_file_actions_addopen(&actions, 2, err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&actions, 1, "/dev/null", O_WRONLY, 0);
  pid_t pid = 0;
  ASSERT_EQ(posix_spawn(&pid, bin.c_str(), &actions, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&actions);
  // Wait until training has started (the log exists), then interrupt.
  for (int i = 0; i < 200 && !fs::exists(dir_ / "runs/fit_demo/log.jsonl"); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  kill(pid, SIGINT);
  int wstatus = 0;
  waitpid(pid, &wstatus, 0);
  ASSERT_TRUE(WIFEXITED(wstatus)) << "killed by signal instead of exiting: " << read_file(err_path);
  EXPECT_EQ(WEXITSTATUS(wstatus), 130);
  EXPECT_THAT(read_file(err_path), HasSubstr("interrupted at step"));
  const auto ck = ad::Checkpoint::load((dir_ / "runs/fit_demo/checkpoint.ckpt").string());
  EXPECT_GT(ck.meta["trainer"]["step"].get<int>(), 0);
}

TEST_F(FitTest, BadConfigIsRejectedWithTheKey) {
  const Result r = run({"fit", "train.lr=-1"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("train.lr = -1. Violated constraint: train.lr > 0"));
  const Result typo = run({"fit", "model.hiden=[3]"});
  EXPECT_EQ(typo.status, 2);
  EXPECT_THAT(typo.err, HasSubstr("model.hiden"));
}

TEST_F(FitTest, CkptExportWritesTheParametersAsNpz) {
  ASSERT_EQ(run(fit_args((dir_ / "runs").string(), 5)).status, 0);
  const std::string ck = (dir_ / "runs/fit_demo/checkpoint.ckpt").string();
  const std::string npz = (dir_ / "params.npz").string();
  const Result r = run({"ckpt", "export", ck, npz});
  ASSERT_EQ(r.status, 0) << r.err;
  const NpzArrays arrays = read_npz(npz);
  const auto c = ad::Checkpoint::load(ck);
  const auto w = c.get<float>("param/occupancy.layers.0.weight");
  const NpyArray& a = npz_get(arrays, "occupancy.layers.0.weight", npz);
  EXPECT_EQ(a.dtype_descr, "<f4");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{w.shape()[0], w.shape()[1]}));
  const std::vector<float> v = a.to_float();
  EXPECT_EQ(std::memcmp(v.data(), w.data(), sizeof(float) * v.size()), 0);
  EXPECT_EQ(arrays.count("occupancy.layers.0.weight/exp_avg"), 0u);  // optimiser state only on request
  const Result bad = run({"ckpt", "export", (dir_ / "missing.ckpt").string(), npz});
  EXPECT_EQ(bad.status, 2);
  EXPECT_THAT(bad.err, HasSubstr("missing.ckpt"));
}

}  // namespace
}  // namespace mvhr::cli
