// The person evidence from a single-view regressor's maps (train/person_evidence.h), on hand-made scenes whose
// answer is known: the chordal mean of measured orientations, the upright turn, the triangulated body centre and
// the ground plane's normal.
#include "train/person_evidence.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <random>

#include "geom/camera.h"
#include "geom/rotation.h"

namespace mvhr::train {
namespace {

Eigen::Matrix3d rot(const Eigen::Vector3d& axis_angle) { return geom::axis_angle_to_matrix(axis_angle); }

Eigen::Matrix3d row_major(const ad::Tensorf& t, Index k) {
  Eigen::Matrix3d R;
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) R(a, b) = double(t[k * 9 + 3 * a + b]);
  return R;
}

// T tokens with confidences h, orientations R_t (row-major) and positions p.
Stage3Scene scene_of(const std::vector<Eigen::Matrix3d>& R, const std::vector<float>& h) {
  Stage3Scene s;
  s.name = "hand-made";
  const Index T = Index(R.size());
  s.orient = ad::Tensorf(ad::Shape{T, 9});
  s.h = ad::Tensorf(ad::Shape{T, 1});
  s.p = ad::Tensorf(ad::Shape{T, 3});
  for (Index t = 0; t < T; ++t) {
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) s.orient[t * 9 + 3 * a + b] = float(R[std::size_t(t)](a, b));
    s.h[t] = h[std::size_t(t)];
  }
  return s;
}

TEST(PersonEvidence, MeasuredRootsAreTheWeightedChordalMeanPerPerson) {
  const Eigen::Matrix3d A = rot({0.3, -0.2, 0.1}), B = rot({-0.1, 1.2, 0.4});
  // Person 1: three tokens at A (two of them with weight 1, one nearly 0) and one at B with weight 1: the mean of
  // 2.0·A + 1·B (γ = 1) projected onto SO(3). Person 2: one token at B. Person 3: no tokens.
  const Stage3Scene s = scene_of({A, A, A, B, B}, {1, 1, 1e-6f, 1, 0.5f});
  const std::vector<std::int32_t> labels = {1, 1, 1, 1, 2};
  const ad::Tensorf out = measured_roots(s, labels, {0, 1, 2}, 1.0, false);
  ASSERT_EQ(out.shape(), (ad::Shape{3, 9}));
  const Eigen::Matrix3d want = geom::nearest_rotation((2.0 + 1e-6) * A + B);
  EXPECT_LT((row_major(out, 0) - want).norm(), 1e-5);
  EXPECT_LT((row_major(out, 1) - B).norm(), 1e-5);
  EXPECT_LT((row_major(out, 2) - Eigen::Matrix3d::Identity()).norm(), 1e-6) << "a person without tokens";
  // γ = 2 weighs by h²: the nearly-zero token counts for even less, the answer is the same to float precision.
  EXPECT_LT((row_major(measured_roots(s, labels, {0}, 2.0, false), 0) - want).norm(), 1e-5);
  // Only the listed rows come back, in their order.
  EXPECT_LT((row_major(measured_roots(s, labels, {1}, 1.0, false), 0) - B).norm(), 1e-5);
}

TEST(PersonEvidence, UprightKeepsTheHeadingAndAlignsTheUpAxis) {
  const Eigen::Vector3d up = Eigen::Vector3d(0.1, -1, 0.2).normalized();
  const Eigen::Matrix3d R = rot({0.4, 0.9, -0.3});
  const Eigen::Matrix3d U = upright(R, up);
  EXPECT_LT((U.transpose() * U - Eigen::Matrix3d::Identity()).norm(), 1e-12);
  EXPECT_NEAR(U.determinant(), 1, 1e-12);
  EXPECT_LT((U.col(1) - up).norm(), 1e-12) << "the body's y axis is the scene's up";
  // The smallest rotation: U = Q R with Q about the axis R.col(1) × up, so U·R⁻¹ fixes that axis.
  const Eigen::Vector3d axis = R.col(1).cross(up).normalized();
  EXPECT_LT(((U * R.transpose()) * axis - axis).norm(), 1e-12);
  // Already upright: unchanged. And measured_roots applies it when the scene has an up direction.
  EXPECT_LT((upright(U, up) - U).norm(), 1e-12);
  Stage3Scene s = scene_of({R}, {1});
  s.up = up;
  EXPECT_LT((row_major(measured_roots(s, {1}, {0}, 1.0, true), 0) - U).norm(), 1e-5);
  EXPECT_LT((row_major(measured_roots(s, {1}, {0}, 1.0, false), 0) - R).norm(), 1e-5);
}

TEST(PersonEvidence, MeasuredCentresTriangulateTheMedianCentrePerView) {
  Stage3Scene s;
  s.name = "two views";
  const Eigen::Vector3d X(0.2, 0.1, 0.3), Y(-0.4, 0.2, 0.1);
  for (int v = 0; v < 3; ++v) {
    ViewData vd;
    vd.camera = geom::look_at("cam" + std::to_string(v), 256, 256, 300,
                              Eigen::Vector3d(3 * std::cos(2.0 * v), -1, 3 * std::sin(2.0 * v)),
                              Eigen::Vector3d::Zero(), -Eigen::Vector3d::UnitY());
    s.views.push_back(vd);
  }
  // Person 1: tokens 0..2, every view sees its centre X, with one outlier token in view 0 (the median ignores it).
  // Person 2: token 3, seen in view 1 only: no centre.
  s.h = ad::Tensorf(ad::Shape{4, 1});
  for (Index t = 0; t < 4; ++t) s.h[t] = 0.9f;
  for (int v = 0; v < 3; ++v)
    for (int t = 0; t < 3; ++t) {
      const Eigen::Vector2d uv = *s.views[std::size_t(v)].camera.project(X);
      s.centres.push_back({t, v, v == 0 && t == 2 ? Eigen::Vector2d(uv + Eigen::Vector2d(80, -60)) : uv});
    }
  s.centres.push_back({3, 1, *s.views[1].camera.project(Y)});
  std::vector<std::uint8_t> has;
  const ad::Tensorf c = measured_centres(s, {1, 1, 1, 2}, 2, 1.0, has);
  ASSERT_EQ(has, (std::vector<std::uint8_t>{1, 0}));
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(c[a], X[a], 1e-4);
  for (int a = 0; a < 3; ++a) EXPECT_EQ(c[3 + a], 0.f);
  // A sample of a token outside the labels is a broken invariant.
  s.centres.push_back({9, 0, Eigen::Vector2d(1, 1)});
  EXPECT_THROW(measured_centres(s, {1, 1, 1, 2}, 2, 1.0, has), std::logic_error);
}

TEST(PersonEvidence, GroundUpIsTheNormalOfTheNonHumanTokensPlaneTowardsTheCameras) {
  Stage3Scene s;
  s.name = "floor";
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  // A tilted floor through (0, 0.5, 0) with normal n (y down: the cameras above it look along +y's opposite), 200
  // non-human tokens on it, 60 non-human outliers above it and 100 human tokens standing on it.
  const Eigen::Vector3d n = Eigen::Vector3d(0.1, -1, 0.15).normalized();
  const Eigen::Vector3d a = n.unitOrthogonal(), b = n.cross(a), o(0, 0.5, 0);
  std::vector<Eigen::Vector3d> pts;
  std::vector<float> h;
  for (int k = 0; k < 200; ++k) pts.push_back(o + 2 * u(rng) * a + 2 * u(rng) * b), h.push_back(0.1f);
  for (int k = 0; k < 60; ++k)
    pts.push_back(o + u(rng) * a + u(rng) * b + (0.3 + std::abs(u(rng))) * n), h.push_back(0.2f);
  for (int k = 0; k < 100; ++k) pts.push_back(o + 0.1 * u(rng) * a + (0.2 + std::abs(u(rng))) * n), h.push_back(0.9f);
  s.p = ad::Tensorf(ad::Shape{Index(pts.size()), 3});
  s.h = ad::Tensorf(ad::Shape{Index(pts.size()), 1});
  for (std::size_t k = 0; k < pts.size(); ++k) {
    for (int c = 0; c < 3; ++c) s.p[Index(k) * 3 + c] = float(pts[k][c]);
    s.h[Index(k)] = h[k];
  }
  for (int v = 0; v < 2; ++v) {
    ViewData vd;
    vd.camera = geom::look_at("cam" + std::to_string(v), 64, 64, 50, o + 3 * n + Eigen::Vector3d(v ? 1 : -1, 0, 0), o,
                              -n.unitOrthogonal());
    s.views.push_back(vd);
  }
  const std::optional<Eigen::Vector3d> up = ground_up(s);
  ASSERT_TRUE(up.has_value());
  EXPECT_GT(up->dot(n), 0.999) << "the normal, turned towards the cameras";
  // Fewer than 20 non-human tokens: no plane.
  for (Index t = 0; t < s.h.numel(); ++t) s.h[t] = t < 19 ? 0.1f : 0.9f;
  EXPECT_FALSE(ground_up(s).has_value());
}

}  // namespace
}  // namespace mvhr::train
