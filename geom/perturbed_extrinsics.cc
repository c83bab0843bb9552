#include "geom/perturbed_extrinsics.h"

#include <Eigen/Geometry>

#include "geom/se3.h"

namespace mvhr::geom {

PerturbedExtrinsics::PerturbedExtrinsics(const Camera& camera, const Vector6d* delta)
    : R0_(camera.R), t0_(camera.t), R_(camera.R), t_(camera.t) {
  if (delta == nullptr) return;
  const Eigen::Vector3d rho = delta->head<3>(), phi = delta->tail<3>();
  Rd_ = so3_exp(phi);
  J_l_ = so3_left_jacobian(phi);
  t_delta_ = J_l_ * rho;
  R_ = Rd_ * camera.R;
  t_ = Rd_ * camera.t + t_delta_;
  D_ = se3_translation_jacobian(phi, rho);
}

Vector6d PerturbedExtrinsics::vjp_twist(const Eigen::Vector3d& dL_dt, const Eigen::Vector3d& omega) const {
  const Eigen::Vector3d dL_drho = J_l_.transpose() * dL_dt;
  const Eigen::Vector3d dL_dphi = J_l_.transpose() * omega + D_.transpose() * dL_dt;
  Vector6d dL_ddelta;
  dL_ddelta << dL_drho, dL_dphi;
  return dL_ddelta;
}

Vector6d PerturbedExtrinsics::vjp(const Eigen::Matrix3d& dL_dR, const Eigen::Vector3d& dL_dt) const {
  const Eigen::Matrix3d A = (dL_dR * R0_.transpose() + dL_dt * t0_.transpose()) * Rd_.transpose();
  const Eigen::Vector3d omega(A(2, 1) - A(1, 2), A(0, 2) - A(2, 0), A(1, 0) - A(0, 1));
  return vjp_twist(dL_dt, omega);
}

Vector6d PerturbedExtrinsics::vjp_from_points(const Eigen::Vector3d& sum_g,
                                              const Eigen::Vector3d& sum_xc_cross_g) const {
  const Eigen::Vector3d omega = sum_xc_cross_g - t_delta_.cross(sum_g);
  return vjp_twist(sum_g, omega);
}

Camera perturb_camera(const Camera& camera, const Vector6d& delta) {
  const PerturbedExtrinsics p(camera, &delta);
  Camera c = camera;
  c.R = p.R();
  c.t = p.t();
  return c;
}

}  // namespace mvhr::geom
