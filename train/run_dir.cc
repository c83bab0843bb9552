#include "train/run_dir.h"

#include <fcntl.h>
#include <omp.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <Eigen/Core>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <sstream>
#include <stdexcept>

#include "mvhr_git_revision.h"  // generated at build time (cmake/git_revision.cmake)
#include "util/atomic_file.h"
#include "util/log.h"
#include "util/mpi.h"

namespace mvhr::train {

namespace fs = std::filesystem;

RunDir::RunDir(std::string path, bool resume) : path_(std::move(path)), follower_(!mpi::is_root()) {
  if (follower_) {  // rank 0 owns the folder; the others only read its checkpoint
    const bool has_checkpoint = fs::exists(checkpoint_path());
    if (!resume && has_checkpoint)
      throw std::runtime_error(path_ +
                               ": holds an earlier run (checkpoint.ckpt exists); pass --resume to continue it, or "
                               "choose another name/out_dir");
    resuming_ = resume && has_checkpoint;
    return;
  }
  std::error_code ec;
  fs::create_directories(path_, ec);
  if (ec) throw std::runtime_error(path_ + ": cannot create the run folder: " + ec.message());
  lock();
  try {
    remove_stale_temporaries();
    const std::string log_path = file("log.jsonl");
    const bool has_checkpoint = fs::exists(checkpoint_path());
    if (resume && !has_checkpoint) {
      MVHR_LOG(WARN) << path_
                     << ": no checkpoint to resume from (the run stopped before its first one); starting it "
                        "afresh";
      start_log_afresh();
    } else if (!resume && has_checkpoint) {
      throw std::runtime_error(path_ +
                               ": holds an earlier run (checkpoint.ckpt exists); pass --resume to continue it, or "
                               "choose another name/out_dir");
    } else if (!resume && fs::exists(log_path)) {
      MVHR_LOG(WARN) << path_ << ": holds a run that stopped before its first checkpoint; starting it afresh";
      start_log_afresh();
    }
    resuming_ = resume && has_checkpoint;
    log_.open(log_path, std::ios::app);
    if (!log_) throw std::runtime_error(log_path + ": cannot open for appending");
  } catch (...) {
    ::close(lock_fd_);
    throw;
  }
}

RunDir::RunDir(RunDir&& other) noexcept
    : path_(std::move(other.path_)),
      log_(std::move(other.log_)),
      lock_fd_(other.lock_fd_),
      resuming_(other.resuming_),
      follower_(other.follower_) {
  other.lock_fd_ = -1;
}

RunDir::~RunDir() {
  if (lock_fd_ >= 0) ::close(lock_fd_);  // releases the flock
}

void RunDir::lock() {
  const std::string lock_path = file("run.lock");
  lock_fd_ = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock_fd_ < 0) throw std::runtime_error(lock_path + ": cannot open the run's lock file: " + std::strerror(errno));
  if (::flock(lock_fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    std::string holder;
    char buf[512];
    const ssize_t n = ::pread(lock_fd_, buf, sizeof buf - 1, 0);
    if (n > 0) holder.assign(buf, std::size_t(n));
    while (!holder.empty() && (holder.back() == '\n' || holder.back() == '\0')) holder.pop_back();
    ::close(lock_fd_);
    lock_fd_ = -1;
    if (err == EWOULDBLOCK)
      throw std::runtime_error(path_ + ": the run folder is in use by another mvhr process (" +
                               (holder.empty() ? std::string("holder unknown") : holder) +
                               "); wait for it to finish or stop it first");
    throw std::runtime_error(lock_path + ": cannot lock: " + std::strerror(err));
  }
  // Name the holder for whoever finds the folder locked: pid, start time and command line.
  std::string cmd;
  try {
    cmd = read_file("/proc/self/cmdline", 1 << 16);
  } catch (const std::exception&) {
  }
  for (char& c : cmd)
    if (c == '\0') c = ' ';
  while (!cmd.empty() && cmd.back() == ' ') cmd.pop_back();
  const auto now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  char when[64];
  std::strftime(when, sizeof when, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  const std::string text =
      "pid " + std::to_string(::getpid()) + " since " + when + (cmd.empty() ? "" : ": " + cmd.substr(0, 300)) + "\n";
  if (::ftruncate(lock_fd_, 0) != 0 || ::pwrite(lock_fd_, text.data(), text.size(), 0) != ssize_t(text.size()))
    MVHR_LOG(WARN) << lock_path << ": cannot record the lock holder: " << std::strerror(errno);
}

void RunDir::remove_stale_temporaries() const {
  // write_file_atomic and write_exr write <target>.tmp.<pid>[.exr] and rename it; a killed process leaves it.
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(path_, ec); !ec && it != fs::recursive_directory_iterator();
       it.increment(ec)) {
    if (it.depth() > 2) it.disable_recursion_pending();
    const std::string name = it->path().filename().string();
    const std::size_t at = name.rfind(".tmp.");
    if (at == std::string::npos || !it->is_regular_file()) continue;
    std::string digits = name.substr(at + 5);
    if (digits.size() > 4 && digits.compare(digits.size() - 4, 4, ".exr") == 0) digits.resize(digits.size() - 4);
    if (digits.empty() || digits.size() > 9 || digits.find_first_not_of("0123456789") != std::string::npos) continue;
    const pid_t pid = pid_t(std::stol(digits));
    if (pid == ::getpid() || ::kill(pid, 0) == 0 || errno != ESRCH) continue;  // alive (or not ours to judge)
    std::error_code rm;
    if (fs::remove(it->path(), rm))
      MVHR_LOG(INFO) << it->path().string() << ": removed (a temporary file of process " << pid << ", which is gone)";
  }
}

void RunDir::start_log_afresh() {
  std::error_code ec;
  fs::remove(file("log.jsonl"), ec);
}

void RunDir::truncate_log(std::int64_t step) {
  if (follower_) return;
  const std::string log_path = file("log.jsonl");
  log_.close();
  std::string text;
  if (fs::exists(log_path)) text = read_file(log_path);
  // Keep the lines up to the last record of a step <= `step`; drop what follows (steps the resumed run logs again,
  // records of its end, a line torn by a kill).
  std::size_t keep = 0, pos = 0;
  while (pos < text.size()) {
    const std::size_t nl = text.find('\n', pos);
    if (nl == std::string::npos) break;  // a torn last line
    const nlohmann::json rec = nlohmann::json::parse(text.substr(pos, nl - pos), nullptr, false);
    if (rec.is_discarded()) break;
    if (rec.is_object() && rec.contains("step") && rec["step"].is_number_integer()) {
      if (rec["step"].get<std::int64_t>() > step) break;
      keep = nl + 1;
    }
    pos = nl + 1;
  }
  if (keep != text.size()) write_file_atomic(log_path, std::string_view(text).substr(0, keep));
  log_.open(log_path, std::ios::app);
  if (!log_) throw std::runtime_error(log_path + ": cannot open for appending");
}

std::string RunDir::last_checkpoint_note() const {
  return fs::exists(checkpoint_path()) ? "the last good checkpoint is " + checkpoint_path()
                                       : "no checkpoint was written yet";
}

void RunDir::write_config(const std::string& resolved_yaml, const std::string& config_hash) const {
  if (follower_) return;
  write_file_atomic(file("config.yaml"), "# resolved config, hash " + config_hash + "\n" + resolved_yaml);
}

void RunDir::write_provenance(std::int64_t seed, int threads, const nlohmann::json& extra) const {
  if (follower_) return;
  const auto now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  char when[64];
  std::strftime(when, sizeof when, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  nlohmann::json p = {{"git_revision", git_revision()},
                      {"seed", seed},
                      {"threads", threads},
                      {"omp_max_threads", omp_get_max_threads()},
                      {"ranks", mpi::size()},
                      {"compiler", std::string("gcc ") + __VERSION__},
                      {"eigen", std::to_string(EIGEN_WORLD_VERSION) + "." + std::to_string(EIGEN_MAJOR_VERSION) + "." +
                                    std::to_string(EIGEN_MINOR_VERSION)},
                      {"eigen_simd", Eigen::SimdInstructionSetsInUse()},
                      {"nlohmann_json",
                       std::to_string(NLOHMANN_JSON_VERSION_MAJOR) + "." + std::to_string(NLOHMANN_JSON_VERSION_MINOR)},
                      {"written", when}};
  for (auto& [k, v] : extra.items()) p[k] = v;
  write_file_atomic(file("provenance.json"), p.dump(1) + "\n");
}

void RunDir::log(const nlohmann::json& record) {
  if (follower_) return;
  log_ << record.dump() << '\n';
  log_.flush();
}

std::string git_revision() { return MVHR_GIT_REVISION; }

namespace {
std::atomic<int> g_stop{0};
struct sigaction g_old_int, g_old_term;
void on_signal(int sig) {
  if (g_stop.fetch_add(1) >= 1) {  // second signal: default behaviour
    std::signal(sig, SIG_DFL);
    std::raise(sig);
  }
}
}  // namespace

StopSignal::StopSignal() {
  g_stop = 0;
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, &g_old_int);
  sigaction(SIGTERM, &sa, &g_old_term);
}

StopSignal::~StopSignal() {
  sigaction(SIGINT, &g_old_int, nullptr);
  sigaction(SIGTERM, &g_old_term, nullptr);
}

bool StopSignal::requested() const { return g_stop.load() > 0; }

}  // namespace mvhr::train
