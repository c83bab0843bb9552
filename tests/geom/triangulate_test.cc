// DLT triangulation: exact recovery from noiseless projections (random rigs, also far from the origin), a noise
// bound, weights and visibility, too few views, degenerate rigs, points behind cameras, and whole skeletons.
#include "geom/triangulate.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "geom/testing.h"

namespace mvhr::geom {
namespace {

using geom::Camera;

std::vector<Camera> random_rig(std::mt19937_64& rng, int n) {
  std::vector<Camera> cams;
  for (int v = 0; v < n; ++v) cams.push_back(geom::testing::random_camera(rng, "cam" + std::to_string(v)));
  return cams;
}

// The pinhole formula without the near-plane test (so it also "projects" points behind the camera).
Eigen::Vector2d pinhole(const Camera& c, const Eigen::Vector3d& x) {
  const Eigen::Vector3d p = c.to_camera(x);
  return {c.fx * p.x() / p.z() + c.cx, c.fy * p.y() / p.z() + c.cy};
}

std::vector<Eigen::Vector2d> observe(std::span<const Camera> cams, const Eigen::Vector3d& x) {
  std::vector<Eigen::Vector2d> px;
  for (const Camera& c : cams) px.push_back(pinhole(c, x));
  return px;
}

// A camera at `centre` with rotation R (world → camera).
Camera posed(const Eigen::Matrix3d& R, const Eigen::Vector3d& centre, const std::string& name = "c") {
  Camera c;
  c.name = name;
  c.width = 640;
  c.height = 480;
  c.fx = c.fy = 500;
  c.cx = 320;
  c.cy = 240;
  c.R = R;
  c.t = -(R * centre);
  return c;
}

TEST(TriangulatePoint, RecoversNoiselessPointsFromRandomRigs) {
  std::mt19937_64 rng(1);
  std::uniform_int_distribution<int> nv(2, 6);
  double worst = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const std::vector<Camera> cams = random_rig(rng, nv(rng));
    const Eigen::Vector3d x = geom::testing::random_points(rng, 1).row(0).transpose();
    const std::optional<TriangulatedPoint> r = triangulate_point(cams, observe(cams, x));
    ASSERT_TRUE(r.has_value()) << "trial " << trial;
    EXPECT_EQ(r->views, int(cams.size()));
    worst = std::max(worst, (r->point - x).norm());
    EXPECT_LT(r->rms_px, 1e-7);
  }
  // Conditioning: metres-scale scene, pixel-scale observations normalised by K⁻¹ — rounding only.
  EXPECT_LT(worst, 1e-10);
}

TEST(TriangulatePoint, WorldNormalisationHandlesRigsFarFromTheOrigin) {
  std::mt19937_64 rng(2);
  const Eigen::Vector3d offset(1e4, -5e3, 2e3);  // a rig in map coordinates, 10 km from the origin
  for (int trial = 0; trial < 50; ++trial) {
    std::vector<Camera> cams = random_rig(rng, 3);
    for (Camera& c : cams) c.t -= c.R * offset;  // the same rig, moved by `offset`
    const Eigen::Vector3d x = geom::testing::random_points(rng, 1).row(0).transpose() + offset;
    const std::optional<TriangulatedPoint> r = triangulate_point(cams, observe(cams, x));
    ASSERT_TRUE(r.has_value());
    // Relative to the coordinates' magnitude (1e4) the error is at rounding (1e-16 · 1e4 · condition).
    EXPECT_LT((r->point - x).norm(), 1e-8);
  }
}

// Gaussian pixel noise σ = 1 px, 4 random views at 4 m with f = 500 px: one view's lateral uncertainty is
// σ·z/f = 8 mm, so the triangulated point errs by about that (the depth direction is constrained by the other
// views). Over 500 points the mean stays below 1.2 cm and no point is off by more than 5 cm (observed: mean
// ≈ 0.8 cm, max ≈ 2.7 cm); the reweighted DLT is no worse than the plain one on average.
TEST(TriangulatePoint, ErrorUnderPixelNoiseIsBounded) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0, 1.0);
  double sum = 0, worst = 0, sum_plain = 0, rms2_sum = 0;
  constexpr int kTrials = 500;
  TriangulationOptions plain;
  plain.reweight_iterations = 0;
  for (int trial = 0; trial < kTrials; ++trial) {
    const std::vector<Camera> cams = random_rig(rng, 4);
    const Eigen::Vector3d x = geom::testing::random_points(rng, 1).row(0).transpose();
    std::vector<Eigen::Vector2d> px = observe(cams, x);
    for (Eigen::Vector2d& p : px) p += Eigen::Vector2d(noise(rng), noise(rng));
    const std::optional<TriangulatedPoint> r = triangulate_point(cams, px);
    const std::optional<TriangulatedPoint> rp = triangulate_point(cams, px, {}, plain);
    ASSERT_TRUE(r && rp);
    const double e = (r->point - x).norm();
    sum += e;
    sum_plain += (rp->point - x).norm();
    worst = std::max(worst, e);
    rms2_sum += r->rms_px * r->rms_px;
  }
  EXPECT_LT(sum / kTrials, 0.012);
  EXPECT_LT(worst, 0.05);
  EXPECT_LE(sum, sum_plain * 1.02);
  // Near the maximum-likelihood fit, 8 scalar residuals for 3 unknowns: rms² = Σ r² / 4 views has mean
  // σ²·(8 − 3)/4 = 1.25 px² (χ²₅/4: sd 0.79, so 0.035 for the mean of 500; ±0.12 is 3.5 sd).
  EXPECT_NEAR(rms2_sum / kTrials, 1.25, 0.12);
}

TEST(TriangulatePoint, WeightsAndVisibilitySelectObservations) {
  std::mt19937_64 rng(4);
  const std::vector<Camera> cams = random_rig(rng, 4);
  const Eigen::Vector3d x(0.3, -0.2, 0.5);
  std::vector<Eigen::Vector2d> px = observe(cams, x);
  px[2] += Eigen::Vector2d(40, -25);  // an outlier in view 2
  const std::vector<double> hidden = {1, 1, 0, 1};
  const std::optional<TriangulatedPoint> r = triangulate_point(cams, px, hidden);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->views, 3);
  EXPECT_LT((r->point - x).norm(), 1e-10) << "a zero weight removes the outlier entirely";
  // A down-weighted outlier pulls less than a full-weight one.
  const double e_full = (triangulate_point(cams, px)->point - x).norm();
  const double e_low = (triangulate_point(cams, px, std::vector<double>{1, 1, 0.1, 1})->point - x).norm();
  EXPECT_LT(e_low, 0.5 * e_full);
  // A non-finite observation counts as not visible.
  px[2] = Eigen::Vector2d(NAN, NAN);
  EXPECT_EQ(triangulate_point(cams, px)->views, 3);
}

TEST(TriangulatePoint, FewerThanTwoViewsGiveNullopt) {
  std::mt19937_64 rng(5);
  const std::vector<Camera> cams = random_rig(rng, 3);
  const Eigen::Vector3d x(0.1, 0.2, 0.3);
  const std::vector<Eigen::Vector2d> px = observe(cams, x);
  EXPECT_FALSE(triangulate_point({}, std::span<const Eigen::Vector2d>{}));
  EXPECT_FALSE(triangulate_point(std::span(cams).first(1), std::span(px).first(1)));
  EXPECT_FALSE(triangulate_point(cams, px, std::vector<double>{0, 1, 0}));
  EXPECT_TRUE(triangulate_point(cams, px, std::vector<double>{0, 1, 1}));
}

TEST(TriangulatePoint, DegenerateRigsGiveNullopt) {
  // Two cameras sharing a centre (a pure rotation): every point on the common ray fits.
  const Eigen::Vector3d x(0.2, 0.1, 5);
  const Camera a = posed(Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero(), "a");
  const Camera b = posed(Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitY()).matrix(), Eigen::Vector3d::Zero(), "b");
  const std::vector<Camera> same_centre = {a, b};
  EXPECT_FALSE(triangulate_point(same_centre, observe(same_centre, x)));
  // A point on the baseline of two cameras: both rays are the baseline.
  const Camera c = posed(Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 0, -2), "c");
  const std::vector<Camera> baseline = {a, c};
  EXPECT_FALSE(triangulate_point(baseline, observe(baseline, Eigen::Vector3d(0, 0, 3))));
  // Parallel rays (the same pixel in two translated, equally oriented cameras): the point is at infinity.
  const Camera d = posed(Eigen::Matrix3d::Identity(), Eigen::Vector3d(1, 0, 0), "d");
  const std::vector<Camera> parallel = {a, d};
  const std::vector<Eigen::Vector2d> same_pixel = {Eigen::Vector2d(300, 200), Eigen::Vector2d(300, 200)};
  EXPECT_FALSE(triangulate_point(parallel, same_pixel));
}

TEST(TriangulatePoint, PointsBehindACameraGiveNullopt) {
  // Two cameras at z = −4 looking along +z; (0, 0.3, −8) is behind both, yet the pinhole formula gives
  // consistent pixels for it, and the DLT solves them exactly.
  const Camera a = posed(Eigen::Matrix3d::Identity(), Eigen::Vector3d(-1, 0, -4), "a");
  const Camera b = posed(Eigen::Matrix3d::Identity(), Eigen::Vector3d(1, 0, -4), "b");
  const std::vector<Camera> front = {a, b};
  EXPECT_TRUE(triangulate_point(front, observe(front, Eigen::Vector3d(0, 0.3, 2))));
  EXPECT_FALSE(triangulate_point(front, observe(front, Eigen::Vector3d(0, 0.3, -8))));
  // Behind one camera only: a third camera at z = −7 facing +z sees (0.5, 0, −6) — which is behind a and b.
  const Camera c = posed(Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 0, -7), "c");
  const Camera e = posed(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()).matrix(), Eigen::Vector3d(0, 0, 2), "e");
  const std::vector<Camera> mixed = {c, e, a};  // c and e face the point; a faces away
  const Eigen::Vector3d x(0.5, 0.1, -6);
  EXPECT_TRUE(triangulate_point(std::span(mixed).first(2), observe(std::span(mixed).first(2), x)));
  EXPECT_FALSE(triangulate_point(mixed, observe(mixed, x)));
  // Hiding the camera that faces away restores the point.
  const std::optional<TriangulatedPoint> r = triangulate_point(mixed, observe(mixed, x), std::vector<double>{1, 1, 0});
  ASSERT_TRUE(r);
  EXPECT_LT((r->point - x).norm(), 1e-10);
}

TEST(TriangulatePoint, BadInputThrows) {
  std::mt19937_64 rng(6);
  std::vector<Camera> cams = random_rig(rng, 2);
  const std::vector<Eigen::Vector2d> px = observe(cams, Eigen::Vector3d::Zero());
  EXPECT_THROW(triangulate_point(cams, std::span(px).first(1)), std::invalid_argument);
  EXPECT_THROW(triangulate_point(cams, px, std::vector<double>{1}), std::invalid_argument);
  EXPECT_THAT(
      [&] {
        triangulate_point(cams, px, std::vector<double>{1, -1});
      },
      ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("weights[1] = -1")));
  cams[1].fx = -3;
  EXPECT_THAT([&] { triangulate_point(cams, px); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("camera 1 (\"cam1\"): fx = -3")));
}

TEST(TriangulateJoints, SkeletonWithPartialVisibility) {
  std::mt19937_64 rng(7);
  const std::vector<Camera> cams = random_rig(rng, 4);
  constexpr int J = 24;
  const Eigen::MatrixX3d joints = geom::testing::random_points(rng, J, 0.8);
  std::vector<Eigen::MatrixX2d> kp(4, Eigen::MatrixX2d(J, 2));
  std::vector<Eigen::VectorXd> vis(4, Eigen::VectorXd::Ones(J));
  for (int v = 0; v < 4; ++v)
    for (int j = 0; j < J; ++j) kp[std::size_t(v)].row(j) = pinhole(cams[std::size_t(v)], joints.row(j).transpose());
  // Joint 3 is seen in one view only; joint 5 in two; joint 7 nowhere; joint 9's keypoint in view 0 is missing.
  for (int v = 1; v < 4; ++v) vis[std::size_t(v)][3] = 0;
  vis[0][5] = vis[1][5] = 0;
  for (int v = 0; v < 4; ++v) vis[std::size_t(v)][7] = 0;
  kp[0].row(9).setConstant(NAN);
  const TriangulatedJoints r = triangulate_joints(cams, kp, vis);
  ASSERT_EQ(r.points.rows(), J);
  EXPECT_EQ(r.num_ok(), J - 2);
  EXPECT_EQ(r.ok[3], 0);
  EXPECT_EQ(r.ok[7], 0);
  EXPECT_EQ(r.views[3], 1);
  EXPECT_EQ(r.views[5], 2);
  EXPECT_EQ(r.views[7], 0);
  EXPECT_EQ(r.views[9], 3);
  EXPECT_EQ(r.views[0], 4);
  EXPECT_TRUE(r.points.row(3).isZero());
  for (int j = 0; j < J; ++j) {
    if (!r.ok[std::size_t(j)]) continue;
    EXPECT_LT((r.points.row(j) - joints.row(j)).norm(), 1e-10) << "joint " << j;
  }
  // Without visibility every joint is seen everywhere (view 0's NaN keypoint still drops out).
  const TriangulatedJoints all = triangulate_joints(cams, kp);
  EXPECT_EQ(all.num_ok(), J);
  EXPECT_EQ(all.views[9], 3);
  // A reprojection gate: one joint with a 30 px error in one view fails a 5 px gate.
  kp[1].row(11) += Eigen::RowVector2d(30, 0);
  TriangulationOptions gate;
  gate.max_reprojection_px = 5;
  const TriangulatedJoints gated = triangulate_joints(cams, kp, {}, gate);
  EXPECT_EQ(gated.ok[11], 0);
  EXPECT_EQ(gated.ok[10], 1);
}

TEST(TriangulateJoints, MismatchedSizesThrowNamingTheView) {
  std::mt19937_64 rng(8);
  const std::vector<Camera> cams = random_rig(rng, 2);
  std::vector<Eigen::MatrixX2d> kp = {Eigen::MatrixX2d::Zero(5, 2), Eigen::MatrixX2d::Zero(4, 2)};
  EXPECT_THAT([&] { triangulate_joints(cams, kp); }, ::testing::ThrowsMessage<std::invalid_argument>(
                                                         ::testing::HasSubstr("keypoints of view 1 must be [5, 2]")));
  kp[1] = Eigen::MatrixX2d::Zero(5, 2);
  const std::vector<Eigen::VectorXd> vis = {Eigen::VectorXd::Ones(5), Eigen::VectorXd::Ones(3)};
  EXPECT_THAT(
      [&] { triangulate_joints(cams, kp, vis); },
      ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("visibility of view 1 must be [5]")));
  EXPECT_THROW(triangulate_joints(cams, std::span(kp).first(1)), std::invalid_argument);
}

}  // namespace
}  // namespace mvhr::geom
