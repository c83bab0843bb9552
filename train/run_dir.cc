#include "train/run_dir.h"

#include <omp.h>
#include <yaml-cpp/yaml.h>

#include <Eigen/Core>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <sstream>
#include <stdexcept>

#include "mvhr_git_revision.h"  // generated at build time (cmake/git_revision.cmake)
#include "util/atomic_file.h"

namespace mvhr::train {

namespace fs = std::filesystem;

RunDir::RunDir(std::string path, bool resume) : path_(std::move(path)) {
  std::error_code ec;
  fs::create_directories(path_, ec);
  if (ec) throw std::runtime_error(path_ + ": cannot create the run folder: " + ec.message());
  const std::string log_path = file("log.jsonl");
  if (!resume && fs::exists(log_path))
    throw std::runtime_error(path_ +
                             ": holds an earlier run (log.jsonl exists); pass --resume to continue it, or "
                             "choose another name/out_dir");
  log_.open(log_path, std::ios::app);
  if (!log_) throw std::runtime_error(log_path + ": cannot open for appending");
}

void RunDir::write_config(const std::string& resolved_yaml, const std::string& config_hash) const {
  write_file_atomic(file("config.yaml"), "# resolved config, hash " + config_hash + "\n" + resolved_yaml);
}

void RunDir::write_provenance(std::int64_t seed, int threads, const nlohmann::json& extra) const {
  const auto now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  char when[64];
  std::strftime(when, sizeof when, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  nlohmann::json p = {{"git_revision", git_revision()},
                      {"seed", seed},
                      {"threads", threads},
                      {"omp_max_threads", omp_get_max_threads()},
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
