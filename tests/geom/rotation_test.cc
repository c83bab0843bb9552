#include "geom/rotation.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <omp.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cmath>
#include <random>

#include "autodiff/gradcheck.h"
#include "autodiff/ops_elementwise.h"
#include "autodiff/ops_reduce.h"
#include "geom/testing.h"

namespace mvhr::geom {
namespace {

using ad::Shape;
using ad::Tensord;
using ad::Vard;

Eigen::Matrix3d rz90() {
  Eigen::Matrix3d R;
  R << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  return R;
}
Eigen::Matrix3d rx90() {
  Eigen::Matrix3d R;
  R << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  return R;
}

double max_abs(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) { return (a - b).cwiseAbs().maxCoeff(); }

// ---- plain double ---------------------------------------------------------------------------------------------

TEST(Rotation, HandComputedNinetyDegrees) {
  const double h = std::sqrt(0.5);
  EXPECT_LT(max_abs(quat_to_matrix(Eigen::Vector4d(h, 0, 0, h)), rz90()), 1e-15);
  EXPECT_LT(max_abs(quat_to_matrix(Eigen::Vector4d(h, h, 0, 0)), rx90()), 1e-15);
  EXPECT_LT(max_abs(quat_to_matrix(Eigen::Vector4d(2, 0, 0, 2)), rz90()), 1e-15);  // normalised inside
  EXPECT_LT(max_abs(axis_angle_to_matrix(Eigen::Vector3d(0, 0, M_PI / 2)), rz90()), 1e-15);
  EXPECT_LT(max_abs(axis_angle_to_matrix(Eigen::Vector3d(M_PI / 2, 0, 0)), rx90()), 1e-15);
  EXPECT_LT(max_abs(axis_angle_to_matrix_smplx(Eigen::Vector3d(0, 0, M_PI / 2)), rz90()), 1e-7);
  EXPECT_TRUE(matrix_to_quat(rz90()).isApprox(Eigen::Vector4d(h, 0, 0, h), 1e-15));
  EXPECT_TRUE(matrix_to_axis_angle(rx90()).isApprox(Eigen::Vector3d(M_PI / 2, 0, 0), 1e-15));
  Vector6d six;
  six << 0, 1, 0, -1, 0, 0;  // columns 0 and 1 of Rz(90°)
  EXPECT_EQ(matrix_to_rot6d(rz90()), six);
  EXPECT_LT(max_abs(rot6d_to_matrix(six), rz90()), 1e-15);
  EXPECT_NEAR(rotation_angle_between(Eigen::Matrix3d::Identity(), rz90()), M_PI / 2, 1e-15);
  EXPECT_EQ(quat_to_matrix(Eigen::Vector4d::Zero()), Eigen::Matrix3d::Identity());
}

TEST(Rotation, HatAndVee) {
  const Eigen::Vector3d a(0.3, -1.2, 2), b(-0.7, 0.1, 0.4);
  EXPECT_TRUE((hat(a) * b).isApprox(a.cross(b), 1e-15));
  EXPECT_EQ(vee(hat(a)), a);
}

TEST(Rotation, QuaternionRoundTripCoversEveryShepperdBranch) {
  std::mt19937_64 rng(1);
  std::normal_distribution<double> n(0, 1);
  std::vector<Eigen::Vector4d> qs;
  for (int i = 0; i < 200; ++i) qs.emplace_back(n(rng), n(rng), n(rng), n(rng));
  // Near-π rotations (w ≈ 0) about each axis pick the x, y and z branches.
  qs.emplace_back(1e-9, 1, 0.1, 0.2);
  qs.emplace_back(1e-9, 0.1, 1, 0.2);
  qs.emplace_back(0, 0.2, 0.1, 1);
  for (Eigen::Vector4d q : qs) {
    q.normalize();
    if (q[0] < 0) q = -q;
    const Eigen::Vector4d back = matrix_to_quat(quat_to_matrix(q));
    // At w = 0 exactly, q and −q are both valid with w ≥ 0.
    const double err = std::min((back - q).norm(), (back + q).norm());
    EXPECT_LT(err, 1e-14) << q.transpose();
    EXPECT_GE(back[0], 0);
    EXPECT_NEAR(back.norm(), 1, 1e-15);
  }
}

TEST(Rotation, AxisAngleRoundTripIncludingNearZeroAndNearPi) {
  std::mt19937_64 rng(2);
  std::normal_distribution<double> n(0, 1);
  std::vector<Eigen::Vector3d> rs;
  for (int i = 0; i < 100; ++i) {
    Eigen::Vector3d axis(n(rng), n(rng), n(rng));
    axis.normalize();
    for (double angle : {0.0, 1e-12, 1e-8, 1e-5, 1e-3, 0.5, 2.0, 3.0, M_PI - 1e-4, M_PI - 1e-8})
      rs.push_back(angle * axis);
  }
  for (const Eigen::Vector3d& r : rs) {
    const Eigen::Matrix3d R = axis_angle_to_matrix(r);
    EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 4e-15);  // a few ulps
    const Eigen::Vector3d back = matrix_to_axis_angle(R);
    // Near π the axis is determined to ~eps/sin(θ/2)-ish; 1e-12 absolute is far below any use.
    EXPECT_LT((back - r).norm(), 1e-12) << r.transpose();
  }
  // At exactly π, r and −r are the same rotation.
  const Eigen::Vector3d r_pi = M_PI * Eigen::Vector3d(1, 2, 2) / 3;
  const Eigen::Vector3d b = matrix_to_axis_angle(axis_angle_to_matrix(r_pi));
  EXPECT_LT(std::min((b - r_pi).norm(), (b + r_pi).norm()), 1e-12);
  EXPECT_NEAR(b.norm(), M_PI, 1e-14);
}

TEST(Rotation, AxisAngleIsAccurateNearZero) {
  // Second-order Taylor expansion: R = I + K + K²/2 + O(θ³) with K = [r]×.
  const Eigen::Vector3d r(1e-7, -2e-7, 3e-7);
  const Eigen::Matrix3d K = hat(r);
  const Eigen::Matrix3d expect = Eigen::Matrix3d::Identity() + K + 0.5 * K * K;
  EXPECT_LT(max_abs(axis_angle_to_matrix(r), expect), 1e-20 + 1e-16);  // O(θ³) ≈ 1e-20, plus rounding of 1
  EXPECT_LT((matrix_to_axis_angle(axis_angle_to_matrix(r)) - r).norm(), 1e-22);
  EXPECT_EQ(axis_angle_to_matrix(Eigen::Vector3d::Zero()), Eigen::Matrix3d::Identity());
  EXPECT_EQ(matrix_to_axis_angle(Eigen::Matrix3d::Identity()), Eigen::Vector3d::Zero());
}

TEST(Rotation, SmplxVariantMatchesTheAccurateFormToItsEpsilon) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-2, 2);
  for (int i = 0; i < 50; ++i) {
    const Eigen::Vector3d r(u(rng), u(rng), u(rng));
    // θ differs by at most ‖(1e-8, 1e-8, 1e-8)‖ ≈ 1.7e-8, and so does R (entries are 1-Lipschitz in θ, k).
    EXPECT_LT(max_abs(axis_angle_to_matrix_smplx(r), axis_angle_to_matrix(r)), 5e-8);
  }
  // At r = 0, smplx's k = 0 so R is exactly I.
  EXPECT_EQ(axis_angle_to_matrix_smplx(Eigen::Vector3d::Zero()), Eigen::Matrix3d::Identity());
  // The 1e-8 is visible: for a tiny r the angle is dominated by it, so R is not I + [r]×.
  const Eigen::Vector3d tiny(1e-9, 0, 0);
  const double smplx_angle = (tiny + Eigen::Vector3d::Constant(1e-8)).norm();
  EXPECT_NEAR(axis_angle_to_matrix_smplx(tiny)(2, 1), std::sin(smplx_angle) * 1e-9 / smplx_angle, 1e-24);
}

TEST(Rotation, SixDRoundTripAndGramSchmidt) {
  std::mt19937_64 rng(4);
  for (int i = 0; i < 100; ++i) {
    const Eigen::Matrix3d R = testing::random_rotation(rng);
    // Gram–Schmidt of an exact rotation's 6D gives it back.
    EXPECT_LT(max_abs(rot6d_to_matrix(matrix_to_rot6d(R)), R), 1e-15);
  }
  // A non-orthogonal, unnormalised input: orthonormal result, det +1, first column along a1, second in span.
  Vector6d x;
  x << 2, 0.5, -1, 0.3, 3, 0.2;
  const Eigen::Matrix3d R = rot6d_to_matrix(x);
  EXPECT_LT(max_abs(R.transpose() * R, Eigen::Matrix3d::Identity()), 1e-15);
  EXPECT_NEAR(R.determinant(), 1, 1e-15);
  EXPECT_TRUE(R.col(0).isApprox(x.head<3>().normalized(), 1e-15));
  EXPECT_NEAR(R.col(2).dot(x.tail<3>()), 0, 1e-15);
  EXPECT_GT(R.col(1).dot(x.tail<3>()), 0);
}

TEST(Rotation, GeodesicAngle) {
  std::mt19937_64 rng(5);
  for (double angle : {0.0, 1e-9, 1e-4, 1.0, 3.0, M_PI - 1e-7}) {
    const Eigen::Matrix3d A = testing::random_rotation(rng);
    const Eigen::Vector3d axis = Eigen::Vector3d(0.2, -0.5, 0.8).normalized();
    const Eigen::Matrix3d B = A * axis_angle_to_matrix(angle * axis);
    EXPECT_NEAR(rotation_angle_between(A, B), angle, 1e-14 + 1e-15 * angle) << angle;
    EXPECT_NEAR(rotation_angle_between(B, A), angle, 1e-14 + 1e-15 * angle);
  }
}

// nearest_rotation: a rotation is its own nearest; the chordal mean of R exp(±δ k) is R; a scaled, perturbed
// rotation comes back to a rotation no farther from every other rotation's distance minimum (checked against a
// brute-force search over small perturbations); a reflection's nearest rotation has det +1; 0 gives I.
TEST(Rotation, NearestRotationIsTheChordalProjection) {
  std::mt19937_64 rng(9);
  for (int k = 0; k < 5; ++k) {
    const Eigen::Matrix3d R = testing::random_rotation(rng);
    EXPECT_LT(max_abs(nearest_rotation(R), R), 1e-12);
    EXPECT_LT(max_abs(nearest_rotation(2.5 * R), R), 1e-12);
    const Eigen::Vector3d d = 0.4 * Eigen::Vector3d(0.3, -0.8, 0.5).normalized();
    EXPECT_LT(max_abs(nearest_rotation(R * axis_angle_to_matrix(d) + R * axis_angle_to_matrix(-d)), R), 1e-12);
    Eigen::Matrix3d M = R;
    std::normal_distribution<double> n(0, 0.2);
    for (int a = 0; a < 9; ++a) M(a / 3, a % 3) += n(rng);
    const Eigen::Matrix3d P = nearest_rotation(M);
    EXPECT_LT(max_abs(P.transpose() * P, Eigen::Matrix3d::Identity()), 1e-12);
    EXPECT_NEAR(P.determinant(), 1.0, 1e-12);
    for (int trial = 0; trial < 200; ++trial) {
      const Eigen::Vector3d e(n(rng), n(rng), n(rng));
      EXPECT_LE((M - P).norm(), (M - P * axis_angle_to_matrix(0.1 * e)).norm() + 1e-12);
    }
  }
  const Eigen::Matrix3d flip = Eigen::Vector3d(1, 1, -1).asDiagonal();
  EXPECT_NEAR(nearest_rotation(flip).determinant(), 1.0, 1e-12);
  EXPECT_EQ(nearest_rotation(Eigen::Matrix3d::Zero()), Eigen::Matrix3d::Identity());
}

// ---- autodiff ops -----------------------------------------------------------------------------------------------

// Every op's forward matches the double reference on each row, in float and double.
template <class T>
void check_forward_matches_reference() {
  std::mt19937_64 rng(6);
  std::uniform_real_distribution<double> u(-1.5, 1.5);
  const int n = 37;  // rot6d runs kLanes-row blocks (4 double, 8 float) plus a scalar tail: both are covered
  ad::Tensor<T> q(Shape{n, 4}), r(Shape{n, 3}), x(Shape{n, 6}), m(Shape{n, 9});
  for (auto* t : {&q, &r, &x, &m})
    for (ad::Index i = 0; i < t->numel(); ++i) (*t)[i] = T(u(rng));
  ad::Tape<T> tape;
  const auto Rq = quat_to_matrix(tape.constant(q)).value();
  const auto Rr = axis_angle_to_matrix(tape.constant(r)).value();
  const auto Rx = rot6d_to_matrix(tape.constant(x)).value();
  const auto Sx = matrix_to_rot6d(tape.constant(m)).value();
  ASSERT_EQ(Rq.shape(), (Shape{n, 9}));
  ASSERT_EQ(Sx.shape(), (Shape{n, 6}));
  const double tol = std::is_same_v<T, float> ? 2e-6 : 4e-15;  // a few ulps of values ≤ 1 (other op order)
  for (int i = 0; i < n; ++i) {
    const Eigen::Matrix3d eq = quat_to_matrix(Eigen::Vector4d(q[4 * i], q[4 * i + 1], q[4 * i + 2], q[4 * i + 3]));
    const Eigen::Matrix3d er = axis_angle_to_matrix_smplx(Eigen::Vector3d(r[3 * i], r[3 * i + 1], r[3 * i + 2]));
    Vector6d xi;
    for (int k = 0; k < 6; ++k) xi[k] = x[6 * i + k];
    const Eigen::Matrix3d ex = rot6d_to_matrix(xi);
    Eigen::Matrix3d mi;
    for (int k = 0; k < 9; ++k) mi(k / 3, k % 3) = m[9 * i + k];
    const Vector6d es = matrix_to_rot6d(mi);
    for (int k = 0; k < 9; ++k) {
      EXPECT_NEAR(Rq[9 * i + k], eq(k / 3, k % 3), tol);
      EXPECT_NEAR(Rr[9 * i + k], er(k / 3, k % 3), tol);
      EXPECT_NEAR(Rx[9 * i + k], ex(k / 3, k % 3), tol);
    }
    for (int k = 0; k < 6; ++k) EXPECT_EQ(Sx[6 * i + k], T(es[k]));
  }
}
TEST(RotationOps, ForwardMatchesReferenceDouble) { check_forward_matches_reference<double>(); }
TEST(RotationOps, ForwardMatchesReferenceFloat) { check_forward_matches_reference<float>(); }

TEST(RotationOps, ResultsAreIdenticalForAnyThreadCount) {
  // 5003 rows: parallel chunks, SIMD blocks and a scalar tail; which rows take which path depends only on N.
  const ad::Tensorf x = ad::random_tensor(Shape{5003, 6}, 16, -1, 1).cast<float>();
  auto run = [&](int threads) {
    omp_set_num_threads(threads);
    ad::Tapef tape;
    const ad::Varf v = tape.input(x);
    const ad::Varf R = rot6d_to_matrix(v);
    tape.backward(ad::sum(ad::square(R)));
    return std::make_pair(ad::to_tensor(R.value()), ad::to_tensor(v.grad()));
  };
  const int max_threads = omp_get_max_threads();
  const auto one = run(1), two = run(2), three = run(3);
  omp_set_num_threads(max_threads);
  for (ad::Index i = 0; i < one.first.numel(); ++i) {
    ASSERT_EQ(one.first[i], two.first[i]) << i;
    ASSERT_EQ(one.first[i], three.first[i]) << i;
  }
  for (ad::Index i = 0; i < one.second.numel(); ++i) {
    ASSERT_EQ(one.second[i], two.second[i]) << i;
    ASSERT_EQ(one.second[i], three.second[i]) << i;
  }
}

TEST(RotationOps, ShapeErrorsNameOpArgumentAndShapes) {
  ad::Taped tape;
  Tensord bad(Shape{4, 5});
  auto message = [&](auto op) {
    try {
      op(tape.constant(bad));
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  EXPECT_EQ(message([](const Vard& v) { return rot6d_to_matrix(v); }), "rot6d_to_matrix: x must be [N, 6], got [4, 5]");
  EXPECT_EQ(message([](const Vard& v) { return quat_to_matrix(v); }), "quat_to_matrix: q must be [N, 4], got [4, 5]");
  EXPECT_EQ(message([](const Vard& v) { return axis_angle_to_matrix(v); }),
            "axis_angle_to_matrix: r must be [N, 3], got [4, 5]");
  EXPECT_EQ(message([](const Vard& v) { return matrix_to_rot6d(v); }), "matrix_to_rot6d: R must be [N, 9], got [4, 5]");
  Tensord flat(Shape{6});
  EXPECT_THROW(rot6d_to_matrix(tape.constant(flat)), std::invalid_argument);
}

// Gradient checks in double. Each op is smooth where the inputs are drawn (norms bounded away from 0), so
// central differences with eps = 1e-6 are accurate to ~1e-10 relative (truncation eps² · |f'''| ≈ 1e-12,
// roundoff 1e-16/eps ≈ 1e-10); rtol 1e-6 leaves four orders of margin and still catches any wrong term.
ad::GradCheckOptions smooth_options() {
  ad::GradCheckOptions o;
  o.rtol = 1e-6;
  o.atol = 1e-8;
  return o;
}

TEST(RotationOps, QuatToMatrixGradient) {
  // Unnormalised quaternions (norms ~0.5-2): the gradient goes through the normalisation.
  Tensord q = ad::random_tensor(Shape{6, 4}, 11, -1, 1);
  for (int i = 0; i < 4; ++i) q[i] *= 2;  // one row with norm ≈ 2
  const auto res = ad::check_gradients([](ad::Taped&, std::span<const Vard> in) { return quat_to_matrix(in[0]); }, {q},
                                       smooth_options());
  EXPECT_TRUE(res.ok) << res.report;
  EXPECT_EQ(res.checked, 24);
}

TEST(RotationOps, AxisAngleToMatrixGradient) {
  Tensord r = ad::random_tensor(Shape{8, 3}, 12, -2, 2);
  // One row near π (‖r‖ ≈ 3.1) and one small (‖r‖ ≈ 0.01, far above the 1e-8 offset).
  r[0] = 1.8, r[1] = -1.8, r[2] = 1.7;
  r[3] = 0.006, r[4] = -0.005, r[5] = 0.004;
  const auto res = ad::check_gradients([](ad::Taped&, std::span<const Vard> in) { return axis_angle_to_matrix(in[0]); },
                                       {r}, smooth_options());
  EXPECT_TRUE(res.ok) << res.report;
}

TEST(RotationOps, Rot6dToMatrixGradient) {
  // 11 rows: two 4-row SIMD blocks and a 3-row scalar tail.
  const Tensord x = ad::random_tensor(Shape{11, 6}, 13, -1, 1);
  const auto res = ad::check_gradients([](ad::Taped&, std::span<const Vard> in) { return rot6d_to_matrix(in[0]); }, {x},
                                       smooth_options());
  EXPECT_TRUE(res.ok) << res.report;
}

TEST(RotationOps, MatrixToRot6dGradient) {
  const Tensord m = ad::random_tensor(Shape{5, 9}, 14, -1, 1);
  // Linear op: finite differences are exact up to roundoff.
  const auto res = ad::check_gradients([](ad::Taped&, std::span<const Vard> in) { return matrix_to_rot6d(in[0]); }, {m},
                                       smooth_options());
  EXPECT_TRUE(res.ok) << res.report;
}

TEST(RotationOps, GradientsAccumulateWhenAnInputIsUsedTwice) {
  // The second use writes the fresh gradient buffer (=), the first accumulates (+=).
  const Tensord x = ad::random_tensor(Shape{10, 6}, 15, -1, 1);  // a SIMD block and a tail, both paths
  const auto res = ad::check_gradients(
      [](ad::Taped&, std::span<const Vard> in) {
        const Vard a = rot6d_to_matrix(in[0]);
        const Vard b = ad::mul_scalar(rot6d_to_matrix(in[0]), 2.0);
        return ad::add(a, ad::mul(b, b));
      },
      {x}, smooth_options());
  EXPECT_TRUE(res.ok) << res.report;
  // matrix_to_rot6d(rot6d_to_matrix(x)) twice, added: exercises the += path of matrix_to_rot6d too.
  const auto res2 = ad::check_gradients(
      [](ad::Taped&, std::span<const Vard> in) {
        const Vard R = rot6d_to_matrix(in[0]);
        return ad::add(matrix_to_rot6d(R), matrix_to_rot6d(R));
      },
      {x}, smooth_options());
  EXPECT_TRUE(res2.ok) << res2.report;
}

}  // namespace
}  // namespace mvhr::geom
