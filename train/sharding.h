// How a stage's training scenes are divided among the ranks of a data-parallel job. Scene k (in the split's
// order) belongs to shard k mod S. Each shard has its own seeded scene order, reshuffled at the end of each of its
// epochs, and its own sampling RNG; a step takes batch_size scenes from every shard (the global batch is
// S × batch_size), slot by slot: shard 0, 1, …, S−1, then again. With S ranks, rank r holds and trains shard r;
// one process with S shards (mvhr train --shards S) draws the very batches an S-rank job draws. S = 1 is the
// single process: one order over all scenes.
#pragma once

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

}  // namespace mvhr::train
