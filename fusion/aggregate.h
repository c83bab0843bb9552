// Confidence-weighted soft aggregation of lifted points into tokens (p_i, f_i), and the token neighbour graph.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "fusion/lift.h"
#include "fusion/register.h"
#include "util/options.h"

namespace mvhr::fusion {

struct AggregateOptions {
  double sigma = 0.02;        // grid spacing and kernel width, in the estimated frame's units
  double min_weight = 0.3;    // tokens with Σ_j w_ij below this are dropped
  double graph_radius = 2.0;  // neighbour graph: token pairs closer than graph_radius·σ
  // Tokens closer than merge_radius·σ to a heavier one are merged into it (0: off). Not a key of the model spec:
  // inference sets it from test_time.merge_radius.
  double merge_radius = 0.0;
  int merge_shifts = 2;  // with merging on: mean-shift steps of each seed before its sums
  template <class V>
  void visit(V& v) {
    v("sigma", sigma, "grid spacing and kernel width (estimated-frame units; the frame has mean depth 1)",
      InRange{1e-5, 10});
    v("min_weight", min_weight, "tokens whose total kernel weight is below this are dropped", NonNegative{});
    v("graph_radius", graph_radius, "neighbour pairs within this many σ (smoothness term)", InRange{0.1, 10});
  }
};

struct TokenSet {
  Eigen::MatrixX3f p;      // [T, 3] fused positions
  RowMatrixXf f;           // [T, F] fused features (geometry feature + colour)
  Eigen::VectorXf c;       // [T] seed confidence (mean confidence of the seed cell's points)
  Eigen::VectorXf weight;  // [T] Σ_j w_ij
  Eigen::Index size() const { return p.rows(); }
};

struct AggregateStats {
  std::int64_t points = 0, seeds = 0, tokens = 0, dropped = 0, merged = 0;
};

// Seeds: the occupied cells of a grid of spacing σ, each at the confidence-weighted mean of its points, with
// c_i = the mean confidence of its points. Then p_i = Σ_j w_ij x_j / Σ_j w_ij and f_i likewise over the points j
// within 3σ of seed i, w_ij = c_i c_j exp(−‖s_i − x_j‖² / 2σ²), found through a spatial hash (O(N)). Tokens come
// in the order of their cells (deterministic).
TokenSet aggregate(const LiftedPoints& points, const AggregateOptions& options, AggregateStats* stats = nullptr);

// Tokens closer than `radius` to a heavier token merged into it: heaviest first, each token joins the nearest
// kept token within `radius` (of its position before merging), else it is kept; a kept token becomes the
// weight-weighted mean (position, features, confidence) of its members and carries their summed weight. Kept
// tokens stay in their input order. O(T) through a spatial hash.
TokenSet merge_tokens(const TokenSet& tokens, double radius);

// Token pairs (i < j) closer than radius, each once, sorted; through a spatial hash.
std::vector<std::pair<std::int32_t, std::int32_t>> neighbour_pairs(const Eigen::MatrixX3f& p, double radius);

}  // namespace mvhr::fusion
