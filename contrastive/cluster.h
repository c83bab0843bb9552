// Clustering human-token embeddings into person instances of unknown count: greedy prototype growth on the
// sphere with a spatial connectivity check (deterministic: seeds in order of weight, ties by index).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "util/options.h"

namespace mvhr::contrastive {

struct ClusterOptions {
  double similarity = 0.6;    // cos(e_i, prototype) above this joins the cluster
  int iterations = 5;         // prototype refinements per cluster
  double link_radius = 0.06;  // spatial connectivity: members chained by steps shorter than this (estimated units)
  double min_weight = 3.0;    // clusters whose total token weight is below this are dropped (label 0)
  // Clusters whose weighted centroids are closer than this across the up direction (estimated units) are one
  // person split along the body (e.g. legs apart from the torso): two people cannot stand that close. 0 = off.
  double merge_radius = 0.05;
  template <class V>
  void visit(V& v) {
    v("similarity", similarity, "cosine similarity to the prototype to join a cluster", InRange{-1, 1});
    v("iterations", iterations, "prototype refinements per cluster", InRange{1, 100});
    v("link_radius", link_radius, "spatial connectivity step (estimated-frame units)", Positive{});
    v("min_weight", min_weight, "clusters lighter than this are dropped", NonNegative{});
    v("merge_radius", merge_radius,
      "clusters whose centroids are closer than this across the up direction are merged (estimated-frame units; "
      "0 = off)",
      NonNegative{});
  }
};

// embeddings [N, D] (unit rows), positions [N, 3], weights [N] (e.g. h_i). Returns labels [N] in {0..P}: 0 for
// tokens in no kept cluster, clusters numbered 1..P in the order they were found.
std::vector<std::int32_t> cluster_embeddings(const Eigen::MatrixXf& embeddings, const Eigen::MatrixX3f& positions,
                                             const Eigen::VectorXf& weights, const ClusterOptions& options);

// Merges the clusters of `labels` (0 = none, 1..P) whose weighted centroids lie within `radius` of each other
// across `up` (the distance in the plane normal to it), transitively, and numbers the merged clusters 1..P' in the
// order of their lowest old label. `up` need not be unit length (it is normalised); radius ≤ 0 changes nothing.
std::vector<std::int32_t> merge_stacked_clusters(const std::vector<std::int32_t>& labels,
                                                 const Eigen::MatrixX3f& positions, const Eigen::VectorXf& weights,
                                                 const Eigen::Vector3d& up, double radius);

// The up direction of a capture from its cameras' orientations (world → camera rotations, image y pointing down):
// the normalised mean of −R_vᵀ e_y, i.e. cameras held roughly upright. Throws std::invalid_argument without cameras
// or when the mean is shorter than kMinUpAgreement (the cameras disagree, e.g. they look straight down).
inline constexpr double kMinUpAgreement = 0.5;
Eigen::Vector3d up_from_cameras(const std::vector<Eigen::Matrix3d>& rotations);

}  // namespace mvhr::contrastive
