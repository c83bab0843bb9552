// Registers named step closures with Google Benchmark (2 threads, two warm-up steps, allocations per step) and runs
// them: the main() of every bench/<module>/<x>_benchmark.cc. Header-only so mvhr itself does not link benchmark.
#pragma once

#include <benchmark/benchmark.h>

#include <functional>
#include <string>
#include <vector>

#include "bench/alloc_counter.h"
#include "bench/bench_util.h"

namespace mvhr::bench {

inline int run_gbench_cases(int argc, char** argv, const std::vector<std::string>& names,
                            const std::function<std::function<void()>(const std::string&)>& make) {
  for (const std::string& name : names)
    benchmark::RegisterBenchmark(name.c_str(),
                                 [name, make](benchmark::State& state) {
                                   set_threads(2);
                                   auto step = make(name);
                                   step();  // warm-up: first touch of the arena and Eigen's buffers
                                   step();
                                   const auto a0 = allocation_count();
                                   for (auto _ : state) {
                                     step();
                                     benchmark::ClobberMemory();
                                   }
                                   state.counters["allocs_per_step"] =
                                       benchmark::Counter(double(allocation_count() - a0) / double(state.iterations()));
                                 })
        ->Unit(benchmark::kMillisecond)
        ->MinWarmUpTime(0.2)
        ->UseRealTime();
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}

}  // namespace mvhr::bench
