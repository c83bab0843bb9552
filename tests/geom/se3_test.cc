#include "geom/se3.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/LU>
#include <cmath>
#include <random>

#include "geom/testing.h"

namespace mvhr::geom {
namespace {

using ::testing::HasSubstr;

// max |a − b| by plain loops (Eigen's vectorised 4×4 reductions trip a GCC 12 -Wmaybe-uninitialized false
// positive under AVX-512).
double max_diff(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  double m = 0;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) m = std::max(m, std::abs(a(i, j) - b(i, j)));
  return m;
}

Vector6d random_xi(std::mt19937_64& rng, double angle) {
  std::normal_distribution<double> n(0, 1);
  Vector6d xi;
  xi << n(rng), n(rng), n(rng), n(rng), n(rng), n(rng);
  xi.tail<3>() = angle * xi.tail<3>().normalized();
  return xi;
}

Sim3 random_sim3(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-2, 2), s(0.3, 3);
  return {s(rng), testing::random_rotation(rng), Eigen::Vector3d(u(rng), u(rng), u(rng))};
}

TEST(So3, ExpLogRoundTripNearZeroAndPi) {
  std::mt19937_64 rng(1);
  for (double angle : {0.0, 1e-10, 1e-6, 1e-3, 0.7, 2.5, M_PI - 1e-6}) {
    for (int i = 0; i < 20; ++i) {
      const Eigen::Vector3d phi = random_xi(rng, angle).tail<3>();
      EXPECT_LT((so3_log(so3_exp(phi)) - phi).norm(), 1e-12) << angle;
      const Eigen::Matrix3d R = testing::random_rotation(rng);
      EXPECT_LT((so3_exp(so3_log(R)) - R).cwiseAbs().maxCoeff(), 1e-14);
    }
  }
}

TEST(So3, LeftJacobianMatchesFiniteDifferences) {
  // Exp(φ + ε) ≈ Exp(J_l(φ) ε) Exp(φ), so column k of J_l is vee(d/dε_k Exp(φ + ε) Exp(φ)ᵀ).
  std::mt19937_64 rng(2);
  for (double angle : {0.0, 1e-4, 0.3, 2.0, 3.0}) {
    const Eigen::Vector3d phi = random_xi(rng, angle).tail<3>();
    const Eigen::Matrix3d J = so3_left_jacobian(phi);
    const double h = 1e-6;
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d e = h * Eigen::Vector3d::Unit(k);
      const Eigen::Matrix3d d = (so3_exp(phi + e) - so3_exp(phi - e)) / (2 * h) * so3_exp(phi).transpose();
      // Central differences: error O(h²) ≈ 1e-12 plus roundoff 1e-16/h = 1e-10.
      EXPECT_LT((vee(d) - J.col(k)).norm(), 1e-8) << angle;
    }
    EXPECT_LT((so3_left_jacobian_inverse(phi) * J - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12);
  }
  EXPECT_LT((so3_left_jacobian_inverse(Eigen::Vector3d(0, 0, M_PI - 1e-9)) *
                 so3_left_jacobian(Eigen::Vector3d(0, 0, M_PI - 1e-9)) -
             Eigen::Matrix3d::Identity())
                .cwiseAbs()
                .maxCoeff(),
            1e-12);
}

TEST(Se3, HatVeeExpLog) {
  std::mt19937_64 rng(3);
  for (double angle : {0.0, 1e-9, 1e-4, 1.0, 3.0, M_PI - 1e-7}) {
    const Vector6d xi = random_xi(rng, angle);
    EXPECT_EQ(se3_vee(se3_hat(xi)), xi);
    // The matrix exponential of the hat agrees with the closed form (checked by its defining series).
    const Eigen::Matrix4d X = se3_hat(xi);
    Eigen::Matrix4d series = Eigen::Matrix4d::Identity(), term = Eigen::Matrix4d::Identity();
    for (int k = 1; k < 40; ++k) {
      term = term * X / double(k);
      series += term;
    }
    const SE3 T = se3_exp(xi);
    EXPECT_LT(max_diff(T.matrix(), series), 1e-12) << angle;
    // log ∘ exp = id on tangent vectors with θ < π; exp ∘ log = id on transforms.
    EXPECT_LT((se3_log(T) - xi).norm(), 1e-9 + 1e-12 / (M_PI - angle)) << angle;
    const SE3 back = se3_exp(se3_log(T));
    EXPECT_LT(max_diff(back.matrix(), T.matrix()), 1e-12);
  }
  EXPECT_EQ(max_diff(se3_exp(Vector6d::Zero()).matrix(), Eigen::Matrix4d::Identity()), 0);
}

TEST(Se3, ComposeAndInverse) {
  std::mt19937_64 rng(4);
  const SE3 a = se3_exp(random_xi(rng, 1.0)), b = se3_exp(random_xi(rng, 2.0));
  const Eigen::Vector3d x(0.3, -0.2, 1.1);
  EXPECT_TRUE((a * b).apply(x).isApprox(a.apply(b.apply(x)), 1e-14));
  EXPECT_LT(max_diff((a * a.inverse()).matrix(), Eigen::Matrix4d::Identity()), 1e-14);
  EXPECT_LT(max_diff((a * b).matrix(), a.matrix() * b.matrix()), 1e-13);
}

TEST(Sim3, ComposeInverseAndMatrix) {
  std::mt19937_64 rng(5);
  const Sim3 a = random_sim3(rng), b = random_sim3(rng);
  const Eigen::Vector3d x(0.3, -0.2, 1.1);
  EXPECT_TRUE((a * b).apply(x).isApprox(a.apply(b.apply(x)), 1e-14));
  EXPECT_TRUE(a.inverse().apply(a.apply(x)).isApprox(x, 1e-14));
  const Sim3 id = a * a.inverse();
  EXPECT_NEAR(id.s, 1, 1e-15);
  EXPECT_TRUE(id.R.isApprox(Eigen::Matrix3d::Identity(), 1e-14));
  EXPECT_LT(id.t.norm(), 1e-14);
  EXPECT_LT(max_diff((a * b).matrix(), a.matrix() * b.matrix()), 1e-13);
  Eigen::MatrixX3d pts = testing::random_points(rng, 4);
  const Eigen::MatrixX3d moved = a.apply_rows(pts);
  for (int i = 0; i < 4; ++i)
    EXPECT_TRUE(moved.row(i).transpose().isApprox(a.apply(Eigen::Vector3d(pts.row(i))), 1e-15));
}

TEST(Umeyama, RecoversAKnownSimilarityExactly) {
  std::mt19937_64 rng(6);
  for (int trial = 0; trial < 10; ++trial) {
    const Sim3 truth = random_sim3(rng);
    const Eigen::MatrixX3d src = testing::random_points(rng, 3 + trial);
    const Eigen::MatrixX3d dst = truth.apply_rows(src);
    const UmeyamaResult fit = umeyama(src, dst);
    ASSERT_TRUE(fit.ok) << fit.reason;
    EXPECT_NEAR(fit.transform.s, truth.s, 1e-12);
    EXPECT_LT((fit.transform.R - truth.R).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT((fit.transform.t - truth.t).norm(), 1e-12);
    EXPECT_LT(fit.rms, 1e-12);
  }
}

TEST(Umeyama, RigidFitWithoutScale) {
  std::mt19937_64 rng(7);
  Sim3 truth = random_sim3(rng);
  truth.s = 1;
  const Eigen::MatrixX3d src = testing::random_points(rng, 8);
  const UmeyamaResult fit = umeyama(src, truth.apply_rows(src), false);
  ASSERT_TRUE(fit.ok);
  EXPECT_EQ(fit.transform.s, 1);
  EXPECT_LT((fit.transform.R - truth.R).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((fit.transform.t - truth.t).norm(), 1e-12);
  // A scaled copy fitted without scale leaves a residual; with scale it does not.
  Sim3 scaled = truth;
  scaled.s = 2;
  EXPECT_GT(umeyama(src, scaled.apply_rows(src), false).rms, 0.1);
  EXPECT_LT(umeyama(src, scaled.apply_rows(src), true).rms, 1e-12);
}

TEST(Umeyama, NoisyFitReportsItsResidual) {
  std::mt19937_64 rng(8);
  const Sim3 truth = random_sim3(rng);
  const Eigen::MatrixX3d src = testing::random_points(rng, 200);
  Eigen::MatrixX3d dst = truth.apply_rows(src);
  std::normal_distribution<double> noise(0, 0.01);
  for (int i = 0; i < dst.rows(); ++i)
    for (int k = 0; k < 3; ++k) dst(i, k) += noise(rng);
  const UmeyamaResult fit = umeyama(src, dst);
  ASSERT_TRUE(fit.ok);
  // rms ≈ σ√3 (three noisy coordinates) slightly reduced by the 7 fitted parameters.
  EXPECT_NEAR(fit.rms, 0.01 * std::sqrt(3.0), 0.003);
  double sse = 0;
  for (int i = 0; i < dst.rows(); ++i)
    sse += (dst.row(i).transpose() - fit.transform.apply(Eigen::Vector3d(src.row(i)))).squaredNorm();
  EXPECT_NEAR(fit.rms, std::sqrt(sse / dst.rows()), 1e-15);
  EXPECT_NEAR(fit.transform.s, truth.s, 0.01);
}

TEST(Umeyama, ReflectedTargetStillGivesAProperRotation) {
  std::mt19937_64 rng(9);
  const Eigen::MatrixX3d src = testing::random_points(rng, 10);
  Eigen::MatrixX3d dst = src;
  dst.col(0) *= -1;  // a mirror image: no rotation fits exactly
  const UmeyamaResult fit = umeyama(src, dst);
  ASSERT_TRUE(fit.ok);
  EXPECT_NEAR(fit.transform.R.determinant(), 1, 1e-12);
  EXPECT_GT(fit.rms, 0.01);
}

TEST(Umeyama, ErrorsAndDegenerateInput) {
  Eigen::MatrixX3d two(2, 3);
  two << 0, 0, 0, 1, 0, 0;
  EXPECT_THROW(umeyama(two, two), std::invalid_argument);
  try {
    umeyama(two, two);
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("at least 3"));
  }
  std::mt19937_64 rng(10);
  const Eigen::MatrixX3d three = testing::random_points(rng, 3), four = testing::random_points(rng, 4);
  EXPECT_THROW(umeyama(three, four), std::invalid_argument);
  Eigen::MatrixX3d with_nan = three;
  with_nan(1, 1) = NAN;
  EXPECT_THROW(umeyama(with_nan, three), std::invalid_argument);

  Eigen::MatrixX3d line(5, 3);
  for (int i = 0; i < 5; ++i) line.row(i) = Eigen::RowVector3d(1, 2, 3) + i * Eigen::RowVector3d(0.5, -0.1, 0.2);
  UmeyamaResult r = umeyama(line, line);
  EXPECT_FALSE(r.ok);
  EXPECT_THAT(r.reason, HasSubstr("collinear"));
  EXPECT_TRUE(std::isfinite(r.rms));
  EXPECT_EQ(r.transform.R, Eigen::Matrix3d::Identity());

  Eigen::MatrixX3d same(4, 3);
  same.rowwise() = Eigen::RowVector3d(1, 1, 1);
  r = umeyama(same, four);
  EXPECT_FALSE(r.ok);
  EXPECT_THAT(r.reason, HasSubstr("coincide"));

  // Fine source, but all destination points equal: the cross-covariance vanishes.
  const Eigen::MatrixX3d src = testing::random_points(rng, 6);
  Eigen::MatrixX3d dst(6, 3);
  dst.rowwise() = Eigen::RowVector3d(0.5, 0.5, 0.5);
  r = umeyama(src, dst);
  EXPECT_FALSE(r.ok);
  EXPECT_THAT(r.reason, HasSubstr("destination"));
}

}  // namespace
}  // namespace mvhr::geom
