// Minimum-cost assignment (Hungarian / Kuhn–Munkres with potentials) for rectangular cost matrices.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace mvhr {

// cost [R, C] (finite). Returns for each row the assigned column or −1; min(R, C) pairs are assigned and the sum
// of their costs is minimal. O(n³) for n = max(R, C).
std::vector<int> hungarian(const Eigen::MatrixXd& cost);

}  // namespace mvhr
