// The training scenes of stages 1 and 2 as their loops read them. A scene is prepared once (its bundle read, lifted,
// aggregated into tokens and, for stage 2, sampled: no trained parameter is involved), cut to what the loss reads,
// and then either written to the prepared-scene cache on disk and streamed into the loop a few scenes ahead on a
// worker thread (memory bounded by the read-ahead, not by the dataset), or held in memory. Both give the loop the
// same scenes bit for bit.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "train/prepared_cache.h"
#include "train/stage2_model.h"

namespace mvhr::train {

// What the loops read of a training scene, and nothing else: the views' cameras, images, person masks, valid
// pixels (and, with `instances`, the 2D instance maps), the tokens' features and positions, the neighbour graph, the
// tokens' labels. The backbone maps, the token set's own copy, the ground truth and the detections are released.
void keep_loop_fields(Stage1Scene& s, bool instances = false);
// Stage 2's: the stage-1 fields with the instance maps, the samples, the 3D labels, the instance pixels.
void keep_loop_fields(Stage2Scene& s);

// A scene as its loop reads it, as bytes and back (8-bit images and 0/1 masks stored as bytes, read back as the
// same floats). Throws std::runtime_error naming `source` on a truncated or inconsistent blob.
std::string serialize_loop_scene(const Stage1Scene& s);
std::string serialize_loop_scene(const Stage2Scene& s);
Stage1Scene deserialize_stage1_scene(std::span<const char> bytes, const std::string& source);
Stage2Scene deserialize_stage2_scene(std::span<const char> bytes, const std::string& source);

// What a stage reads of every training scene before its loop (kept in the entry's header).
struct LoopSceneSummary {
  std::string name;
  std::int64_t tokens = 0, token_features = 0, sample_features = 0;  // sample_features: stage 2's, else 0
};
LoopSceneSummary summarise(const Stage1Scene& s);
LoopSceneSummary summarise(const Stage2Scene& s);

// The cache key of stage 1 or 2's scenes: a hash of the stage, the layout version, the options that shape the
// preparation (data.dir, data.min_confidence and data.registration; the model spec's fusion part and, for stage 2,
// its sampling part without tau_h) and the training scenes' files (train/byte_layout.h). The loop's, the loss's and
// the evaluation's options play no part, nor do timestamps or the thread count.
std::string loop_scenes_key(int stage, const DataOptions& data, const ModelSpec& spec,
                            const std::vector<std::string>& names);

// The training scenes of one process (its shard's, by position), prepared or found in the cache at construction (in
// parallel on the configured threads, with progress), then handed to the loop.
template <class T>
class LoopScenes {
 public:
  using Make = std::function<T(const std::string& scene_dir)>;
  // `who` names the stage in the log; `key`: loop_scenes_key over every rank's training scenes (one folder for
  // all); `batch`: the loop's batch size (for the reader's capacity).
  LoopScenes(const std::string& who, const LoopScenesOptions& options, const std::string& out_dir,
             const std::string& key, const std::string& dataset_dir, std::vector<std::string> names, const Make& make,
             std::size_t batch);
  ~LoopScenes();
  std::size_t size() const { return names_.size(); }
  const LoopSceneSummary& summary(std::size_t i) const { return summaries_[i]; }
  // The positions the loop asks for next, first first (read ahead when streamed).
  void read_ahead(const std::vector<int>& upcoming);
  std::shared_ptr<const T> get(int i);
  // The scene of the loop's step on training scene k (`local`: ShardedNames::local, a scene's position here), after
  // asking the reader for it and the loop's next read_ahead scenes.
  std::shared_ptr<const T> for_step(const TrainLoop& loop, int k, const std::vector<int>& local);
  // A line for the log after the loop: how many reads the cache served and the most scenes held at once.
  std::string reads_report() const;
  std::size_t peak_resident() const;  // the most scenes the reader held at once (0 in memory)
  bool streamed() const { return streamed_ != nullptr; }
  // Releases the scenes and the reader (the summaries stay).
  void clear();

 private:
  std::vector<std::string> names_;
  std::size_t read_ahead_;
  std::vector<LoopSceneSummary> summaries_;
  std::vector<T> held_;  // in memory (cache off)
  std::unique_ptr<PreparedCache> cache_;
  std::unique_ptr<StreamedScenesOf<T>> streamed_;
};
extern template class LoopScenes<Stage1Scene>;
extern template class LoopScenes<Stage2Scene>;

}  // namespace mvhr::train
