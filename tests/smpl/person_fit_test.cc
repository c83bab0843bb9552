// fit_person: a known rotation, translation and scale about the pelvis is recovered from exact detections (also
// through distorted cameras); too little evidence leaves the body as it is; one wild detection moves the robust fit
// far less than a least-squares one; the priors hold the correction where the detections say nothing.
#include "smpl/person_fit.h"

#include <gtest/gtest.h>

#include <random>

#include "geom/rotation.h"

namespace mvhr::smpl {
namespace {

// 24 joints spread like a body (about 0.3 around a pelvis near the origin, 1.7 tall).
Eigen::MatrixX3d body_like_joints() {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n(0, 1);
  Eigen::MatrixX3d j(24, 3);
  j.row(0) = Eigen::RowVector3d(0.1, -0.05, 0.2);
  for (int r = 1; r < 24; ++r)
    j.row(r) = j.row(0) + Eigen::RowVector3d(0.2 * n(rng), -0.8 + 1.7 * double(r % 8) / 7.0, 0.15 * n(rng));
  return j;
}

std::vector<geom::Camera> ring_of_cameras(int n, bool distorted) {
  std::vector<geom::Camera> cams;
  for (int k = 0; k < n; ++k) {
    const double a = 2 * M_PI * k / n;
    const Eigen::Vector3d eye(4 * std::cos(a), -1.0, 4 * std::sin(a));
    cams.push_back(geom::look_at("cam" + std::to_string(k), 256, 256, 280, eye, Eigen::Vector3d::Zero(),
                                 Eigen::Vector3d(0, -1, 0)));
    if (distorted) cams.back().dist = std::array<double, 5>{-0.2, 0.05, 0.001, -0.002, 0.01};
  }
  return cams;
}

std::vector<JointObservation> observe(const Eigen::MatrixX3d& joints, const std::vector<geom::Camera>& cams) {
  std::vector<JointObservation> obs;
  for (std::size_t c = 0; c < cams.size(); ++c)
    for (int j = 0; j < joints.rows(); ++j) {
      const auto uv = cams[c].dist ? cams[c].project_distorted(joints.row(j).transpose())
                                   : cams[c].project(joints.row(j).transpose());
      if (uv) obs.push_back({int(c), j, *uv, 1.0});
    }
  return obs;
}

BodyCorrection truth(const Eigen::Vector3d& centre) {
  BodyCorrection c;
  c.R = geom::axis_angle_to_matrix(Eigen::Vector3d(0.03, -0.08, 0.05));
  c.t = Eigen::Vector3d(0.06, -0.03, 0.05);
  c.log_scale = 0.04;
  c.centre = centre;
  return c;
}

// Priors so wide that exact detections decide alone.
PersonFitOptions wide() {
  PersonFitOptions o;
  o.rotation_prior_deg = 1e4;
  o.translation_prior = 1e4;
  o.scale_prior = 1e4;
  o.max_iterations = 200;
  return o;
}

void expect_recovered(const BodyCorrection& got, const BodyCorrection& want, double tol) {
  ASSERT_TRUE(got.fitted);
  EXPECT_LT((got.R - want.R).cwiseAbs().maxCoeff(), tol);
  EXPECT_LT((got.t - want.t).norm(), tol);
  EXPECT_NEAR(got.log_scale, want.log_scale, tol);
  EXPECT_LT(got.cost_after, 1e-3 * got.cost_before);
}

TEST(PersonFit, RecoversAKnownSimilarityFromExactDetections) {
  const Eigen::MatrixX3d j = body_like_joints();
  const Eigen::Vector3d c = j.row(0).transpose();
  const BodyCorrection want = truth(c);
  const std::vector<geom::Camera> cams = ring_of_cameras(4, false);
  const std::vector<JointObservation> obs = observe(want.apply(j), cams);
  const BodyCorrection got = fit_person(j, c, cams, obs, wide());
  expect_recovered(got, want, 1e-6);
  EXPECT_EQ(got.views, 4);
  EXPECT_EQ(got.joints, 96);
  EXPECT_LT((got.apply(j) - want.apply(j)).cwiseAbs().maxCoeff(), 1e-6);
}

TEST(PersonFit, DistortedCamerasAreFittedThroughTheirDistortion) {
  const Eigen::MatrixX3d j = body_like_joints();
  const Eigen::Vector3d c = j.row(0).transpose();
  const BodyCorrection want = truth(c);
  const std::vector<geom::Camera> cams = ring_of_cameras(3, true);
  const BodyCorrection got = fit_person(j, c, cams, observe(want.apply(j), cams), wide());
  expect_recovered(got, want, 1e-6);
  // The same detections read as undistorted ones are not explained as well.
  std::vector<geom::Camera> plain = cams;
  for (geom::Camera& cam : plain) cam.dist.reset();
  const BodyCorrection off = fit_person(j, c, plain, observe(want.apply(j), cams), wide());
  EXPECT_GT(off.cost_after, 100 * got.cost_after + 1e-6);
}

TEST(PersonFit, TooLittleEvidenceLeavesTheBodyAsItIs) {
  const Eigen::MatrixX3d j = body_like_joints();
  const Eigen::Vector3d c = j.row(0).transpose();
  const std::vector<geom::Camera> cams = ring_of_cameras(4, false);
  std::vector<JointObservation> obs = observe(truth(c).apply(j), cams);
  std::vector<JointObservation> one_view;
  for (const JointObservation& ob : obs)
    if (ob.camera == 2) one_view.push_back(ob);
  PersonFitOptions o = wide();
  const BodyCorrection a = fit_person(j, c, cams, one_view, o);  // min_views 2
  EXPECT_FALSE(a.fitted);
  EXPECT_EQ(a.views, 1);
  EXPECT_LT((a.apply(j) - j).cwiseAbs().maxCoeff(), 1e-15);
  o.min_joints = 97;  // 96 detections
  EXPECT_FALSE(fit_person(j, c, cams, obs, o).fitted);
  o.min_joints = 8;
  for (JointObservation& ob : obs) ob.weight = 0.3;  // below min_confidence 0.5
  EXPECT_FALSE(fit_person(j, c, cams, obs, o).fitted);
  o.min_confidence = 0.2;
  EXPECT_TRUE(fit_person(j, c, cams, obs, o).fitted);
  o.enabled = false;
  EXPECT_FALSE(fit_person(j, c, cams, obs, o).fitted);
  // An observation of a joint or camera that does not exist is an error.
  obs[0].joint = 24;
  EXPECT_THROW(fit_person(j, c, cams, obs, wide()), std::out_of_range);
  obs[0].joint = 0;
  obs[0].camera = 4;
  EXPECT_THROW(fit_person(j, c, cams, obs, wide()), std::out_of_range);
}

TEST(PersonFit, OneWildDetectionMovesTheRobustFitFarLessThanLeastSquares) {
  const Eigen::MatrixX3d j = body_like_joints();
  const Eigen::Vector3d c = j.row(0).transpose();
  const BodyCorrection want = truth(c);
  const std::vector<geom::Camera> cams = ring_of_cameras(4, false);
  std::vector<JointObservation> obs = observe(want.apply(j), cams);
  obs[5].uv += Eigen::Vector2d(120, -80);
  PersonFitOptions robust = wide(), squares = wide();
  squares.huber = 1e6;
  const double e_robust = (fit_person(j, c, cams, obs, robust).apply(j) - want.apply(j)).rowwise().norm().mean();
  const double e_squares = (fit_person(j, c, cams, obs, squares).apply(j) - want.apply(j)).rowwise().norm().mean();
  EXPECT_GT(e_squares, 1e-3);
  EXPECT_LT(e_robust, 0.2 * e_squares);
}

TEST(PersonFit, ThePriorsHoldWhatTheDetectionsDoNotSay) {
  // Two views along one axis: a tight scale prior keeps the scale (which depth and size trade against) at the
  // regressed one, while a loose one lets it go.
  const Eigen::MatrixX3d j = body_like_joints();
  const Eigen::Vector3d c = j.row(0).transpose();
  const BodyCorrection want = truth(c);
  std::vector<geom::Camera> cams = ring_of_cameras(4, false);
  cams = {cams[0], cams[2]};
  const std::vector<JointObservation> obs = observe(want.apply(j), cams);
  PersonFitOptions tight = wide();
  tight.scale_prior = 1e-4;
  EXPECT_NEAR(fit_person(j, c, cams, obs, tight).log_scale, 0, 1e-3);
  PersonFitOptions fixed = wide();
  fixed.scale_prior = 0;  // kept exactly
  EXPECT_EQ(fit_person(j, c, cams, obs, fixed).log_scale, 0);
  EXPECT_NEAR(fit_person(j, c, cams, obs, wide()).log_scale, want.log_scale, 1e-5);
}

}  // namespace
}  // namespace mvhr::smpl
