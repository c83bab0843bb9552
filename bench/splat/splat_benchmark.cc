// Google Benchmark for the rasterizer cases (same code as `mvhr bench splat`).
//   build/splat_benchmark --benchmark_filter=random256_n50000_c3
#include <benchmark/benchmark.h>

#include "bench/alloc_counter.h"
#include "bench/bench_util.h"
#include "bench/splat/splat_cases.h"

namespace {

void run_case(benchmark::State& state, const mvhr::bench::SplatCaseSpec& spec, bool backward) {
  mvhr::bench::set_threads(2);
  mvhr::bench::SplatCase c(spec);
  c.forward_backward();  // warm-up: first touch of the tape's arena
  c.forward_backward();
  const auto a0 = mvhr::bench::allocation_count();
  for (auto _ : state) {
    if (backward)
      c.forward_backward();
    else
      c.forward_only();
    benchmark::ClobberMemory();
  }
  state.counters["allocs_per_step"] =
      benchmark::Counter(double(mvhr::bench::allocation_count() - a0) / double(state.iterations()));
}

}  // namespace

int main(int argc, char** argv) {
  for (const auto& spec : mvhr::bench::default_splat_cases()) {
    for (bool bwd : {false, true}) {
      const std::string name = spec.name + (bwd ? "_forward_backward" : "_forward");
      benchmark::RegisterBenchmark(name.c_str(), [spec, bwd](benchmark::State& s) { run_case(s, spec, bwd); })
          ->Unit(benchmark::kMillisecond)
          ->UseRealTime();
    }
  }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
