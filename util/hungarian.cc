#include "util/hungarian.h"

#include <limits>
#include <stdexcept>

namespace mvhr {

std::vector<int> hungarian(const Eigen::MatrixXd& cost) {
  const int R = int(cost.rows()), C = int(cost.cols());
  if (R == 0 || C == 0) return std::vector<int>(std::size_t(R), -1);
  if (!cost.allFinite()) throw std::invalid_argument("hungarian: the cost matrix has non-finite entries");
  // Square n×n problem padded with zeros; rows are "workers", columns "jobs" (1-based with potentials u, v).
  const int n = std::max(R, C);
  auto a = [&](int i, int j) { return (i <= R && j <= C) ? cost(i - 1, j - 1) : 0.0; };
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> u(std::size_t(n) + 1, 0), v(std::size_t(n) + 1, 0);
  std::vector<int> p(std::size_t(n) + 1, 0), way(std::size_t(n) + 1, 0);
  for (int i = 1; i <= n; ++i) {
    p[0] = i;
    int j0 = 0;
    std::vector<double> minv(std::size_t(n) + 1, inf);
    std::vector<char> used(std::size_t(n) + 1, 0);
    do {
      used[std::size_t(j0)] = 1;
      const int i0 = p[std::size_t(j0)];
      double delta = inf;
      int j1 = 0;
      for (int j = 1; j <= n; ++j) {
        if (used[std::size_t(j)]) continue;
        const double cur = a(i0, j) - u[std::size_t(i0)] - v[std::size_t(j)];
        if (cur < minv[std::size_t(j)]) {
          minv[std::size_t(j)] = cur;
          way[std::size_t(j)] = j0;
        }
        if (minv[std::size_t(j)] < delta) {
          delta = minv[std::size_t(j)];
          j1 = j;
        }
      }
      for (int j = 0; j <= n; ++j) {
        if (used[std::size_t(j)]) {
          u[std::size_t(p[std::size_t(j)])] += delta;
          v[std::size_t(j)] -= delta;
        } else {
          minv[std::size_t(j)] -= delta;
        }
      }
      j0 = j1;
    } while (p[std::size_t(j0)] != 0);
    do {
      const int j1 = way[std::size_t(j0)];
      p[std::size_t(j0)] = p[std::size_t(j1)];
      j0 = j1;
    } while (j0 != 0);
  }
  std::vector<int> row_to_col(std::size_t(R), -1);
  for (int j = 1; j <= n; ++j) {
    const int i = p[std::size_t(j)];
    if (i >= 1 && i <= R && j <= C) row_to_col[std::size_t(i - 1)] = j - 1;
  }
  return row_to_col;
}

}  // namespace mvhr
