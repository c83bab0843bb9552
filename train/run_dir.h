// A run folder (runs/<name>/): resolved config, provenance, JSONL log, checkpoints; plus the Ctrl-C stop flag.
#pragma once

#include <csignal>
#include <cstdint>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

namespace mvhr::train {

class RunDir {
 public:
  // Creates `path` (and parents). With resume = false an existing log.jsonl is an error (refusing to mix runs);
  // with resume = true it is appended to.
  RunDir(std::string path, bool resume);
  const std::string& path() const { return path_; }
  std::string file(const std::string& name) const { return path_ + "/" + name; }
  // config.yaml (atomic) and provenance.json: git commit, seed, threads, compiler, library versions, time.
  void write_config(const std::string& resolved_yaml, const std::string& config_hash) const;
  void write_provenance(std::int64_t seed, int threads, const nlohmann::json& extra = {}) const;
  // One JSON object per line in log.jsonl, flushed.
  void log(const nlohmann::json& record);
  std::string checkpoint_path() const { return file("checkpoint.ckpt"); }

 private:
  std::string path_;
  std::ofstream log_;
};

// The source revision the binary was built from ("unknown" outside a git checkout).
std::string git_revision();

// Ctrl-C (SIGINT) and SIGTERM set a flag instead of killing the process, so a training loop can write a
// checkpoint and exit cleanly. A second Ctrl-C kills as usual.
class StopSignal {
 public:
  StopSignal();
  ~StopSignal();
  StopSignal(const StopSignal&) = delete;
  StopSignal& operator=(const StopSignal&) = delete;
  bool requested() const;
};

}  // namespace mvhr::train
