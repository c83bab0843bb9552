// Google Benchmark for the SMPL cases (same code as `mvhr bench smpl`).
//   build/smpl_benchmark --benchmark_filter=lbs_p4_train
#include "bench/gbench_cases.h"
#include "bench/smpl/smpl_cases.h"

int main(int argc, char** argv) {
  return mvhr::bench::run_gbench_cases(argc, argv, mvhr::bench::smpl_case_names(), mvhr::bench::make_smpl_case);
}
