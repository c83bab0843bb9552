// Shared timing harness for `mvhr bench` and the Google Benchmark programs: warm-up, median of repetitions,
// allocations per repetition, and the CPU other processes used meanwhile (the machines may be shared).
#pragma once

#include <cstdint>
#include <functional>
#include <string>

#include <nlohmann/json.hpp>

namespace mvhr::bench {

struct Timing {
  std::string name;
  double median_ms = 0, min_ms = 0, max_ms = 0;
  int reps = 0;
  double allocations_per_rep = 0;  // heap allocations (malloc family) per repetition, whole process
  double foreign_load_cores = 0;   // average cores used by other processes during the repetitions
  nlohmann::json to_json() const;
};

// Runs fn `warmup` times, then `reps` timed times.
Timing time_it(const std::string& name, const std::function<void()>& fn, int reps, int warmup = 2);

// Sets OpenMP's and Eigen's thread counts (0 = leave as they are).
void set_threads(int threads);

}  // namespace mvhr::bench
