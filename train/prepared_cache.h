// Prepared training scenes on disk, and the training loop's reader of them (stage 3's here; the layouts of stages 1
// and 2 in train/loop_scenes.h).
//
// What stage 3 computes per training scene before its loop (the frozen stage-2 outputs: enhanced tokens, human
// confidences, clusters, samples; the ground-truth targets) is written once per scene into a cache folder keyed by
// everything it depends on, then read back in the order the loop asks for the scenes, a few scenes ahead on a
// worker thread. The scenes in memory are bounded by the read-ahead, not by the dataset.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "train/stage3_scene.h"

namespace mvhr::train {

// What the stage reads of every training scene before its loop, stored beside the scene so that it is read
// without the scene.
struct PreparedSummary {
  std::string name;  // the scene's own name (scene.json)
  int views = 0;
  int token_features = 0, sample_features = 0;         // the stage-2 scene's widths the stage-3 networks are built for
  double inv_frame_scale = 0;                          // 1 / frame.s
  Eigen::Matrix3d root_sum = Eigen::Matrix3d::Zero();  // Σ over persons with SMPL of frame.Rᵀ · root (true world)
  bool has_smpl = false;
  double labelled_tokens = 0, human_tokens = 0, persons = 0;  // tokens with a 3D label, h > τ_h, persons labelled
};
// Of a prepared scene; token_features and sample_features are the caller's (they are the stage-2 scene's).
PreparedSummary summarise(const Stage3Scene& s, double tau_h);
// A summary as JSON and back (std::out_of_range / std::runtime_error on a malformed one).
nlohmann::json prepared_summary_json(const PreparedSummary& s);
PreparedSummary prepared_summary_from_json(const nlohmann::json& j);

// A prepared scene as bytes (a versioned little-endian layout of every field) and back. Throws std::runtime_error
// naming `source` on a truncated or inconsistent blob.
std::string serialize_scene(const Stage3Scene& s);
Stage3Scene deserialize_scene(std::span<const char> bytes, const std::string& source);

// <root>/<key>/<scene>.scene: one file per prepared scene (header: magic, layout version, key, summary, payload
// size and checksum; then the payload). Written atomically; several processes may fill one folder.
class PreparedCache {
 public:
  static constexpr std::uint32_t kStage3Layout = 3;
  // `layout`: the version of the payload layout the entries carry (each kind of prepared scene has its own).
  PreparedCache(const std::string& root, std::string key, std::uint32_t layout = kStage3Layout);
  const std::string& dir() const { return dir_; }
  const std::string& key() const { return key_; }
  std::string path(const std::string& scene) const;
  // The entry's summary (reads the header only) and the scene, when the entry exists and is intact; nullopt when
  // it is absent. A corrupt entry (wrong magic, key, size or checksum, or a payload that does not parse) is
  // removed with a warning naming it and reported absent, so that it is prepared again. `remove_corrupt` false:
  // reported absent only, the file left to the process that prepares the scene again (in a job of several ranks
  // the owner of a scene may already have put a good entry where another rank read a corrupt one).
  std::optional<PreparedSummary> summary(const std::string& scene, bool remove_corrupt = true) const;
  // `verify`: check the payload's checksum (the header is always checked); a reader that has verified an entry once
  // may skip it on later reads of the same file in the same process.
  std::optional<Stage3Scene> load(const std::string& scene, bool verify = true) const;
  void store(const std::string& scene, const Stage3Scene& s, const PreparedSummary& summary) const;

  // The same for any kind of prepared scene: its summary as JSON, its payload decoded by `decode` (which throws
  // std::runtime_error for a payload that does not parse: the entry is then corrupt), its payload stored.
  std::optional<nlohmann::json> summary_json(const std::string& scene, bool remove_corrupt = true) const;
  template <class T>
  std::optional<T> load_as(const std::string& scene, bool verify,
                           const std::function<T(std::span<const char>, const std::string&)>& decode) const {
    std::optional<T> out;
    with_payload(scene, verify, [&](std::span<const char> b, const std::string& source) { out = decode(b, source); });
    return out;
  }
  void store_payload(const std::string& scene, const std::string& payload, const nlohmann::json& summary) const;

 private:
  // Calls `use` with the entry's payload; false when the entry is absent or corrupt (removed).
  bool with_payload(const std::string& scene, bool verify,
                    const std::function<void(std::span<const char>, const std::string&)>& use) const;
  void discard(const std::string& path, const std::string& why) const;  // warns (the first few) and removes
  std::string dir_, key_;
  std::uint32_t layout_;
  mutable std::atomic<int> discarded_{0};
};

// The cache key: a hash of the layout version, the bytes of the stage-2 checkpoint (init_from), the options that
// shape the preparation (the resolved config without the sections only the loop and the evaluation read; of the
// loss, the targets' frame and whether the silhouette term is on), and the training scenes: every file's name and
// size, the contents of its JSON files and the first and last 4 KiB of the others. Timestamps play no part, nor
// does the thread count (a prepared scene is the same for any).
std::string prepared_cache_key(const Stage3Options& o, const std::vector<std::string>& names);

// The training scenes in the loop's order, read from the cache by a worker thread ahead of the loop. At most
// `capacity` scenes are held (the ones asked for ahead and the most recently used); get() blocks until its scene
// is read. `decode` turns an entry's payload into a scene (for Stage3Scene it may be left empty: deserialize_scene).
// An entry found missing or corrupt while training (it is removed with a warning) is made again by `remake` (its
// scene's index; it stores the entry again) when one is given, else get() throws naming it.
template <class T>
class StreamedScenesOf {
 public:
  using Decode = std::function<T(std::span<const char>, const std::string&)>;
  using Remake = std::function<T(int)>;
  StreamedScenesOf(const PreparedCache& cache, std::vector<std::string> names, std::size_t capacity, Decode decode = {},
                   Remake remake = {});
  ~StreamedScenesOf();
  StreamedScenesOf(const StreamedScenesOf&) = delete;
  StreamedScenesOf& operator=(const StreamedScenesOf&) = delete;

  std::size_t size() const { return names_.size(); }
  // The scenes the loop will ask for next, first first: read ahead, up to the capacity.
  void read_ahead(const std::vector<int>& upcoming);
  std::shared_ptr<const T> get(int k);
  std::size_t peak_resident() const;  // the most scenes held at once (one more is in memory while it is read)
  std::size_t reads() const;          // scenes read from disk so far

 private:
  void worker();
  std::shared_ptr<const T> read(int k) const;
  void evict_locked();
  void hold_locked(int k, std::shared_ptr<const T> s);  // a scene just read: held, counted, then evict

  const PreparedCache& cache_;
  std::vector<std::string> names_;
  std::size_t capacity_;
  Decode decode_;
  Remake remake_;
  mutable std::mutex mu_;
  std::condition_variable cv_, ready_;
  std::deque<int> wanted_;                        // to read, in order
  std::set<int> ahead_;                           // the scenes asked for next: never evicted
  std::map<int, std::shared_ptr<const T>> held_;  // read
  std::map<int, std::uint64_t> last_use_;
  std::vector<int> pending_;            // being read by the worker
  mutable std::vector<char> verified_;  // per scene: its checksum was checked by an earlier read
  std::uint64_t clock_ = 0;
  std::size_t peak_ = 0, reads_ = 0;
  std::exception_ptr error_;
  bool stop_ = false;
  std::thread thread_;
};
using StreamedScenes = StreamedScenesOf<Stage3Scene>;
extern template class StreamedScenesOf<Stage3Scene>;

}  // namespace mvhr::train
