// Internal to splat/ (not public API): the projection stage and its VJP, side by side.
//
// Forward: each Gaussian's 2D mean, conic, opacity, pixel box, colour and depth in one camera. VJP: back to the
// Gaussians and to the camera's pose perturbation δ.
#pragma once

#include "splat/frame.h"

namespace mvhr::splat::detail {

// Forward: projects the N Gaussians of `in` into proj [N] (a culled one gets x0 > x1) and colours [N, 4] (RGB from
// SH, camera-space depth of the mean).
template <class T>
void project_gaussians(const Inputs<T>& in, const CamParams& cam, bool antialiased, Proj<T>* proj, T* colours);

// The gradient buffers the VJP adds into (+=).
template <class T>
struct ProjectionGrads {
  ad::TensorRef<T> means, log_scales, quats, opacity_logits;  // [N, 3], [N, 3], [N, 4], [N]; all set unless detach
  ad::TensorRef<T> sh;                                        // [N, K, 3]
  ad::TensorRef<T> features;                                  // [N, F], or empty when not wanted
  ad::TensorRef<T> pose_delta;                                // [6], or empty when not wanted
};

// VJP: per visible Gaussian, sums its intersections' slots ([intersections, kSlotGeom + D], the blend backward's
// dL/d(mean2d, conic, opacity, channels)) in tile order, recomputes its projection and adds dL/d(inputs) into
// grads; dL/dδ (when grads.pose_delta is set) through cam.extrinsics. detach: sh and features only.
//   d Σ'⁻¹ = −Σ'⁻¹ dΣ' Σ'⁻¹; Σ' = J Sc Jᵀ + εI: dL/dSc = Jᵀ G J, dL/dJ = 2 G J Sc; Sc = R Σ Rᵀ; dΣ/dM = 2(·)M for
//   Σ = MMᵀ, M = R_q diag(s); colour = max(0, SH(dir) + 0.5); o = sigmoid(l)·comp. Culled Gaussians get zero.
template <class T>
void project_gaussians_vjp(ad::Tape<T>& tape, const Inputs<T>& in, const CamParams& cam, const Frame<T>& f,
                           bool antialiased, bool detach, const T* slots, const ProjectionGrads<T>& grads);

}  // namespace mvhr::splat::detail
