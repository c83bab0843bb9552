#include "geom/perturbed_extrinsics.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "geom/se3.h"
#include "geom/testing.h"

namespace mvhr::geom {
namespace {

// L(δ) = ⟨W_R, R(δ)⟩ + ⟨w_t, t(δ)⟩: dL/dR = W_R, dL/dt = w_t.
double pairing(const Camera& c, const Vector6d& d, const Eigen::Matrix3d& W_R, const Eigen::Vector3d& w_t) {
  const PerturbedExtrinsics p(c, &d);
  return (W_R.array() * p.R().array()).sum() + w_t.dot(p.t());
}

// Central differences of L in double. With |L| ≈ 10 the roundoff of L (~1e-15) over 2·eps (2e-6) is ~1e-9 and the
// truncation error eps²·L''' ~1e-11, so 1e-7 (absolute, on derivatives of order 1-10) is a sharp bound.
Vector6d numeric_gradient(const Camera& c, const Vector6d& d, const Eigen::Matrix3d& W_R, const Eigen::Vector3d& w_t) {
  constexpr double kEps = 1e-6;
  Vector6d g;
  for (int k = 0; k < 6; ++k) {
    Vector6d dp = d, dm = d;
    dp[k] += kEps;
    dm[k] -= kEps;
    g[k] = (pairing(c, dp, W_R, w_t) - pairing(c, dm, W_R, w_t)) / (2 * kEps);
  }
  return g;
}

constexpr double kTol = 1e-7;

class PerturbedExtrinsicsVjp : public ::testing::TestWithParam<double> {};

// The scale of δ picks the branch of Exp and J_l: θ ≈ 0.5 closed form, θ ≈ 5e-3 the series, 0 the usual start.
TEST_P(PerturbedExtrinsicsVjp, MatchesFiniteDifferences) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> N(0, 1);
  for (int trial = 0; trial < 4; ++trial) {
    const Camera c = testing::random_camera(rng);
    Vector6d d;
    for (int k = 0; k < 6; ++k) d[k] = GetParam() * N(rng);
    Eigen::Matrix3d W_R;
    Eigen::Vector3d w_t;
    for (int k = 0; k < 9; ++k) W_R.data()[k] = N(rng);
    for (int k = 0; k < 3; ++k) w_t[k] = N(rng);
    const PerturbedExtrinsics p(c, &d);
    const Vector6d analytic = p.vjp(W_R, w_t), numeric = numeric_gradient(c, d, W_R, w_t);
    EXPECT_LT((analytic - numeric).cwiseAbs().maxCoeff(), kTol) << analytic.transpose() << "\n" << numeric.transpose();
  }
}

// L = Σ_i g_i · x_c,i with x_c,i = R x_w,i + t: dL/dR = Σ g_i x_w,iᵀ, dL/dt = Σ g_i, and the point form of the VJP
// (Σ g_i, Σ x_c,i × g_i) gives the same dL/dδ.
TEST_P(PerturbedExtrinsicsVjp, PointFormMatchesFiniteDifferencesAndTheMatrixForm) {
  std::mt19937_64 rng(12);
  std::normal_distribution<double> N(0, 1);
  const Camera c = testing::random_camera(rng);
  Vector6d d;
  for (int k = 0; k < 6; ++k) d[k] = GetParam() * N(rng);
  const Eigen::MatrixX3d xw = testing::random_points(rng, 7);
  const PerturbedExtrinsics p(c, &d);
  Eigen::Matrix3d W_R = Eigen::Matrix3d::Zero();
  Eigen::Vector3d sum_g = Eigen::Vector3d::Zero(), sum_cross = Eigen::Vector3d::Zero();
  for (int i = 0; i < xw.rows(); ++i) {
    const Eigen::Vector3d g(N(rng), N(rng), N(rng)), x = xw.row(i).transpose();
    W_R += g * x.transpose();
    sum_g += g;
    sum_cross += (p.R() * x + p.t()).cross(g);
  }
  const Vector6d from_points = p.vjp_from_points(sum_g, sum_cross);
  EXPECT_LT((from_points - numeric_gradient(c, d, W_R, sum_g)).cwiseAbs().maxCoeff(), kTol);
  // Two roundings of one formula: ~1e-15 relative on values of order 10.
  EXPECT_LT((from_points - p.vjp(W_R, sum_g)).cwiseAbs().maxCoeff(), 1e-12);
}

INSTANTIATE_TEST_SUITE_P(ThetaScales, PerturbedExtrinsicsVjp, ::testing::Values(0.3, 3e-3, 0.0));

TEST(PerturbedExtrinsics, IsTheLeftSe3PerturbationAndNoDeltaIsTheCamera) {
  std::mt19937_64 rng(2);
  const Camera c = testing::random_camera(rng);
  Vector6d d;
  d << 0.05, -0.1, 0.2, 0.03, -0.02, 0.04;
  // [R' | t'] = Exp(δ)·[R | t], also through perturb_camera.
  const SE3 expect = se3_exp(d) * SE3{c.R, c.t};
  const PerturbedExtrinsics p(c, &d);
  EXPECT_LT((p.R() - expect.R).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_LT((p.t() - expect.t).norm(), 1e-14);
  const Camera moved = perturb_camera(c, d);
  EXPECT_EQ(moved.R, p.R());
  EXPECT_EQ(moved.t, p.t());
  const PerturbedExtrinsics none(c);
  EXPECT_EQ(none.R(), c.R);
  EXPECT_EQ(none.t(), c.t);
}

}  // namespace
}  // namespace mvhr::geom
