// fit_person: a known rotation, translation and scale about the pelvis is recovered from exact detections (also
// through distorted cameras); too little evidence leaves the body as it is; one wild detection moves the robust fit
// far less than a least-squares one; the priors hold the correction where the detections say nothing. The pose
// correction: articulate() poses the joints as the SMPL chain does (checked against the body model), a known pose
// and similarity are recovered from exact detections, and joints nothing observed below keep their rotation.
// fit_cameras: perturbed cameras are recovered from exact detections of fixed bodies; with noisy detections and
// bodies free, the relative rotation error of the views shrinks by a third; the first view, and views with too few
// joints, stay as given; out-of-range observations are an error.
#include "smpl/person_fit.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "geom/rotation.h"
#include "smpl/lbs.h"
#include "smpl/test_body.h"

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

// ---- the pose correction -------------------------------------------------------------------------------------

struct PosedTestBody {
  BodyModel<double> model{make_test_body()};
  SmplParams params;
  Eigen::MatrixX3d joints;
  Articulation articulation;
};

Eigen::MatrixX3d joints_of(const PosedBody& b) {
  Eigen::MatrixX3d j(kNumJoints, 3);
  for (int r = 0; r < kNumJoints; ++r)
    for (int a = 0; a < 3; ++a) j(r, a) = b.joints[r * 3 + a];
  return j;
}

Eigen::Vector3d pose_entry(const std::vector<double>& pose, int k) {
  return Eigen::Vector3d(pose[std::size_t(3 * k)], pose[std::size_t(3 * k + 1)], pose[std::size_t(3 * k + 2)]);
}

// The test body in a random pose, 4.5 m in front of a ring of cameras: its joints and their articulation.
PosedTestBody posed_test_body(std::uint64_t seed) {
  PosedTestBody b;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0, 1);
  b.params.pose.resize(72);
  for (double& x : b.params.pose) x = 0.25 * n(rng);
  b.params.betas = {0.5 * n(rng), 0.5 * n(rng), 0.5 * n(rng)};
  b.params.transl = {0.1, -0.2, 0.05};
  b.params.scale = 1.05;
  b.joints = joints_of(pose_body(b.model, b.params));
  b.articulation.parents = b.model.parents;
  for (int k = 0; k < kNumJoints; ++k) {
    const Eigen::Matrix3d R = geom::axis_angle_to_matrix(pose_entry(b.params.pose, k));
    b.articulation.global[std::size_t(k)] =
        k == 0 ? R : Eigen::Matrix3d(b.articulation.global[std::size_t(b.model.parents[std::size_t(k)])] * R);
  }
  return b;
}

std::vector<Eigen::Vector3d> random_pose_correction(std::uint64_t seed, double sigma) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0, sigma);
  std::vector<Eigen::Vector3d> d(kNumJoints, Eigen::Vector3d::Zero());
  for (int k = 1; k < kNumJoints; ++k) d[std::size_t(k)] = Eigen::Vector3d(n(rng), n(rng), n(rng));
  return d;
}

TEST(PersonFit, ArticulateIsTheBodyModelsChain) {
  const PosedTestBody b = posed_test_body(3);
  const std::vector<Eigen::Vector3d> d = random_pose_correction(4, 0.3);
  // The body model posed with every local rotation R_k turned to R_k·Exp(d_k) (the root as it was).
  SmplParams turned = b.params;
  for (int k = 1; k < kNumJoints; ++k) {
    const Eigen::Vector3d w = geom::matrix_to_axis_angle(geom::axis_angle_to_matrix(pose_entry(b.params.pose, k)) *
                                                         geom::axis_angle_to_matrix(d[std::size_t(k)]));
    for (int a = 0; a < 3; ++a) turned.pose[std::size_t(3 * k + a)] = w[a];
  }
  const Eigen::MatrixX3d want = joints_of(pose_body(b.model, turned));
  const Eigen::MatrixX3d got = articulate(b.joints, b.articulation, d);
  EXPECT_LT((got - want).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_GT((b.joints - want).cwiseAbs().maxCoeff(), 0.05);  // the correction moved them
  // Bones keep their lengths; no correction, or an empty one, leaves the joints.
  for (int k = 1; k < kNumJoints; ++k) {
    const int p = b.model.parents[std::size_t(k)];
    EXPECT_NEAR((got.row(k) - got.row(p)).norm(), (b.joints.row(k) - b.joints.row(p)).norm(), 1e-12);
  }
  const std::vector<Eigen::Vector3d> none(kNumJoints, Eigen::Vector3d::Zero());
  EXPECT_LT((articulate(b.joints, b.articulation, none) - b.joints).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(articulate(b.joints, b.articulation, {}), b.joints);
  // A tree whose parent does not precede its child, or a correction of the wrong size, is an error.
  Articulation bad = b.articulation;
  bad.parents[5] = 7;
  EXPECT_THROW(articulate(b.joints, bad, d), std::invalid_argument);
  EXPECT_THROW(articulate(b.joints, b.articulation, std::span(d).first(3)), std::invalid_argument);
}

TEST(PersonFit, RecoversAKnownPoseAndSimilarityFromExactDetections) {
  const PosedTestBody b = posed_test_body(7);
  const Eigen::Vector3d c = b.joints.row(0).transpose();
  BodyCorrection want = truth(c);
  want.pose = random_pose_correction(8, 0.15);  // about 8.6 deg per axis
  const Eigen::MatrixX3d target = want.apply(articulate(b.joints, b.articulation, want.pose));
  const std::vector<geom::Camera> cams = ring_of_cameras(4, true);
  const std::vector<JointObservation> obs = observe(target, cams);
  PersonFitOptions o = wide();
  o.pose_prior_deg = 1e3;
  o.huber = 1e6;
  const BodyCorrection got = fit_person(b.joints, c, cams, obs, o, &b.articulation);
  ASSERT_TRUE(got.fitted);
  ASSERT_EQ(got.pose.size(), std::size_t(kNumJoints));
  // The joints land on the targets (a turn of a bone about itself is not seen by its joints, so compare joints).
  const double fitted =
      (got.apply(articulate(b.joints, b.articulation, got.pose)) - target).rowwise().norm().maxCoeff();
  EXPECT_LT(fitted, 1e-4);
  // The rigid fit alone cannot: the pose differs.
  PersonFitOptions rigid = o;
  rigid.pose_prior_deg = 0;
  const BodyCorrection stiff = fit_person(b.joints, c, cams, obs, rigid, &b.articulation);
  EXPECT_TRUE(stiff.pose.empty());
  EXPECT_GT((stiff.apply(b.joints) - target).rowwise().norm().maxCoeff(), 0.05);
  // ... and is the fit without an articulation, exactly.
  const BodyCorrection plain = fit_person(b.joints, c, cams, obs, rigid);
  EXPECT_EQ(stiff.R, plain.R);
  EXPECT_EQ(stiff.t, plain.t);
  EXPECT_EQ(stiff.log_scale, plain.log_scale);
}

TEST(PersonFit, ThePosePriorHoldsWhatNoDetectionSees) {
  // No detection of the left arm below the shoulder (SMPL 18 elbow, 20 wrist, 22 hand): the shoulder's and the
  // elbow's rotations move nothing observed and stay the network's; the rest follows the detections.
  const PosedTestBody b = posed_test_body(9);
  const Eigen::Vector3d c = b.joints.row(0).transpose();
  BodyCorrection want;
  want.centre = c;
  want.pose = random_pose_correction(10, 0.1);
  const Eigen::MatrixX3d target = want.apply(articulate(b.joints, b.articulation, want.pose));
  const std::vector<geom::Camera> cams = ring_of_cameras(4, false);
  std::vector<JointObservation> obs;
  for (const JointObservation& ob : observe(target, cams))
    if (ob.joint != 18 && ob.joint != 20 && ob.joint != 22) obs.push_back(ob);
  PersonFitOptions o = wide();
  o.pose_prior_deg = 20;
  const BodyCorrection got = fit_person(b.joints, c, cams, obs, o, &b.articulation);
  ASSERT_TRUE(got.fitted);
  for (int k : {16, 18, 20, 22}) EXPECT_EQ(got.pose[std::size_t(k)], Eigen::Vector3d::Zero()) << "joint " << k;
  EXPECT_GT(got.pose[1].norm(), 1e-3);  // the left hip's rotation moved its knee onto the detections
  const Eigen::MatrixX3d fitted = got.apply(articulate(b.joints, b.articulation, got.pose));
  EXPECT_LT((fitted.row(4) - target.row(4)).norm(), 0.01);  // the left knee
  // A tight prior keeps the pose where exact detections would move it.
  o.pose_prior_deg = 1e-3;
  for (const Eigen::Vector3d& d : fit_person(b.joints, c, cams, obs, o, &b.articulation).pose)
    EXPECT_LT(d.norm(), 1e-3);
}

// Bodies spread over the ring's centre: `n` copies of body_like_joints() side by side.
std::vector<Eigen::MatrixX3d> group_of_bodies(int n) {
  std::vector<Eigen::MatrixX3d> bodies;
  for (int b = 0; b < n; ++b) {
    Eigen::MatrixX3d j = body_like_joints();
    j.rowwise() += Eigen::RowVector3d(0.7 * (b - 0.5 * (n - 1)), 0.0, 0.4 * (b % 2) - 0.2);
    bodies.push_back(j);
  }
  return bodies;
}

// The camera moved by a correction (ω, τ) of its camera coordinates, as fit_cameras corrects them.
geom::Camera perturbed(geom::Camera c, const Eigen::Vector3d& w, const Eigen::Vector3d& tau) {
  const Eigen::Matrix3d E = geom::axis_angle_to_matrix(w);
  c.R = E * c.R;
  c.t = E * c.t + tau;
  return c;
}

// The angle (deg) between the relative rotations R_v R_0ᵀ of two camera sets, averaged over v ≥ 1.
double relative_rotation_error_deg(const std::vector<geom::Camera>& a, const std::vector<geom::Camera>& b) {
  double sum = 0;
  for (std::size_t v = 1; v < a.size(); ++v) {
    const Eigen::Matrix3d D = (a[v].R * a[0].R.transpose()) * (b[v].R * b[0].R.transpose()).transpose();
    sum += std::acos(std::clamp((D.trace() - 1) / 2, -1.0, 1.0)) * 180 / M_PI;
  }
  return sum / double(a.size() - 1);
}

std::vector<BodyObservations> bodies_seen(const std::vector<Eigen::MatrixX3d>& bodies,
                                          const std::vector<geom::Camera>& cams, double noise_px, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0, 1);
  std::vector<BodyObservations> out;
  for (const Eigen::MatrixX3d& j : bodies) {
    BodyObservations b{j, j.row(0).transpose(), observe(j, cams)};
    for (JointObservation& ob : b.observations) ob.uv += noise_px * Eigen::Vector2d(n(rng), n(rng));
    out.push_back(std::move(b));
  }
  return out;
}

TEST(CameraFit, RecoversPerturbedCamerasFromExactDetectionsOfFixedBodies) {
  const std::vector<geom::Camera> truth_cams = ring_of_cameras(4, false);
  const std::vector<Eigen::MatrixX3d> bodies = group_of_bodies(3);
  std::vector<geom::Camera> cams = truth_cams;
  for (std::size_t v = 1; v < cams.size(); ++v)
    cams[v] = perturbed(cams[v], Eigen::Vector3d(0.004, -0.006, 0.003 * double(v)),
                        Eigen::Vector3d(0.02, -0.01 * double(v), 0.03));
  PersonFitOptions o = wide();
  o.rotation_prior_deg = 1e-6, o.translation_prior = 1e-6, o.scale_prior = 1e-6;  // the bodies held where they are
  o.camera_rotation_prior_deg = 1e4, o.camera_translation_prior = 1e4;
  const CameraFit f = fit_cameras(cams, bodies_seen(bodies, truth_cams, 0, 1), o);
  ASSERT_TRUE(f.fitted);
  ASSERT_EQ(f.cameras.size(), 4u);
  EXPECT_FALSE(f.moved[0]);
  EXPECT_LT((f.cameras[0].R - cams[0].R).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_LT((f.cameras[0].t - cams[0].t).cwiseAbs().maxCoeff(), 1e-15);
  for (std::size_t v = 1; v < 4; ++v) {
    EXPECT_TRUE(f.moved[v]);
    EXPECT_LT((f.cameras[v].R - truth_cams[v].R).cwiseAbs().maxCoeff(), 1e-6) << "view " << v;
    EXPECT_LT((f.cameras[v].t - truth_cams[v].t).cwiseAbs().maxCoeff(), 1e-6) << "view " << v;
  }
  EXPECT_LT(f.cost_after, 1e-6 * f.cost_before);
  for (const BodyCorrection& b : f.bodies) {
    EXPECT_TRUE(b.fitted);
    EXPECT_LT(b.t.norm(), 1e-6);
  }
}

TEST(CameraFit, NoisyDetectionsAndFreeBodiesShrinkTheRelativeRotationError) {
  // As at test time: cameras off by about half a degree (and 0.1 % of their distance), bodies a few cm off,
  // detections with 3 px of noise; priors at the cameras' error take it from 0.72 to 0.47 deg.
  const std::vector<geom::Camera> truth_cams = ring_of_cameras(4, false);
  const std::vector<Eigen::MatrixX3d> truth_bodies = group_of_bodies(3);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n(0, 1);
  const auto draw = [&](double s) { return Eigen::Vector3d(s * n(rng), s * n(rng), s * n(rng)); };
  double before = 0, after = 0;
  for (int trial = 0; trial < 5; ++trial) {
    std::vector<geom::Camera> cams = truth_cams;
    for (std::size_t v = 1; v < cams.size(); ++v) cams[v] = perturbed(cams[v], draw(0.5 * M_PI / 180), draw(0.005));
    std::vector<BodyObservations> seen = bodies_seen(truth_bodies, truth_cams, 3.0, 100 + std::uint64_t(trial));
    for (BodyObservations& b : seen) b.joints.rowwise() += draw(0.03).transpose();  // where the bodies are believed
    PersonFitOptions o;
    o.camera_rotation_prior_deg = 0.5, o.camera_translation_prior = 0.01;
    const CameraFit f = fit_cameras(cams, seen, o);
    ASSERT_TRUE(f.fitted);
    before += relative_rotation_error_deg(cams, truth_cams);
    after += relative_rotation_error_deg(f.cameras, truth_cams);
  }
  EXPECT_LT(after, 0.75 * before) << "mean relative rotation error " << before / 5 << " -> " << after / 5 << " deg";
}

TEST(CameraFit, TheFirstViewAndViewsWithTooFewJointsStayAsGiven) {
  const std::vector<geom::Camera> truth_cams = ring_of_cameras(3, false);
  std::vector<geom::Camera> cams = truth_cams;
  cams[1] = perturbed(cams[1], Eigen::Vector3d(0.01, 0, 0), Eigen::Vector3d::Zero());
  cams[2] = perturbed(cams[2], Eigen::Vector3d(0, 0.01, 0), Eigen::Vector3d::Zero());
  std::vector<BodyObservations> seen = bodies_seen(group_of_bodies(1), truth_cams, 0, 1);
  std::erase_if(seen[0].observations, [](const JointObservation& ob) { return ob.camera == 2 && ob.joint >= 5; });
  PersonFitOptions o;
  o.camera_min_joints = 10;
  const CameraFit f = fit_cameras(cams, seen, o);
  ASSERT_TRUE(f.fitted);
  EXPECT_FALSE(f.moved[0]);
  EXPECT_TRUE(f.moved[1]);
  EXPECT_FALSE(f.moved[2]);  // 5 joints
  EXPECT_EQ((f.cameras[2].R - cams[2].R).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_LT(relative_rotation_error_deg(f.cameras, truth_cams), relative_rotation_error_deg(cams, truth_cams));
  // Disabled, or a single view: the cameras as given.
  o.enabled = false;
  EXPECT_FALSE(fit_cameras(cams, seen, o).fitted);
  o.enabled = true;
  EXPECT_FALSE(fit_cameras(std::span(cams).first(1), {}, o).fitted);
}

TEST(CameraFit, OutOfRangeObservationsAreAnError) {
  const std::vector<geom::Camera> cams = ring_of_cameras(2, false);
  std::vector<BodyObservations> seen = bodies_seen(group_of_bodies(1), cams, 0, 1);
  seen[0].observations.push_back({2, 0, Eigen::Vector2d(10, 10), 1.0});
  EXPECT_THROW(fit_cameras(cams, seen, PersonFitOptions{}), std::out_of_range);
  seen[0].observations.back() = {0, 24, Eigen::Vector2d(10, 10), 1.0};
  EXPECT_THROW(fit_cameras(cams, seen, PersonFitOptions{}), std::out_of_range);
}

}  // namespace
}  // namespace mvhr::smpl
