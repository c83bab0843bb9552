// util/hungarian: minimum-cost assignment against brute force over permutations.
#include "util/hungarian.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <stdexcept>

namespace mvhr {
namespace {

TEST(Hungarian, MatchesBruteForceOnRandomRectangularMatrices) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0, 10);
  for (int trial = 0; trial < 40; ++trial) {
    const int R = 1 + int(rng() % 5), C = 1 + int(rng() % 5);
    Eigen::MatrixXd c(R, C);
    for (int i = 0; i < R; ++i)
      for (int j = 0; j < C; ++j) c(i, j) = u(rng);
    const std::vector<int> a = hungarian(c);
    double got = 0;
    int assigned = 0;
    for (int i = 0; i < R; ++i)
      if (a[std::size_t(i)] >= 0) {
        got += c(i, a[std::size_t(i)]);
        ++assigned;
      }
    EXPECT_EQ(assigned, std::min(R, C));
    // Brute force over permutations of the larger side.
    const int n = std::max(R, C);
    std::vector<int> perm(static_cast<std::size_t>(n));
    std::iota(perm.begin(), perm.end(), 0);
    double best = 1e300;
    do {
      double s = 0;
      for (int i = 0; i < R; ++i)
        if (perm[std::size_t(i)] < C) s += c(i, perm[std::size_t(i)]);
      best = std::min(best, s);
    } while (std::next_permutation(perm.begin(), perm.end()));
    EXPECT_NEAR(got, best, 1e-9) << "trial " << trial;
  }
}

TEST(Hungarian, EmptySidesAssignNothingAndNonFiniteCostsThrow) {
  EXPECT_EQ(hungarian(Eigen::MatrixXd(3, 0)), std::vector<int>(3, -1));
  EXPECT_TRUE(hungarian(Eigen::MatrixXd(0, 4)).empty());
  Eigen::MatrixXd c = Eigen::MatrixXd::Ones(2, 2);
  c(1, 0) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(hungarian(c), std::invalid_argument);
}

}  // namespace
}  // namespace mvhr
