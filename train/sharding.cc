#include "train/sharding.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include "util/mpi.h"

namespace mvhr::train {

namespace {
std::atomic<int> g_shards{0};
}

std::vector<int> Sharding::owned() const {
  if (ranks == 1) {
    std::vector<int> all;
    for (int s = 0; s < shards; ++s) all.push_back(s);
    return all;
  }
  return {rank};
}

bool Sharding::owns_scene(int k) const { return ranks == 1 || k % shards == rank; }

std::vector<int> Sharding::owned_scenes(int num_scenes) const {
  std::vector<int> out;
  for (int k = 0; k < num_scenes; ++k)
    if (owns_scene(k)) out.push_back(k);
  return out;
}

void set_data_shards(int shards) {
  if (shards < 0) throw std::invalid_argument("set_data_shards: shards must be >= 0");
  g_shards = shards;
}

Sharding current_sharding(int num_scenes, const std::string& who) {
  Sharding s;
  s.rank = mpi::rank();
  s.ranks = mpi::size();
  s.shards = g_shards > 0 ? int(g_shards) : s.ranks;
  if (s.ranks > 1 && s.shards != s.ranks)
    throw std::runtime_error(who + ": --shards " + std::to_string(s.shards) + " on " + std::to_string(s.ranks) +
                             " ranks; a job of several ranks trains one shard per rank (leave --shards out)");
  if (num_scenes < s.shards)
    throw std::runtime_error(who + ": " + std::to_string(num_scenes) + " training scenes for " +
                             std::to_string(s.shards) + " data shards (ranks); every shard needs at least one");
  return s;
}

ShardedNames shard_names(const std::vector<std::string>& all, const Sharding& sharding) {
  ShardedNames r;
  r.local.assign(all.size(), -1);
  for (int k : sharding.owned_scenes(int(all.size()))) {
    r.local[std::size_t(k)] = int(r.names.size());
    r.names.push_back(all[std::size_t(k)]);
  }
  return r;
}

RankShare rank_share(const std::vector<std::string>& all) {
  RankShare r;
  for (std::size_t k = std::size_t(mpi::rank()); k < all.size(); k += std::size_t(mpi::size()))
    r.names.push_back(all[k]), r.index.push_back(k);
  return r;
}

std::vector<nlohmann::json> gather_by_scene(const nlohmann::json& records, std::size_t n) {
  const std::vector<std::string> all = mpi::gather(records.dump());
  if (!mpi::is_root()) return {};
  std::vector<nlohmann::json> by_scene(n);
  for (const std::string& t : all) {
    nlohmann::json from = nlohmann::json::parse(t);  // (a temporary would end before the loop's body)
    for (nlohmann::json& e : from) {
      const std::size_t k = e.at("k").get<std::size_t>();  // (before the move: json's operator= takes its value)
      by_scene.at(k) = std::move(e);
    }
  }
  return by_scene;
}

ShardLayout modulo_layout(int num_scenes, int shards) {
  if (shards < 1 || num_scenes < shards) throw std::invalid_argument("modulo_layout: needs 1 <= shards <= scenes");
  ShardLayout l;
  l.kind = "modulo";
  l.scenes.resize(std::size_t(shards));
  for (int k = 0; k < num_scenes; ++k) l.scenes[std::size_t(k % shards)].push_back(k);
  return l;
}

ShardLayout balanced_layout(const std::vector<double>& cost, int shards) {
  const int n = int(cost.size());
  if (shards < 1 || n < shards) throw std::invalid_argument("balanced_layout: needs 1 <= shards <= scenes");
  for (double c : cost)
    if (!std::isfinite(c)) throw std::invalid_argument("balanced_layout: a scene's cost is not finite");
  if (shards == 1) return modulo_layout(n, 1);
  std::vector<int> by_cost(std::size_t(n), 0);
  std::iota(by_cost.begin(), by_cost.end(), 0);
  std::stable_sort(by_cost.begin(), by_cost.end(),
                   [&](int a, int b) { return cost[std::size_t(a)] < cost[std::size_t(b)]; });
  ShardLayout l;
  l.kind = "balanced";
  l.shared_order = true;
  const int groups = (n + shards - 1) / shards;
  l.scenes.assign(std::size_t(shards), std::vector<int>(std::size_t(groups), -1));
  for (int t = 0; t < groups; ++t)
    for (int s = 0; s < shards; ++s) {
      const int at = t * shards + s;
      // (at >= n only in the last group, and n >= shards makes a group before it)
      l.scenes[std::size_t(s)][std::size_t(t)] =
          at < n ? by_cost[std::size_t(at)] : l.scenes[std::size_t(s)][std::size_t(t - 1)];
    }
  return l;
}

}  // namespace mvhr::train
