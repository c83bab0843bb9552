// How a stage's training scenes are divided among the ranks of a data-parallel job. By default scene k (in the
// split's order) belongs to shard k mod S, and each shard has its own seeded scene order, reshuffled at the end of
// each of its epochs. A stage whose scenes differ in cost and can be read by any rank (stage 3 from the prepared
// cache) lays them out by cost instead (balanced_layout): the shards walk one shared order, so that every rank's
// share of a step costs about the same and no rank waits for a slower one. Every shard has its own sampling RNG;
// a step takes batch_size scenes from every shard (the global batch is S × batch_size), slot by slot: shard 0,
// 1, …, S−1, then again. With S ranks, rank r holds and trains shard r; one process with S shards
// (mvhr train --shards S) draws the very batches an S-rank job draws. S = 1 is the single process: one order over
// all scenes, whatever the layout.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace mvhr::train {

struct Sharding {
  int shards = 1;  // S
  int rank = 0, ranks = 1;
  // The shards this process trains: all in one process, its own with several ranks.
  std::vector<int> owned() const;
  bool owns_scene(int k) const;
  // The scenes of the owned shards, ascending.
  std::vector<int> owned_scenes(int num_scenes) const;
};

// The data shards of the next training loops (mvhr train --shards); 0: one per rank (1 in a single process).
void set_data_shards(int shards);
// The sharding of a loop over `num_scenes` scenes; std::runtime_error (naming `who`) when the shards do not match
// the ranks or a shard would be empty.
Sharding current_sharding(int num_scenes, const std::string& who);

// Elements of `all` at the scenes this process owns (`sharding.owned_scenes`), and the map back: local[k] is the
// position of scene k among them, −1 for scenes of other ranks.
struct ShardedNames {
  std::vector<std::string> names;
  std::vector<int> local;
};
ShardedNames shard_names(const std::vector<std::string>& all, const Sharding& sharding);

// A closing evaluation divided among the ranks: scene k of `all` on rank k mod N. This rank's scenes and their
// positions in `all`.
struct RankShare {
  std::vector<std::string> names;
  std::vector<std::size_t> index;
};
RankShare rank_share(const std::vector<std::string>& all);
// Every rank's per-scene records (a JSON array of objects, each with "k": its position among `n` scenes) at rank
// 0, by position; collective; empty on the other ranks.
std::vector<nlohmann::json> gather_by_scene(const nlohmann::json& records, std::size_t n);

// The training scenes of every shard, in the positions its order permutes.
struct ShardLayout {
  std::string kind;                      // "modulo" or "balanced" (recorded in checkpoints, checked on resume)
  std::vector<std::vector<int>> scenes;  // [shard][position]: a scene index
  bool shared_order = false;             // every shard walks the same order of positions
};
// Scene k to shard k mod S, in ascending order.
ShardLayout modulo_layout(int num_scenes, int shards);
// Scenes of similar cost side by side: the scenes sorted by cost (equal costs by index) and dealt S at a time, so that
// position t of every shard holds scenes of about the same cost, and the shards share one order. Every shard has
// ceil(N / S) positions: a shard short of a scene in the last group takes its scene of the group before again
// (once an epoch). S = 1 gives the scenes in their own order. std::invalid_argument when N < S or a cost is not
// finite.
ShardLayout balanced_layout(const std::vector<double>& cost, int shards);

}  // namespace mvhr::train
