#include "bench/bench_util.h"

#include <omp.h>
#include <unistd.h>

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <fstream>
#include <sstream>
#include <vector>

#include "bench/alloc_counter.h"

namespace mvhr::bench {

namespace {
long long busy_ticks() {  // user+nice+system+irq+softirq+steal over all CPUs
  std::ifstream f("/proc/stat");
  std::string cpu;
  long long v[8] = {0};
  f >> cpu;
  for (auto& x : v) f >> x;
  return v[0] + v[1] + v[2] + v[5] + v[6] + v[7];
}
long long own_ticks() {  // utime + stime of this process
  std::ifstream f("/proc/self/stat");
  std::string s((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  std::istringstream in(s.substr(s.rfind(')') + 2));
  std::string tok;
  long long ut = 0, st = 0;
  for (int i = 3; i <= 15; ++i) {
    in >> tok;
    if (i == 14) ut = std::stoll(tok);
    if (i == 15) st = std::stoll(tok);
  }
  return ut + st;
}
}  // namespace

nlohmann::json Timing::to_json() const {
  return {{"name", name},
          {"median_ms", median_ms},
          {"min_ms", min_ms},
          {"max_ms", max_ms},
          {"reps", reps},
          {"allocations_per_rep", allocations_per_rep},
          {"foreign_load_cores", foreign_load_cores},
          {"threads", omp_get_max_threads()}};
}

Timing time_it(const std::string& name, const std::function<void()>& fn, int reps, int warmup) {
  for (int i = 0; i < warmup; ++i) fn();
  std::vector<double> ts;
  const auto b0 = busy_ticks(), o0 = own_ticks();
  const auto a0 = allocation_count();
  const auto w0 = std::chrono::steady_clock::now();
  for (int r = 0; r < reps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    fn();
    ts.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
  Timing t;
  t.name = name;
  t.reps = reps;
  t.allocations_per_rep = double(allocation_count() - a0) / std::max(reps, 1);
  t.foreign_load_cores =
      double((busy_ticks() - b0) - (own_ticks() - o0)) / double(sysconf(_SC_CLK_TCK)) / std::max(wall, 1e-9);
  std::sort(ts.begin(), ts.end());
  t.median_ms = ts[ts.size() / 2];
  t.min_ms = ts.front();
  t.max_ms = ts.back();
  return t;
}

void set_threads(int threads) {
  if (threads <= 0) return;
  omp_set_num_threads(threads);
  Eigen::setNbThreads(threads);
}

}  // namespace mvhr::bench
