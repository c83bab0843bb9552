#include "geom/plane.h"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <random>
#include <sstream>
#include <stdexcept>

namespace mvhr::geom {

std::string PlaneFitOptions::validate() const {
  auto bad = [](const std::string& key, const auto& value, const std::string& constraint) {
    std::ostringstream os;
    os << "Invalid configuration. " << key << " = " << value << ". Violated constraint: " << constraint;
    return os.str();
  };
  if (!(tolerance > 0)) return bad("tolerance", tolerance, "tolerance > 0");
  if (min_points < 3) return bad("min_points", min_points, "min_points >= 3");
  if (!(min_inlier_fraction >= 0 && min_inlier_fraction <= 1))
    return bad("min_inlier_fraction", min_inlier_fraction, "0 <= min_inlier_fraction <= 1");
  if (iterations < 1) return bad("iterations", iterations, "iterations >= 1");
  return "";
}

std::optional<Plane> fit_plane_ransac(const std::vector<Eigen::Vector3d>& x, const PlaneFitOptions& o) {
  if (const std::string e = o.validate(); !e.empty()) throw std::invalid_argument("fit_plane_ransac: " + e);
  if (x.size() < o.min_points) return std::nullopt;
  std::mt19937_64 rng(o.seed);
  std::uniform_int_distribution<std::size_t> pick(0, x.size() - 1);
  Eigen::Vector3d best_n = Eigen::Vector3d::Zero();
  double best_d = 0;
  std::size_t best = 0;
  for (int it = 0; it < o.iterations; ++it) {
    const Eigen::Vector3d& a = x[pick(rng)];
    // C++17 and later: the object expression is sequenced before the argument, so the draws are in reading order.
    const Eigen::Vector3d n = (x[pick(rng)] - a).cross(x[pick(rng)] - a);
    if (n.norm() < 1e-12) continue;
    const Eigen::Vector3d u = n.normalized();
    const double d = u.dot(a);
    std::size_t in = 0;
    for (const Eigen::Vector3d& q : x) in += std::abs(u.dot(q) - d) < o.tolerance;
    if (in > best) best = in, best_n = u, best_d = d;
  }
  // best / N < fraction: for N far below 10¹⁵ the rounding cannot move a ratio across a fraction like 1/5.
  if (best == 0 || double(best) / double(x.size()) < o.min_inlier_fraction) return std::nullopt;
  Plane p;
  std::vector<Eigen::Vector3d> in;
  for (std::size_t k = 0; k < x.size(); ++k)
    if (std::abs(best_n.dot(x[k]) - best_d) < o.tolerance)
      in.push_back(x[k]), p.centroid += x[k], p.inliers.push_back(k);
  p.centroid /= double(in.size());
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (const Eigen::Vector3d& q : in) C += (q - p.centroid) * (q - p.centroid).transpose();
  p.normal = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(C).eigenvectors().col(0);
  p.offset = p.normal.dot(p.centroid);
  return p;
}

}  // namespace mvhr::geom
