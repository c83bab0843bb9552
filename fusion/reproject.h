// Human semantics sampling: tokens reprojected into every view with the estimated cameras, visibility-checked
// against the backbone depth, and bilinear samples of that view's feature maps at the projection.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <span>
#include <vector>

#include "fusion/lift.h"
#include "geom/camera.h"

namespace mvhr::fusion {

// One view as the sampler needs it: camera (image resolution) and the maps at feature resolution w × h.
struct SampleView {
  geom::Camera camera;
  int width = 0, height = 0;             // feature map size
  std::span<const float> depth;          // [h·w] backbone Z
  std::vector<const RowMatrixXf*> maps;  // feature groups to sample (e.g. pose, appearance, geometry), [h·w, C_k]
};

// Visible (token, view) samples: token index, view index, image point, and the concatenated bilinear samples of
// the view's maps there, g_i^(v) = [P_v(u), A_v(u), F_v(u)].
struct Samples {
  std::vector<std::int32_t> token, view;
  std::vector<Eigen::Vector2f> uv;
  RowMatrixXf g;  // [S, Σ C_k]
  std::size_t size() const { return token.size(); }
};

// Visibility m_i^(v): the projection of p_i lies inside the image, z > near, and |z_i^(v) − D_v(u)| < ε·z_i^(v),
// D_v sampled bilinearly at the projection. Only the tokens listed in `tokens` are considered (e.g. the human
// tokens), in that order; samples come token-major (all views of a token together).
Samples sample_views(const Eigen::MatrixX3f& positions, std::span<const std::int32_t> tokens,
                     std::span<const SampleView> views, double epsilon);

// Each token's sampled map vectors averaged over its visible views, ḡ_i = Σ_v m_i^(v) g_i^(v) / (Σ_v m_i^(v) + δ)
// (the weights of CrossModalFusion); [tokens, G], zero rows for tokens without samples. Throws
// std::invalid_argument for a sample whose token is outside 0..tokens − 1.
RowMatrixXf mean_samples(const Samples& samples, Eigen::Index tokens, double delta);

// A view's per-pixel map from a single-view regressor (e.g. ROMP) at feature resolution, [h·w, C]: the orientation
// maps (C = 6: camera-frame rotations as the first two columns [R00 R10 R20 R01 R11 R21]) or the centre maps (C = 3).
struct RotationView {
  geom::Camera camera;  // image resolution; x_cam = R x + t
  int width = 0, height = 0;
  const RowMatrixXf* map = nullptr;
};

// Each token's rotation as its visible views see it, in the shared frame: per sample, the view's map sampled
// bilinearly at the sample's image point, decoded by Gram–Schmidt and rotated with the view's camera,
// R = R_vᵀ R_cam; per token the mean of R over its samples, row-major [tokens, 9] (not re-orthonormalised; zero
// rows for tokens without samples). A sample whose two 6D columns are shorter than 1/2 (its point lies mostly off
// the regressor's support, where the maps are 0) is left out. Throws std::invalid_argument for a sample whose
// view or token is out of range or a map that is not [h·w, 6].
RowMatrixXf mean_sampled_rotations(const Samples& samples, std::span<const RotationView> views, Eigen::Index tokens);

// The 2D body centres a single-view regressor's centre maps give at the samples (views[v].map [h·w, 3]: (u / W,
// v / H, support), 0 off the persons). Each sample reads the feature pixel its image point falls in (nearest, not
// bilinear: a person's value is one point, and a mix of two persons' is nobody's) and is kept when the support
// there is ≥ 1/2; its centre is (u, v) in image pixels. In the order of the samples. Throws
// std::invalid_argument for a sample whose view or token is out of range or a map that is not [h·w, 3].
struct CentreSample {
  std::int32_t token = 0, view = 0;
  Eigen::Vector2d pixel;
};
std::vector<CentreSample> sampled_centres(const Samples& samples, std::span<const RotationView> views,
                                          Eigen::Index tokens);

}  // namespace mvhr::fusion
