// Google Benchmark for the autodiff cases (same code as `mvhr bench autodiff`).
//   build/autodiff_benchmark --benchmark_filter=mlp65536_train
#include "bench/autodiff/autodiff_cases.h"
#include "bench/gbench_cases.h"

int main(int argc, char** argv) {
  return mvhr::bench::run_gbench_cases(argc, argv, mvhr::bench::autodiff_case_names(), mvhr::bench::make_autodiff_case);
}
