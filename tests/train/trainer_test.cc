// TrainLoop on a toy problem: each epoch visits every scene once in a seeded order; batches average the
// gradients; a non-finite loss stops the run naming the step and the term and keeps the last good checkpoint;
// shards laid out by cost step scenes of equal cost side by side, and a checkpoint of another layout is refused;
// frozen parameters' gradients are not clipped with the trainable ones.
#include "train/trainer.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <set>

namespace mvhr::train {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

struct Toy {
  ad::ParameterStore<float> store;
  ad::Parameter<float>& w;
  Toy() : w(store.create("w", ad::Shape{1})) {}
};

TrainOptions options(int steps) {
  TrainOptions o;
  o.steps = steps;
  o.lr = 0.1;
  o.schedule = Schedule::kConstant;
  o.checkpoint_every = 4;
  o.log_every = 1;
  return o;
}

fs::path fresh(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("mvhr_trainer_test_" + name);
  fs::remove_all(d);
  return d;
}

TEST(TrainLoop, EveryEpochVisitsEverySceneOnce) {
  Toy t;
  RunDir run(fresh("epochs").string(), false);
  TrainLoop loop("toy", options(15), run, t.store, t.store.all(), "h", 5, false, 0);
  std::vector<int> seen;
  loop.run([&](int scene, std::int64_t) {
    seen.push_back(scene);
    t.w.grad[0] = 1;
    return std::map<std::string, double>{{"loss", 1.0}};
  });
  ASSERT_EQ(seen.size(), 15u);
  for (int e = 0; e < 3; ++e) {
    const std::set<int> epoch(seen.begin() + 5 * e, seen.begin() + 5 * (e + 1));
    EXPECT_EQ(epoch.size(), 5u) << "epoch " << e;
  }
  EXPECT_NE(std::vector<int>(seen.begin(), seen.begin() + 5), std::vector<int>(seen.begin() + 5, seen.begin() + 10))
      << "each epoch reshuffles";
}

TEST(TrainLoop, BatchesAverageGradients) {
  Toy t;
  RunDir run(fresh("batch").string(), false);
  TrainOptions o = options(1);
  o.batch_size = 4;
  TrainLoop loop("toy", o, run, t.store, t.store.all(), "h", 8, false, 0);
  int calls = 0;
  loop.run([&](int, std::int64_t) {
    t.w.grad[0] += float(++calls);  // 1 + 2 + 3 + 4 → mean 2.5
    return std::map<std::string, double>{{"loss", double(calls)}};
  });
  EXPECT_EQ(calls, 4);
  EXPECT_FLOAT_EQ(t.w.grad[0], 2.5f);  // the gradient the optimiser used: the mean over the batch
  const LoopResult r = loop.run([&](int, std::int64_t) { return std::map<std::string, double>{}; });
  EXPECT_EQ(r.steps_done, 1);  // already done: nothing more runs
  std::ifstream log(run.file("log.jsonl"));
  std::string line;
  std::getline(log, line);
  EXPECT_DOUBLE_EQ(nlohmann::json::parse(line)["loss"].get<double>(), 2.5);  // the losses are averaged too
}

TEST(TrainLoop, NonFiniteLossStopsNamingStepAndTermAndKeepsTheCheckpoint) {
  Toy t;
  const fs::path dir = fresh("nan");
  RunDir run(dir.string(), false);
  TrainLoop loop("toy", options(10), run, t.store, t.store.all(), "h", 3, false, 0);
  try {
    loop.run([&](int, std::int64_t step) {
      t.w.grad[0] = 1;
      return std::map<std::string, double>{{"loss", 1.0}, {"mask", step == 6 ? std::nan("") : 0.5}};
    });
    FAIL() << "no error for a NaN loss";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("'mask'"));
    EXPECT_THAT(e.what(), HasSubstr("step 6"));
    EXPECT_THAT(e.what(), HasSubstr("checkpoint.ckpt"));
  }
  // The checkpoint of step 4 is there and resumable.
  const ad::Checkpoint c = ad::Checkpoint::load(dir.string() + "/checkpoint.ckpt");
  EXPECT_EQ(ad::load_trainer_state(c).step, 4);
}

// Sets the data shards of the loops made in its lifetime (mvhr train --shards), back to one per rank after.
struct ShardsScope {
  explicit ShardsScope(int n) { set_data_shards(n); }
  ~ShardsScope() { set_data_shards(0); }
};

TEST(TrainLoop, ShardsLaidOutByCostStepScenesOfEqualCostSideBySide) {
  const ShardsScope shards(2);
  Toy t;
  RunDir run(fresh("balanced").string(), false);
  TrainOptions o = options(18);  // 3 epochs of 6 steps (12 scenes, 2 shards, batch 1)
  const std::vector<double> cost = {1, 4, 2, 2, 1, 3, 4, 3, 1, 2, 1, 2};  // every cost an even number of times
  TrainLoop loop("toy", o, run, t.store, t.store.all(), "h", 12, false, 0, cost);
  std::vector<int> seen;
  loop.run([&](int scene, std::int64_t) {
    seen.push_back(scene);
    t.w.grad[0] = 1;
    return std::map<std::string, double>{{"loss", 1.0}};
  });
  ASSERT_EQ(seen.size(), 36u);  // shard 0's scene, then shard 1's, every step
  for (std::size_t i = 0; i < seen.size(); i += 2)
    EXPECT_EQ(cost[std::size_t(seen[i])], cost[std::size_t(seen[i + 1])]) << "step " << i / 2;
  for (int e = 0; e < 3; ++e)
    EXPECT_EQ(std::set<int>(seen.begin() + 12 * e, seen.begin() + 12 * (e + 1)).size(), 12u) << "epoch " << e;
  // The same scenes without costs: shard k mod 2, each with its own order; costs then differ in some step.
  Toy u;
  RunDir run2(fresh("modulo").string(), false);
  TrainLoop plain("toy", o, run2, u.store, u.store.all(), "h", 12, false, 0);
  int unequal = 0, i = 0;
  int first = -1;
  plain.run([&](int scene, std::int64_t) {
    if (i++ % 2 == 0)
      first = scene;
    else
      unequal += cost[std::size_t(first)] != cost[std::size_t(scene)];
    u.w.grad[0] = 1;
    return std::map<std::string, double>{{"loss", 1.0}};
  });
  EXPECT_GT(unequal, 0);
}

TEST(TrainLoop, ResumeRefusesACheckpointOfAnotherDataLayout) {
  const ShardsScope shards(2);
  Toy t;
  const fs::path dir = fresh("layout");
  {
    RunDir run(dir.string(), false);
    TrainLoop loop("toy", options(4), run, t.store, t.store.all(), "h", 6, false, 0);  // modulo
    loop.run([&](int, std::int64_t) {
      t.w.grad[0] = 1;
      return std::map<std::string, double>{{"loss", 1.0}};
    });
  }
  TrainOptions longer = options(8);
  RunDir run(dir.string(), true);
  try {
    TrainLoop loop("toy", longer, run, t.store, t.store.all(), "h", 6, true, 0, {1, 2, 3, 1, 2, 3});
    FAIL() << "a modulo checkpoint resumed by a balanced layout";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("checkpoint.ckpt"));
    EXPECT_THAT(e.what(), HasSubstr("'modulo'"));
    EXPECT_THAT(e.what(), HasSubstr("'balanced'"));
  }
  // The same layout continues.
  TrainLoop again("toy", longer, run, t.store, t.store.all(), "h", 6, true, 0);
  EXPECT_EQ(again.step(), 4);
}

TEST(TrainLoop, FrozenGradientsAreNotClipped) {
  Toy t;
  ad::Parameter<float>& frozen = t.store.create("frozen", ad::Shape{1});
  RunDir run(fresh("frozen").string(), false);
  TrainLoop loop("toy", options(1), run, t.store, {&t.w}, "h", 2, false, 10.0);
  loop.run([&](int, std::int64_t) {
    t.w.grad[0] = 3;
    frozen.grad[0] = 400;  // (a frozen network the step reads would leave such a gradient)
    return std::map<std::string, double>{{"loss", 1.0}};
  });
  std::ifstream log(run.file("log.jsonl"));
  std::string line;
  std::getline(log, line);
  EXPECT_DOUBLE_EQ(nlohmann::json::parse(line)["grad_norm"].get<double>(), 3.0);  // not 400.01
}

}  // namespace
}  // namespace mvhr::train
