// Differentiable tile-based CPU 3D Gaussian Splatting rasterizer (gsplat default numerics) as an autodiff op.
//
// Inputs (N Gaussians, all Vars on one tape):
//   means          [N, 3]     world positions
//   log_scales     [N, 3]     log of the per-axis standard deviations (scale = exp)
//   quats          [N, 4]     rotation quaternions w x y z, unnormalised (normalised inside)
//   opacity_logits [N]        (or [N, 1]) opacity = sigmoid(logit)
//   sh             [N, K, 3]  spherical-harmonic coefficients, K = (d+1)² for d in 0..3 (3DGS basis order)
//   features       [N, F]     optional extra channels, F ≤ 240 (an empty Var for none), same weights as RGB
//   pose_delta     [6]        optional se(3) left perturbation δ = (ρ, φ) of the camera (empty Var for none):
//                             x_c = Exp(δ)·(R x_w + t), as geom::project_points (geom::PerturbedExtrinsics)
// Output [H, W, 3 + F + 2] (see RenderLayout): RGB (+ T_final·background), the F features, the accumulated depth
// Σ w_i z_i (camera-space z of the means; divide by alpha for the expected depth), and alpha = 1 − T_final.
//
// Model (per camera): Σ = R_q S Sᵀ R_qᵀ; EWA Σ' = J W Σ Wᵀ Jᵀ + 0.3 I with x/z, y/z clamped to 1.3× the field of
// view inside J; optional antialiasing opacity compensation √(det(Σ'−0.3I)/det Σ'); conic Σ'⁻¹; extent
// ceil(e·√Σ'_ii), e = min(3.33, √(2 ln(255 o))); cull z ≤ 0.01, o < 1/255 and boxes with no pixel centre in the
// image. 16×16 tiles, per tile front to back by camera-space depth of the mean (ties by index). Per pixel:
// α = min(0.99, o·exp(−σ)), σ = ½ dᵀ Σ'⁻¹ d, d = mean2d − pixel centre; skip σ < 0 or α < 1/255; stop before the
// splat whose 1 − α would take T to ≤ 1e-4. Colour = max(0, SH(dir) + 0.5), dir = normalised(mean − centre).
//
// Backward (derivatives, per pixel, back to front with T_i = T_{i+1}/(1 − α_i) recovered from the saved T_final):
//   dL/dc_i = α_i T_i · G,   dL/dα_i = Σ_c G_c (c_i T_i − S_c/(1 − α_i)) + (G_alpha − G·bg)·T_final/(1 − α_i),
//   S_c = Σ_{j>i} c_j α_j T_j; dα/do = exp(−σ) and dα/dσ = −α where unclamped, 0 where the 0.99 clamp is active.
//   The off-diagonal conic entry b is one scalar: dσ/db = dx·dy (the matrix-form gradient holds dL/db / 2 in both
//   off-diagonal places). Projection: d Σ'⁻¹ = −Σ'⁻¹ dΣ' Σ'⁻¹, dΣ/dM = 2(·)M for Σ = MMᵀ, etc. Culled Gaussians
//   get zero gradient. Saved for backward: per pixel T_final and the last contributor, per tile the sorted list, and
//   the forward's projected 2D Gaussians and colours (arena memory the forward needs anyway); the backward
//   recomputes the per-Gaussian projection intermediates for its VJP. Results are deterministic and, in float and
//   double alike, do not depend on the thread count.
//
// Implementation, by stage (the headers other than this one are internal to splat/): splat/projection.{h,cc}
// (project each Gaussian, and its VJP), splat/binning.{h,cc} (depth order, tile lists), splat/blend.h with
// splat/blend_forward.cc and splat/blend_backward.cc (per-tile SIMD blending and its VJP; splat/blend_lanes.h holds
// the lane helpers both share), splat/frame.h (the state the stages share); this op's checks and backward context
// in splat/rasterize.cc.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string>

#include "autodiff/tape.h"
#include "geom/camera.h"

namespace mvhr::splat {

inline constexpr int kTileSize = 16;
inline constexpr double kNear = 0.01;
inline constexpr double kDilation = 0.3;  // px², added to the 2D covariance
inline constexpr double kFovClamp = 1.3;
inline constexpr double kMaxExtent = 3.33;
inline constexpr double kAlphaMin = 1.0 / 255.0;
inline constexpr double kAlphaMax = 0.99;
inline constexpr double kTransmittanceMin = 1e-4;

struct RasterizeOptions {
  int sh_degree = -1;                         // -1: the degree of the sh tensor; else 0..that degree
  std::array<double, 3> background{0, 0, 0};  // added to RGB as T_final·bg
  bool antialiased = false;                   // multiply opacity by √(det(Σ'−0.3I)/det Σ')
  bool detach_geometry = false;               // gradients to sh and features only
  // [N] or empty. When given, only the 16 × 16 tiles that at least one Gaussian with active[i] != 0 touches are
  // rendered; every other tile is left as an empty image (RGB = background, features, depth and alpha 0,
  // T_final 1) with zero gradient. For a caller that reads only what active Gaussians can change — e.g. a
  // composited channel bounded by the largest value among a pixel's Gaussians — the result is the full render's.
  std::span<const std::uint8_t> active;
  // With `active`: each tile blends its Gaussians front to back only up to its last active one. What an active
  // Gaussian adds (its weight α_i T_i, and so every channel only active Gaussians carry) does not depend on the
  // Gaussians behind it, so those channels are the full render's; RGB, depth, alpha and T_final are those of the
  // render without the Gaussians cut off. The gradient is that of this render.
  bool stop_after_active = false;
  // Empty when valid; else "sh_degree = 5: must be -1 or in 0..3" (and background finite).
  std::string validate() const;
};

// Channel positions in the output for F features.
struct RenderLayout {
  int features = 0;
  int rgb() const { return 0; }
  int feature(int k) const { return 3 + k; }
  int depth() const { return 3 + features; }
  int alpha() const { return 4 + features; }
  int channels() const { return 5 + features; }
};

template <class T>
struct GaussianVars {
  ad::Var<T> means;           // [N, 3]
  ad::Var<T> log_scales;      // [N, 3]
  ad::Var<T> quats;           // [N, 4]
  ad::Var<T> opacity_logits;  // [N] or [N, 1]
  ad::Var<T> sh;              // [N, K, 3]
  ad::Var<T> features;        // [N, F] or empty
};

// What one call did (for benchmarks and tests).
struct RasterizeStats {
  std::int64_t visible = 0;        // Gaussians that survived culling
  std::int64_t intersections = 0;  // (Gaussian, tile) pairs
  std::int64_t pairs = 0;          // (Gaussian, pixel) pairs that were blended in the forward pass
};

// Renders the camera's full image (camera.width × camera.height). Throws std::invalid_argument for wrong shapes,
// inconsistent N, Vars from different tapes, a camera failing validate(), or invalid options. The op's scratch and
// saved state live in the tape's arena, so a fixed-size training step allocates nothing after warm-up.
template <class T>
ad::Var<T> rasterize(const GaussianVars<T>& gaussians, const geom::Camera& camera, const ad::Var<T>& pose_delta,
                     const RasterizeOptions& options = {}, RasterizeStats* stats = nullptr);

}  // namespace mvhr::splat
