// A camera's extrinsics moved by an se(3) left perturbation δ = (ρ, φ), and its VJP back to δ (in double).
//
// Model: x_c = R x_w + t with R = R_δ R0 and t = R_δ t0 + J_l(φ) ρ, where [R_δ | J_l(φ) ρ] = Exp(δ) (geom::se3_exp)
// and R0, t0 are the camera's own extrinsics. The one implementation behind geom::project_points,
// geom::perturb_camera and splat::rasterize.
#pragma once

#include <Eigen/Core>

#include "geom/camera.h"
#include "geom/rotation.h"

namespace mvhr::geom {

class PerturbedExtrinsics {
 public:
  PerturbedExtrinsics() = default;
  // Without δ (delta == nullptr): R = R0, t = t0.
  explicit PerturbedExtrinsics(const Camera& camera, const Vector6d* delta = nullptr);

  const Eigen::Matrix3d& R() const { return R_; }  // the effective rotation R_δ R0
  const Eigen::Vector3d& t() const { return t_; }  // the effective translation R_δ t0 + J_l(φ) ρ

  // dL/dδ = (dL/dρ, dL/dφ) from the gradients of the effective extrinsics (returned, for the caller to add):
  //   dL/dρ = J_l(φ)ᵀ dL/dt,   dL/dφ = J_l(φ)ᵀ ω + Dᵀ dL/dt,   D = ∂(J_l(φ) ρ)/∂φ (geom::se3_translation_jacobian),
  //   ω = (A₂₁ − A₁₂, A₀₂ − A₂₀, A₁₀ − A₀₁), A = (dL/dR R0ᵀ + dL/dt t0ᵀ) R_δᵀ (the left-perturbation gradient of R_δ).
  Vector6d vjp(const Eigen::Matrix3d& dL_dR, const Eigen::Vector3d& dL_dt) const;
  // The same from sums over points x_c,i = R x_w,i + t with g_i = dL/dx_c,i: sum_g = Σ g_i (= dL/dt) and
  // sum_xc_cross_g = Σ x_c,i × g_i, so that ω = sum_xc_cross_g − (J_l(φ) ρ) × sum_g (no 3 × 3 gradient needed).
  Vector6d vjp_from_points(const Eigen::Vector3d& sum_g, const Eigen::Vector3d& sum_xc_cross_g) const;

 private:
  // dL/dδ from dL/dt and ω (the two forms above differ only in how they form ω).
  Vector6d vjp_twist(const Eigen::Vector3d& dL_dt, const Eigen::Vector3d& omega) const;

  Eigen::Matrix3d R0_ = Eigen::Matrix3d::Identity(), Rd_ = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d J_l_ = Eigen::Matrix3d::Identity(), D_ = Eigen::Matrix3d::Zero();
  Eigen::Vector3d t0_ = Eigen::Vector3d::Zero(), t_delta_ = Eigen::Vector3d::Zero();  // t_delta_ = J_l(φ) ρ
  Eigen::Matrix3d R_ = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t_ = Eigen::Vector3d::Zero();
};

// The camera moved by Exp(δ) on the left, in double: R' = R_δ R, t' = R_δ t + J_l(φ) ρ.
Camera perturb_camera(const Camera& camera, const Vector6d& delta);

}  // namespace mvhr::geom
