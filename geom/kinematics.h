// Batched forward kinematics over a joint tree and the LBS skinning transforms, as single autodiff ops.
//
// Layout (B bodies × J joints, body-major: row b·J + j is joint j of body b):
//   R      [B*J, 9]   local rotations, row-major 3×3
//   joints [B*J, 3]   rest-pose joint locations
//   G      [B*J, 12]  global transforms as row-major 3×4 [R^G | t^G]: (R00 R01 R02 t0 R10 R11 R12 t1 R20 ... t2)
//   A      [B*J, 12]  skinning transforms, same layout
// parents: size J, parents[j] ∈ [−1, j) (−1 marks a root; joint 0 must be a root), so parents come first.
#pragma once

#include <span>

#include "autodiff/tape.h"

namespace mvhr::geom {

// The SMPL kinematic tree (24 joints).
inline constexpr int kSmplParents[24] = {-1, 0, 0, 0,  1,  2,  3,  4,  5,  6,  7,  8,
                                         9,  9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21};

// G_j = G_parent · [R_j | J_j − J_parent] (in homogeneous 4×4 form), a root's G_j = [R_j | J_j].
// I.e. R^G_j = R^G_p R_j, t^G_j = R^G_p (J_j − J_p) + t^G_p.
// d (reverse sweep j = J−1 … 0, children before parents, dG_j accumulating its children's contributions):
//   dR_j = R^G_pᵀ dR^G_j;  dR^G_p += dR^G_j R_jᵀ + dt^G_j (J_j − J_p)ᵀ;  dt^G_p += dt^G_j;
//   dJ_j += R^G_pᵀ dt^G_j;  dJ_p −= R^G_pᵀ dt^G_j;  root: dR_j = dR^G_j, dJ_j += dt^G_j.
// Throws std::invalid_argument for bad shapes (R [B*J, 9], joints [B*J, 3]), B < 1, or an invalid parents array.
template <class T>
ad::Var<T> forward_kinematics(const ad::Var<T>& R, const ad::Var<T>& joints, std::span<const int> parents, int B);

// A_j = [R^G_j | t^G_j − R^G_j J_j] (smplx lbs: the rest-pose joint moved to the origin first), row by row.
// d: dR^G += dA_R − dA_t J_jᵀ;  dt^G += dA_t;  dJ_j −= R^G_jᵀ dA_t.
// Throws std::invalid_argument unless G is [M, 12] and joints [M, 3].
template <class T>
ad::Var<T> skinning_transforms(const ad::Var<T>& G, const ad::Var<T>& joints);

}  // namespace mvhr::geom
