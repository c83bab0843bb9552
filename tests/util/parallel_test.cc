// util/parallel.h: every index runs once, and the exception of the lowest failing index comes out.
#include "util/parallel.h"

#include <gtest/gtest.h>
#include <omp.h>

#include <atomic>
#include <stdexcept>
#include <string>
#include <vector>

namespace mvhr {
namespace {

TEST(ParallelFor, RunsEveryIndexOnce) {
  omp_set_num_threads(2);
  std::vector<std::atomic<int>> runs(1000);
  parallel_for(runs.size(), [&](std::size_t k) { ++runs[k]; });
  for (std::size_t k = 0; k < runs.size(); ++k) EXPECT_EQ(runs[k].load(), 1) << k;
  parallel_for(0, [&](std::size_t) { FAIL() << "no index to run"; });
}

TEST(ParallelFor, RethrowsTheLowestFailingIndexAfterRunningTheRest) {
  omp_set_num_threads(2);
  for (int rep = 0; rep < 20; ++rep) {
    std::atomic<int> ran{0};
    try {
      parallel_for(64, [&](std::size_t k) {
        ++ran;
        if (k % 10 == 7) throw std::runtime_error("index " + std::to_string(k));
      });
      FAIL() << "no exception";
    } catch (const std::runtime_error& e) {
      EXPECT_STREQ(e.what(), "index 7");
    }
    EXPECT_EQ(ran.load(), 64);
  }
}

}  // namespace
}  // namespace mvhr
