// Robust plane fit: RANSAC over seeded point triples, then least squares on the best hypothesis's inliers.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace mvhr::geom {

struct PlaneFitOptions {
  double tolerance = 0.01;           // inlier: |n·x − d| < tolerance (the points' units)
  std::size_t min_points = 3;        // fewer points: no plane
  double min_inlier_fraction = 0.0;  // the best hypothesis holds a smaller fraction of the points: no plane
  int iterations = 300;              // RANSAC hypotheses (triples drawn with replacement)
  std::uint64_t seed = 0x5eed;       // std::mt19937_64 seed of the triples
  // "" when valid, else "Invalid configuration. X = v. Violated constraint: …".
  std::string validate() const;
};

// The plane n·x = offset.
struct Plane {
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();   // unit; its sign is arbitrary (orient it at the call site)
  double offset = 0;                                   // normal · centroid
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();  // mean of the inliers
  std::vector<std::size_t> inliers;                    // indices into the points, ascending
};

// The plane through `points` [N] that holds the most of them within options.tolerance, refined by least squares
// (the direction of least variance of its inliers about their centroid). Each of the `iterations` hypotheses is
// the plane through three points drawn uniformly (std::uniform_int_distribution over std::mt19937_64(seed));
// degenerate triples are skipped and ties go to the earlier hypothesis, so a fixed seed gives a fixed result (it
// depends on the points' order, not only on the set). nullopt when there are fewer than min_points points, no
// hypothesis was non-degenerate, or the best holds fewer than min_inlier_fraction of them. Throws
// std::invalid_argument when the options fail validate().
std::optional<Plane> fit_plane_ransac(const std::vector<Eigen::Vector3d>& points, const PlaneFitOptions& options = {});

}  // namespace mvhr::geom
