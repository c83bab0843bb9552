// Google Benchmark for the SMPL cases (same code as `mvhr bench smpl`).
//   build/smpl_benchmark --benchmark_filter=lbs_p4_train
#include <benchmark/benchmark.h>

#include "bench/alloc_counter.h"
#include "bench/bench_util.h"
#include "bench/smpl/smpl_cases.h"

namespace {

void run_case(benchmark::State& state, const std::string& name) {
  mvhr::bench::set_threads(2);
  auto step = mvhr::bench::make_smpl_case(name);
  step();  // warm-up: first touch of the arena and Eigen's buffers
  step();
  const auto a0 = mvhr::bench::allocation_count();
  for (auto _ : state) {
    step();
    benchmark::ClobberMemory();
  }
  state.counters["allocs_per_step"] =
      benchmark::Counter(double(mvhr::bench::allocation_count() - a0) / double(state.iterations()));
}

}  // namespace

int main(int argc, char** argv) {
  for (const std::string& name : mvhr::bench::smpl_case_names())
    benchmark::RegisterBenchmark(name.c_str(), [name](benchmark::State& s) { run_case(s, name); })
        ->Unit(benchmark::kMillisecond)
        ->MinWarmUpTime(0.2)
        ->UseRealTime();
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
