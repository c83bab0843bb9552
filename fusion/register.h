// Multi-view registration of the backbone's views before fusion: corrects the estimated cameras so that every
// view's lifted depth agrees with the others' depth maps and colours. It reads only what the backbone gives (depth,
// confidence, image, estimated cameras), never ground truth, so it runs at test time.
//
// Free variables: one se(3) correction per view, the first view fixed (the estimated frame is the first camera's).
// A correction δ = (ω, τ) maps camera coordinates x_c ↦ exp(ω) x_c + τ, so R' = exp(ω) R and t' = exp(ω) t + τ.
// For every ordered pair (u, v), u ≠ v, every confident feature pixel of u (or, with pixel_step, every point of an
// image grid with interpolated depth) is lifted with u's corrected camera and projected into v's; where it lands
// inside v and agrees with v's depth map within occlusion_tolerance (decided again at every level), two residuals:
//   geometric   (z_v · D_v⁻¹(π_v) − 1) / depth_sigma     (D_v⁻¹: v's inverse depth, bicubic)
//   photometric (I_v(π_v) − I_u(pixel)) / colour_sigma   (3 channels, on images blurred by the level's σ)
// under a Cauchy loss of scale 1, plus a weak Gaussian prior on every correction. The levels run coarse to fine
// (image blur σ = blur_px, …), Levenberg–Marquardt (Ceres) at each. The result is kept only when the robust cost
// on the points visible both before and after went down; otherwise the cameras are returned as given.
#pragma once

#include <span>
#include <vector>

#include "fusion/lift.h"
#include "util/options.h"

namespace mvhr::fusion {

struct RegisterOptions {
  bool enabled = false;
  std::vector<double> blur_px = {4.0, 2.0, 1.0};  // image blur per level, coarse to fine (pixels)
  int iterations = 30;                            // LM iterations per level
  double depth_sigma = 0.1;                       // relative depth residual scale
  double colour_sigma = 0.05;                     // colour residual scale (RGB in [0, 1])
  double occlusion_tolerance = 0.05;              // |z_v − D_v| / z_v above this: occluded, no residual
  double min_confidence = 0.1;                    // feature pixels below this are not used
  int pixel_step = 0;               // points on an image grid of this step, depth interpolated (0 = the feature pixels)
  double smooth_tolerance = 0.25;   // interpolated points: the 4 feature depths' spread / min at most this
  double prior_rotation_deg = 1.0;  // prior std of a correction's rotation: the backbone's expected error
  double prior_translation = 0.02;  // prior std of its translation (estimated-frame units; mean depth 1)
  int threads = 1;
  template <class V>
  void visit(V& v) {
    v("enabled", enabled, "register the views (cameras from depth and colour consistency) before fusion");
    v("blur_px", blur_px, "image blur per level, coarse to fine (pixels; 0 = none)", InRange{0, 64});
    v("iterations", iterations, "Levenberg–Marquardt iterations per level", InRange{1, 1000});
    v("depth_sigma", depth_sigma, "scale of the inverse-depth residual z·D⁻¹ − 1", Positive{});
    v("colour_sigma", colour_sigma, "colour residual scale (RGB in [0, 1])", Positive{});
    v("occlusion_tolerance", occlusion_tolerance, "relative depth disagreement treated as occlusion", Positive{});
    v("min_confidence", min_confidence, "backbone pixels below this confidence are not used", InRange{0, 1});
    v("pixel_step", pixel_step,
      "points on an image grid of this step in pixels, depth interpolated from the "
      "feature map (inverse depth, bilinear) where its 4 neighbours are confident and agree (0 = the feature pixels "
      "themselves)",
      InRange{0, 64});
    v("smooth_tolerance", smooth_tolerance, "interpolated points need (max − min) / min of the 4 depths below this",
      Positive{});
    v("prior_rotation_deg", prior_rotation_deg,
      "prior std of a correction's rotation (deg): the backbone's expected camera error", Positive{});
    v("prior_translation", prior_translation,
      "prior std of a correction's translation (frame units, mean depth 1): the backbone's expected error", Positive{});
    v("threads", threads, "Ceres threads", InRange{1, 256});
  }
  std::string validate() const { return blur_px.empty() ? "blur_px must list at least one level" : ""; }
};

struct RegisterReport {
  double initial_cost = 0, final_cost = 0;   // Ceres cost at the first and the last level
  int iterations = 0;                        // LM iterations over all levels
  std::vector<int> residuals;                // point residual blocks per level
  double check_before = 0, check_after = 0;  // robust cost on the points visible before and after
  bool accepted = false;                     // check_after < check_before; otherwise the input cameras
  double seconds = 0;
};

// The corrected cameras, one per view (the first unchanged). A single view, or no usable pixel, returns the
// cameras as given. Throws std::invalid_argument (naming the view and the field) on inconsistent sizes.
std::vector<geom::Camera> register_views(std::span<const ViewInput> views, const RegisterOptions& options,
                                         RegisterReport* report = nullptr);

}  // namespace mvhr::fusion
