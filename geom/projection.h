// Differentiable pinhole projection of world points into one camera, with gradients to the points and to an
// optional se(3) left-perturbation of the camera extrinsics.
//
// Layout:
//   points_world [N, 3]  rows (x, y, z) in world coordinates
//   pose_delta   [6]     (or [1, 6]) δ = (ρ, φ), translation first, or an empty Var() for none
//   result       [N, 3]  rows (u, v, z): pixel coordinates in our convention (pixel (row i, col j) is the image
//                        point (j + 0.5, i + 0.5)) and the camera-space depth z
// Model: x_c = Exp(δ)·(R·x_w + t) with Exp the SE(3) exponential (geom::PerturbedExtrinsics), u = fx·x_c/z_c + cx,
// v = fy·y_c/z_c + cy, z = z_c. No distortion in this path. A point with z_c ≤ kNearPlane (0.01) is invalid:
// its u = v = 0 and they carry no gradient (constants); its z is still the true depth with its gradient.
// The camera itself (and δ's exponential) is evaluated in double; per-point math runs in T.
#pragma once

#include <cstdint>
#include <vector>

#include "autodiff/tape.h"
#include "geom/camera.h"
#include "geom/perturbed_extrinsics.h"
#include "geom/se3.h"

namespace mvhr::geom {

// d (per point, valid): du/dx_c = (fx/z, 0, −fx·x/z²), dv/dx_c = (0, fy/z, −fy·y/z²), dz/dx_c = (0, 0, 1);
// dx_c/dx_w = R_δ·R; dx_c/dρ = J_l(φ); dx_c/dφ = −[R_δ p]× J_l(φ) + ∂(J_l(φ)ρ)/∂φ with p = R x_w + t.
// Throws std::invalid_argument for wrong shapes, a camera failing validate(), or Vars from different tapes.
template <class T>
ad::Var<T> project_points(const ad::Var<T>& points_world, const Camera& camera, const ad::Var<T>& pose_delta = {});
// The same, also writing valid[i] = 1 when point i is in front of the near plane, else 0 (resized to N).
template <class T>
ad::Var<T> project_points(const ad::Var<T>& points_world, const Camera& camera, const ad::Var<T>& pose_delta,
                          std::vector<std::uint8_t>& valid);

}  // namespace mvhr::geom
