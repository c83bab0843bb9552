// OpenMP loops that keep results independent of the thread count: parallel_for hands out disjoint index ranges
// (each output element is written by one thread, so the partition does not change any value), and parallel_sum
// adds partials over blocks that depend only on the problem size, in block order, so a reduction is bit-identical
// for any OMP_NUM_THREADS. (Eigen's parallel GEMM, used by matmul/linear, chooses its blocking from the thread
// count: those results are bit-identical run to run for a fixed thread count, not across thread counts.) This header is
// the one place where OpenMP pragmas appear outside .cc files (the loops are templates).
#pragma once

#include <omp.h>

#include <algorithm>
#include <cstdint>

namespace mvhr::ad {

using Index = std::int64_t;

// Work below this many scalar operations stays on one thread.
constexpr Index kParallelGrain = Index(1) << 15;

inline bool parallel_worthwhile(Index work) {
  return work > kParallelGrain && !omp_in_parallel() && omp_get_max_threads() > 1;
}

// f(begin, end) over [0, n) in contiguous blocks (8 per thread, for balance); `cost` is the work per index (in
// scalar operations). f must write disjoint outputs for disjoint ranges.
template <class F>
void parallel_for(Index n, Index cost, F&& f) {
  if (n <= 0) return;
  if (!parallel_worthwhile(n * std::max<Index>(cost, 1))) {
    f(Index(0), n);
    return;
  }
  const Index nblocks = std::min<Index>(n, 8 * Index(omp_get_max_threads()));
  const Index block = (n + nblocks - 1) / nblocks;
#pragma omp parallel for schedule(static)
  for (Index b = 0; b < nblocks; ++b) {
    const Index s = b * block, e = std::min(n, s + block);
    if (s < e) f(s, e);
  }
}

// Number of blocks a deterministic reduction over n items uses (a function of n only).
inline Index reduction_blocks(Index n) { return std::clamp<Index>(n / 4096, 1, 64); }

// Sum of partial(begin, end) over fixed blocks of [0, n), added in block order: deterministic for any thread count.
template <class Acc, class F>
Acc parallel_sum(Index n, F&& partial) {
  if (n <= 0) return Acc(0);
  const Index nb = reduction_blocks(n);
  const Index block = (n + nb - 1) / nb;
  Acc parts[64];
  auto run_block = [&](Index b) {
    const Index s = b * block, e = std::min(n, s + block);
    parts[b] = s < e ? partial(s, e) : Acc(0);
  };
  if (parallel_worthwhile(n)) {
#pragma omp parallel for schedule(static)
    for (Index b = 0; b < nb; ++b) run_block(b);
  } else {  // no OpenMP region at all (libgomp would allocate a team even for if(false))
    for (Index b = 0; b < nb; ++b) run_block(b);
  }
  Acc total = Acc(0);
  for (Index b = 0; b < nb; ++b) total += parts[b];
  return total;
}

}  // namespace mvhr::ad
