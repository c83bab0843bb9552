// The data layouts of train/sharding.h: modulo (scene k in shard k mod S) and balanced (scenes of about equal cost
// at the same position of every shard), checked against their definitions and by the cost of each position.
#include "train/sharding.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <random>

namespace mvhr::train {
namespace {

TEST(ShardLayout, ModuloPutsSceneKInShardKModS) {
  const ShardLayout l = modulo_layout(7, 3);
  EXPECT_EQ(l.kind, "modulo");
  EXPECT_FALSE(l.shared_order);
  EXPECT_EQ(l.scenes, (std::vector<std::vector<int>>{{0, 3, 6}, {1, 4}, {2, 5}}));
}

TEST(ShardLayout, BalancedOfOneShardIsTheScenesInTheirOrder) {
  EXPECT_EQ(balanced_layout({3, 1, 2}, 1).scenes, (std::vector<std::vector<int>>{{0, 1, 2}}));
}

TEST(ShardLayout, BalancedDealsTheScenesSortedByCost) {
  // costs 2 1 2 1 3 1 → by cost (ties by index): 1 3 5 | 0 2 | 4 → groups (1,3) (5,0) (2,4)
  const ShardLayout l = balanced_layout({2, 1, 2, 1, 3, 1}, 2);
  EXPECT_EQ(l.kind, "balanced");
  EXPECT_TRUE(l.shared_order);
  EXPECT_EQ(l.scenes, (std::vector<std::vector<int>>{{1, 5, 2}, {3, 0, 4}}));
}

TEST(ShardLayout, BalancedRepeatsTheGroupBeforeWhereALastGroupIsShort) {
  // 5 scenes over 3 shards: groups (0,1,2) (3,4,–): shard 2 takes scene 2 again
  const ShardLayout l = balanced_layout({1, 1, 1, 1, 1}, 3);
  EXPECT_EQ(l.scenes, (std::vector<std::vector<int>>{{0, 3}, {1, 4}, {2, 2}}));
  EXPECT_THROW(balanced_layout({1, 1}, 3), std::invalid_argument);
}

TEST(ShardLayout, BalancedPositionsCostTheSameButAtTheCostBoundaries) {
  std::mt19937_64 rng(7);
  for (int shards : {2, 3, 4})
    for (int n : {shards, 50, 201, 1000}) {
      std::vector<double> cost(std::size_t(n), 0);
      for (double& c : cost) c = double(1 + rng() % 4);  // 1–4 persons
      const ShardLayout l = balanced_layout(cost, shards);
      ASSERT_EQ(l.scenes.size(), std::size_t(shards));
      const std::size_t groups = std::size_t((n + shards - 1) / shards);
      std::map<int, int> times;  // how often each scene appears
      int uneven = 0;
      for (std::size_t t = 0; t < groups; ++t) {
        double lo = 1e30, hi = -1;
        for (const std::vector<int>& s : l.scenes) {
          ASSERT_EQ(s.size(), groups);
          ++times[s[t]];
          lo = std::min(lo, cost[std::size_t(s[t])]);
          hi = std::max(hi, cost[std::size_t(s[t])]);
        }
        uneven += hi != lo;
      }
      // Every scene is in the layout, once but for the repeats that fill a short last group.
      EXPECT_EQ(times.size(), std::size_t(n)) << shards << " shards, " << n << " scenes";
      int repeats = 0;
      for (const auto& [k, c] : times) repeats += c - 1;
      EXPECT_EQ(repeats, int(groups) * shards - n);
      // Only a group that straddles two cost values (3 boundaries among 4 values) has unequal costs.
      EXPECT_LE(uneven, 3) << shards << " shards, " << n << " scenes";
    }
}

}  // namespace
}  // namespace mvhr::train
