// A run folder (runs/<name>/): resolved config, provenance, JSONL log, checkpoints; plus the Ctrl-C stop flag.
#pragma once

#include <csignal>
#include <cstdint>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

namespace mvhr::train {

// A run folder defends itself: it is locked for the RunDir's lifetime (flock on run.lock, which names the holder),
// temporary files that killed processes left behind are removed, and a run that stopped before its first
// checkpoint starts afresh instead of blocking both a restart and a resume.
class RunDir {
 public:
  // Creates `path` (and parents) and locks it; std::runtime_error naming the holder when another process has it.
  // resume = true continues from checkpoint.ckpt, appending to log.jsonl; when there is no checkpoint yet the run
  // starts afresh (with a warning) and resuming() is false. resume = false refuses a folder that holds a checkpoint
  // (refusing to mix runs); a folder with a log but no checkpoint starts afresh, saying so.
  // In a job of several ranks only rank 0 owns the folder (creates and locks it, writes config, provenance, log
  // and checkpoints); on the other ranks a RunDir only answers where its files are and whether it resumes.
  RunDir(std::string path, bool resume);
  ~RunDir();
  RunDir(RunDir&& other) noexcept;
  RunDir(const RunDir&) = delete;
  RunDir& operator=(const RunDir&) = delete;
  RunDir& operator=(RunDir&&) = delete;
  // True when the run continues from its checkpoint (resume was asked for and there is one).
  bool resuming() const { return resuming_; }
  // On resume: drops the log records of steps after `step` (the checkpoint's), which the resumed run writes again,
  // and a torn last line.
  void truncate_log(std::int64_t step);
  // "the last good checkpoint is <path>", or "no checkpoint was written yet", for messages that stop a run.
  std::string last_checkpoint_note() const;
  const std::string& path() const { return path_; }
  std::string file(const std::string& name) const { return path_ + "/" + name; }
  // config.yaml (atomic) and provenance.json: git commit, seed, threads, ranks, compiler, library versions, time.
  void write_config(const std::string& resolved_yaml, const std::string& config_hash) const;
  void write_provenance(std::int64_t seed, int threads, const nlohmann::json& extra = {}) const;
  // One JSON object per line in log.jsonl, flushed.
  void log(const nlohmann::json& record);
  std::string checkpoint_path() const { return file("checkpoint.ckpt"); }

 private:
  void lock();
  void remove_stale_temporaries() const;
  void start_log_afresh();

  std::string path_;
  std::ofstream log_;
  int lock_fd_ = -1;
  bool resuming_ = false;
  bool follower_ = false;  // a rank other than 0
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
