#include "geom/projection.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <omp.h>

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

Tensord to_tensor(const Eigen::MatrixX3d& p) {
  Tensord t(Shape{p.rows(), 3});
  for (int i = 0; i < p.rows(); ++i)
    for (int k = 0; k < 3; ++k) t[3 * i + k] = p(i, k);
  return t;
}

Tensord delta_tensor(const Vector6d& d) {
  Tensord t(Shape{6});
  for (int k = 0; k < 6; ++k) t[k] = d[k];
  return t;
}

TEST(ProjectPoints, KnownCameraKnownPixel) {
  Camera c;
  c.name = "c";
  c.width = 128;
  c.height = 96;
  c.fx = c.fy = 100;
  c.cx = 64;
  c.cy = 48;
  ad::Taped tape;
  Tensord p(Shape{1, 3}, {0.1, -0.2, 2});
  const auto out = project_points(tape.constant(p), c).value();
  EXPECT_EQ(out.shape(), (Shape{1, 3}));
  EXPECT_DOUBLE_EQ(out[0], 69);  // 100 · 0.05 + 64
  EXPECT_DOUBLE_EQ(out[1], 38);  // 100 · (−0.1) + 48
  EXPECT_DOUBLE_EQ(out[2], 2);
}

TEST(ProjectPoints, MatchesCameraProjectAndReportsInvalidPoints) {
  std::mt19937_64 rng(1);
  const Camera c = testing::random_camera(rng);
  Eigen::MatrixX3d pts = testing::random_points(rng, 50, 1.5);
  pts.row(7) = c.center().transpose() - 0.5 * c.R.row(2);    // behind the camera
  pts.row(8) = c.center().transpose() + 0.005 * c.R.row(2);  // in front of it but before the near plane
  const Tensord pt = to_tensor(pts);
  ad::Taped tape;
  std::vector<std::uint8_t> valid;
  const auto out = project_points(tape.constant(pt), c, Vard{}, valid).value();
  ASSERT_EQ(valid.size(), 50u);
  for (int i = 0; i < 50; ++i) {
    const Eigen::Vector3d x = pts.row(i).transpose();
    const auto uv = c.project(x);
    EXPECT_EQ(valid[i], uv.has_value() ? 1 : 0) << i;
    EXPECT_NEAR(out[3 * i + 2], c.to_camera(x).z(), 1e-12);
    if (uv) {
      EXPECT_NEAR(out[3 * i], uv->x(), 1e-9);
      EXPECT_NEAR(out[3 * i + 1], uv->y(), 1e-9);
    } else {
      EXPECT_EQ(out[3 * i], 0);
      EXPECT_EQ(out[3 * i + 1], 0);
    }
  }
  EXPECT_EQ(valid[7], 0);
  EXPECT_EQ(valid[8], 0);
  EXPECT_LT(out[3 * 7 + 2], 0);
}

TEST(ProjectPoints, PoseDeltaIsALeftSe3Perturbation) {
  std::mt19937_64 rng(2);
  const Camera c = testing::random_camera(rng);
  Vector6d d;
  d << 0.05, -0.1, 0.2, 0.03, -0.02, 0.04;
  // perturb_camera: [R' | t'] = Exp(δ)·[R | t].
  const Camera moved = perturb_camera(c, d);
  const SE3 expect = se3_exp(d) * SE3{c.R, c.t};
  EXPECT_LT((moved.R - expect.R).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_LT((moved.t - expect.t).norm(), 1e-14);
  const Eigen::MatrixX3d pts = testing::random_points(rng, 20);
  const Tensord pt = to_tensor(pts), dt = delta_tensor(d);
  ad::Taped tape;
  const auto out = project_points(tape.constant(pt), c, tape.constant(dt)).value();
  for (int i = 0; i < 20; ++i) {
    const auto uv = moved.project(pts.row(i).transpose());
    ASSERT_TRUE(uv.has_value());
    EXPECT_NEAR(out[3 * i], uv->x(), 1e-9);
    EXPECT_NEAR(out[3 * i + 1], uv->y(), 1e-9);
  }
  // δ = 0 changes nothing.
  const Tensord d0 = delta_tensor(Vector6d::Zero());
  const auto zero = project_points(tape.constant(pt), c, tape.constant(d0)).value();
  const auto none = project_points(tape.constant(pt), c).value();
  for (int i = 0; i < 60; ++i) EXPECT_EQ(zero[i], none[i]);
}

// Pixel coordinates are ~10²-10³ (focal 500) and L = Σ w·out sums 3N of them, so L ≈ 1e4: its roundoff
// (~1e-12) divided by 2·eps (2e-6) gives ~1e-6 absolute noise in each numeric derivative. atol 1e-5 covers that;
// rtol 1e-6 keeps the check sharp for the large derivatives (∂u/∂x ≈ fx/z ≈ 125).
ad::GradCheckOptions projection_options() {
  ad::GradCheckOptions o;
  o.rtol = 1e-6;
  o.atol = 1e-5;
  return o;
}

void check_projection_gradients(const Vector6d& d, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  const Camera c = testing::random_camera(rng);
  Eigen::MatrixX3d pts = testing::random_points(rng, 12);
  pts.row(3) = c.center().transpose() - 0.5 * c.R.row(2);  // invalid (behind): u, v constant, z differentiable
  const auto res =
      ad::check_gradients([&](ad::Taped&, std::span<const Vard> in) { return project_points(in[0], c, in[1]); },
                          {to_tensor(pts), delta_tensor(d)}, projection_options());
  EXPECT_TRUE(res.ok) << res.report;
  EXPECT_EQ(res.checked, 36 + 6);
}

TEST(ProjectPoints, GradientsWithRespectToPointsAndPoseDelta) {
  Vector6d d;
  d << 0.1, -0.2, 0.15, 0.3, -0.25, 0.2;  // θ ≈ 0.44: the closed-form branch
  check_projection_gradients(d, 3);
}

TEST(ProjectPoints, GradientsAtSmallAndZeroPoseDelta) {
  Vector6d d;
  d << 0.01, 0.02, -0.01, 0.004, -0.003, 0.002;  // θ ≈ 0.005: the series branch
  check_projection_gradients(d, 4);
  check_projection_gradients(Vector6d::Zero(), 5);  // the usual starting point of camera refinement
}

TEST(ProjectPoints, GradientsWithoutPoseDelta) {
  std::mt19937_64 rng(6);
  const Camera c = testing::random_camera(rng);
  const auto res = ad::check_gradients([&](ad::Taped&, std::span<const Vard> in) { return project_points(in[0], c); },
                                       {to_tensor(testing::random_points(rng, 10))}, projection_options());
  EXPECT_TRUE(res.ok) << res.report;
}

TEST(ProjectPoints, InvalidPointsGetNoPixelGradient) {
  std::mt19937_64 rng(7);
  const Camera c = testing::random_camera(rng);
  Eigen::MatrixX3d pts(1, 3);
  pts.row(0) = c.center().transpose() - 0.5 * c.R.row(2);
  const Tensord pt = to_tensor(pts);
  ad::Taped tape;
  const Vard p = tape.input(pt);
  const Vard out = project_points(p, c);
  // L = u + v: no gradient reaches the point.
  Tensord w(Shape{1, 3}, {1, 1, 0});
  tape.backward(ad::sum(ad::mul(out, tape.constant(w))));
  const auto g = p.grad();
  for (int k = 0; k < 3; ++k) EXPECT_EQ(g[k], 0);
}

TEST(ProjectPoints, FloatMatchesDouble) {
  std::mt19937_64 rng(8);
  const Camera c = testing::random_camera(rng);
  const Eigen::MatrixX3d pts = testing::random_points(rng, 30);
  const Tensord pd = to_tensor(pts);
  const ad::Tensorf pf = pd.cast<float>();
  Vector6d d;
  d << 0.1, 0.0, -0.1, 0.05, 0.02, -0.03;
  const ad::Tensorf df = delta_tensor(d).cast<float>();
  ad::Taped td;
  ad::Tapef tf;
  const Tensord dd = delta_tensor(d);
  const auto od = project_points(td.constant(pd), c, td.constant(dd)).value();
  const auto of = project_points(tf.constant(pf), c, tf.constant(df)).value();
  for (int i = 0; i < 90; ++i) EXPECT_NEAR(of[i], od[i], 1e-3);  // float: ~1e-7 relative of pixel values ≤ 1e3
}

TEST(ProjectPoints, GradientsAreIdenticalForAnyThreadCount) {
  // 20000 points: the δ-gradient reduction runs over several fixed blocks, in parallel when threads allow.
  std::mt19937_64 rng(10);
  const Camera c = testing::random_camera(rng);
  const Tensord pt = to_tensor(testing::random_points(rng, 20000));
  Vector6d d;
  d << 0.1, 0.2, -0.1, 0.05, -0.04, 0.03;
  const Tensord dt = delta_tensor(d);
  auto grads = [&](int threads) {
    omp_set_num_threads(threads);
    ad::Taped tape;
    const Vard p = tape.input(pt), delta = tape.input(dt);
    tape.backward(ad::sum(ad::square(project_points(p, c, delta))));
    return std::make_pair(ad::to_tensor(p.grad()), ad::to_tensor(delta.grad()));
  };
  const int max_threads = omp_get_max_threads();
  const auto one = grads(1), two = grads(2);
  omp_set_num_threads(max_threads);
  for (int k = 0; k < 6; ++k) EXPECT_EQ(one.second[k], two.second[k]) << k;
  for (ad::Index i = 0; i < one.first.numel(); ++i) ASSERT_EQ(one.first[i], two.first[i]) << i;
}

TEST(ProjectPoints, ChecksShapesAndCamera) {
  std::mt19937_64 rng(9);
  const Camera c = testing::random_camera(rng);
  ad::Taped tape;
  Tensord bad(Shape{4, 2}), good(Shape{4, 3}), delta5(Shape{5});
  try {
    project_points(tape.constant(bad), c);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "project_points: points_world must be [N, 3], got [4, 2]");
  }
  EXPECT_THROW(project_points(tape.constant(good), c, tape.constant(delta5)), std::invalid_argument);
  Camera broken = c;
  broken.fx = 0;
  EXPECT_THAT([&] { project_points(tape.constant(good), broken); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("fx = 0")));
}

}  // namespace
}  // namespace mvhr::geom
