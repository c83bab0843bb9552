// eval metrics against hand-computed values, brute force and invariances.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <functional>
#include <numeric>
#include <random>

#include "eval/alignment.h"
#include "eval/metrics.h"
#include "geom/rotation.h"

namespace mvhr::eval {
namespace {

using geom::Camera;

Eigen::Matrix3d rot_y(double deg) { return Eigen::AngleAxisd(deg * M_PI / 180, Eigen::Vector3d::UnitY()).matrix(); }

Camera cam(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  Camera c;
  c.name = "c";
  c.width = c.height = 64;
  c.fx = c.fy = 60;
  c.cx = c.cy = 32;
  c.R = R;
  c.t = t;
  return c;
}

Eigen::Matrix3d random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> n;
  return Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
}

std::vector<Camera> random_rig(int n, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-3, 3);
  std::vector<Camera> v;
  for (int i = 0; i < n; ++i) v.push_back(cam(random_rotation(rng), Eigen::Vector3d(u(rng), u(rng), u(rng))));
  return v;
}

// The rig seen in another similarity frame: x_other = S⁻¹ x_gt, so aligning other → gt must recover S.
std::vector<Camera> transform_rig(const std::vector<Camera>& gt, const geom::Sim3& S) {
  std::vector<Camera> out;
  for (const Camera& c : gt) {
    // World-to-camera in the other frame: x_c = R (S x_o) + t scaled by 1/s (cameras are scale-free up to t):
    // R_o = R S.R, t_o = (R S.t + t) / S.s.
    out.push_back(cam(c.R * S.R, (c.R * S.t + c.t) / S.s));
  }
  return out;
}

TEST(Alignment, RecoversAKnownSimilarityAndPerfectCamerasScorePerfectly) {
  std::mt19937_64 rng(5);
  for (int n : {2, 3, 6}) {
    const auto gt = random_rig(n, rng);
    geom::Sim3 S;
    S.s = 2.5;
    S.R = random_rotation(rng);
    S.t = Eigen::Vector3d(0.3, -1, 2);
    const auto pred = transform_rig(gt, S);
    const CameraAlignment a = align_cameras(pred, gt);
    EXPECT_NEAR(a.sim.s, S.s, 1e-6) << n;
    EXPECT_LT((a.sim.R - S.R).norm(), 1e-6) << n;
    EXPECT_LT((a.sim.t - S.t).norm(), 1e-6) << n;
    EXPECT_LT(a.final_cost, 1e-10);
    EXPECT_EQ(a.init, n >= 3 ? "umeyama" : "rotation");
    const CameraMetrics m = camera_metrics(pred, gt, a);
    EXPECT_NEAR(m.AE, 0, 1e-5);
    EXPECT_NEAR(m.sTE, 0, 1e-6);
    EXPECT_EQ(m.RRA10, 1);
    EXPECT_EQ(m.sCCA10, 1);
    EXPECT_EQ(m.AUC10, 1);
  }
}

TEST(Alignment, AgreesWithUmeyamaOnNoiseFreeCentres) {
  std::mt19937_64 rng(9);
  const auto gt = random_rig(5, rng);
  geom::Sim3 S;
  S.s = 0.7;
  S.R = random_rotation(rng);
  const auto pred = transform_rig(gt, S);
  Eigen::MatrixX3d cp(5, 3), cg(5, 3);
  for (int i = 0; i < 5; ++i) {
    cp.row(i) = pred[std::size_t(i)].center().transpose();
    cg.row(i) = gt[std::size_t(i)].center().transpose();
  }
  const geom::UmeyamaResult u = geom::umeyama(cp, cg, true);
  ASSERT_TRUE(u.ok);
  const CameraAlignment a = align_cameras(pred, gt);
  EXPECT_NEAR(a.sim.s, u.transform.s, 1e-8);
  EXPECT_LT((a.sim.R - u.transform.R).norm(), 1e-8);
}

TEST(CameraMetrics, HandComputedTwoCameraCase) {
  // gt: both cameras unrotated, the second 1 m to the right. pred: the second camera yawed by 5.5° (not on a bin
  // edge).
  std::vector<Camera> gt = {cam(Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero()),
                            cam(Eigen::Matrix3d::Identity(), Eigen::Vector3d(-1, 0, 0))};
  std::vector<Camera> pred = {gt[0], cam(rot_y(5.5), Eigen::Vector3d(-1, 0, 0))};
  const CameraMetrics m = camera_metrics(pred, gt, align_cameras(pred, gt));
  EXPECT_EQ(m.pairs, 1);
  EXPECT_NEAR(m.AE, 5.5, 1e-9);  // relative rotation off by the yaw
  EXPECT_EQ(m.RRA10, 1.0);
  // Relative translation t_01 = t_0 − R_0 R_1ᵀ t_1 turns by 5.5° too: bin 5 → cumulative [0×5, 1×5] → 0.5.
  EXPECT_NEAR(m.AUC10, 0.5, 1e-12);
}

// AUC@10 takes the larger of the rotation and the translation-direction errors: a 2.5° rotation error with a 6.5°
// translation-direction error falls in bin 6, so AUC = 4/10 (the rotation alone would give 8/10, the translation
// alone the same 4/10 only because it is the larger).
TEST(CameraMetrics, AucTakesTheLargerOfRotationAndTranslationErrors) {
  std::vector<Camera> gt = {cam(Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero()),
                            cam(Eigen::Matrix3d::Identity(), Eigen::Vector3d(-1, 0, 0))};
  // t_01 = t_0 − R_0 R_1ᵀ t_1 = −R_1ᵀ t_1: choose t_1 so that it points 6.5° off the truth's (1, 0, 0).
  const Eigen::Matrix3d R1 = rot_y(2.5);
  const Eigen::Vector3d d = rot_y(6.5) * Eigen::Vector3d(1, 0, 0);
  std::vector<Camera> pred = {gt[0], cam(R1, -R1 * d)};
  const CameraMetrics m = camera_metrics(pred, gt, align_cameras(pred, gt));
  EXPECT_NEAR(m.AE, 2.5, 1e-9);
  EXPECT_NEAR(m.AUC10, 0.4, 1e-12);
  // Swapped: 6.5° of rotation, the translation direction exact up to that rotation's effect — the rotation decides.
  const Eigen::Matrix3d R2 = rot_y(6.5);
  const Eigen::Vector3d d2 = rot_y(2.5) * Eigen::Vector3d(1, 0, 0);
  pred = {gt[0], cam(R2, -R2 * d2)};
  const CameraMetrics m2 = camera_metrics(pred, gt, align_cameras(pred, gt));
  EXPECT_NEAR(m2.AE, 6.5, 1e-9);
  EXPECT_NEAR(m2.AUC10, 0.4, 1e-12);
}

// PA- and GA-MPJPE by hand: a square of four joints whose prediction lifts one diagonal by d and lowers the other.
// By symmetry the best rotation is the identity and the best scale s = 2 / (2 + d²); each joint is then
// √(2 (1 − s)² + s² d²) away: √6 / 3 for d = 1 (without the scale it would be d).
TEST(PersonMetrics, PaAndGaByHand) {
  Joints gt(4, 3), pred(4, 3);
  gt << 1, 1, 0, -1, -1, 0, 1, -1, 0, -1, 1, 0;
  pred = gt;
  pred(0, 2) = pred(1, 2) = 1;
  pred(2, 2) = pred(3, 2) = -1;
  const std::vector<Joints> g = {gt}, p = {pred};
  const PersonMetrics m = person_metrics(p, g, geom::Sim3(), 10.0);
  EXPECT_NEAR(*m.PA_MPJPE, std::sqrt(6.0) / 3, 1e-9);
  EXPECT_NEAR(*m.GA_MPJPE, std::sqrt(6.0) / 3, 1e-9);  // one person: the global fit is the person's
  EXPECT_NEAR(*m.CA_MPJPE, 1.0, 1e-12);                // the identity alignment: every joint 1 off
}

// Joints the dataset did not measure (stored at the origin) are left out of matching and of every MPJPE: the
// scores equal those of the valid joints alone, computed on the reduced persons.
// Each person's own errors: one person scored alone gives the same figures, the pooled CA and PA are the
// joint-weighted means of them, and a missed person has NaN.
TEST(PersonMetrics, PerPersonErrorsAreThoseOfThePersonScoredAlone) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n(0, 0.3);
  const int J = 24;
  std::vector<Joints> gt, pred;
  for (int p = 0; p < 3; ++p) {
    Joints g(J, 3);
    for (int j = 0; j < J; ++j) g.row(j) = Eigen::RowVector3d(2.5 * p + n(rng), n(rng), 4 + n(rng));
    gt.push_back(g);
    if (p < 2) {  // the third person is missed
      Joints q = g;
      for (int j = 0; j < J; ++j) q.row(j) += 0.05 * (p + 1) * Eigen::RowVector3d(n(rng), n(rng), n(rng));
      pred.push_back(q);
    }
  }
  std::swap(pred[0], pred[1]);
  const PersonMetrics m = person_metrics(pred, gt, geom::Sim3(), 1.0);
  ASSERT_EQ(m.CA_per_gt.size(), 3u);
  ASSERT_EQ(m.PA_per_gt.size(), 3u);
  for (int p = 0; p < 2; ++p) {
    const PersonMetrics alone =
        person_metrics(std::span(&pred[std::size_t(1 - p)], 1), std::span(&gt[std::size_t(p)], 1), geom::Sim3(), 1.0);
    EXPECT_NEAR(m.CA_per_gt[std::size_t(p)], *alone.CA_MPJPE, 1e-12);
    EXPECT_NEAR(m.PA_per_gt[std::size_t(p)], *alone.PA_MPJPE, 1e-12);
  }
  EXPECT_GT(m.CA_per_gt[1], m.CA_per_gt[0]);  // person 1's prediction is twice as noisy
  EXPECT_TRUE(std::isnan(m.CA_per_gt[2]));
  EXPECT_TRUE(std::isnan(m.PA_per_gt[2]));
  EXPECT_NEAR(*m.CA_MPJPE, (m.CA_per_gt[0] + m.CA_per_gt[1]) / 2, 1e-12);
  EXPECT_NEAR(*m.PA_MPJPE, (m.PA_per_gt[0] + m.PA_per_gt[1]) / 2, 1e-12);
}

TEST(PersonMetrics, InvalidJointsAreNotScored) {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n(0, 0.3);
  const int J = 17;
  std::vector<Joints> gt, pred;
  std::vector<JointMask> valid;
  for (int p = 0; p < 2; ++p) {
    Joints g(J, 3);
    for (int j = 0; j < J; ++j) g.row(j) = Eigen::RowVector3d(3.0 * p + n(rng), n(rng), 4 + n(rng));
    Joints q = g;
    for (int j = 0; j < J; ++j) q.row(j) += 0.1 * Eigen::RowVector3d(n(rng), n(rng), n(rng));
    JointMask m(J, true);
    for (int j = p; j < J; j += 4) {
      m[std::size_t(j)] = false;
      g.row(j).setZero();  // what a raw, untriangulated joint looks like
    }
    gt.push_back(g);
    pred.push_back(q);
    valid.push_back(m);
  }
  std::swap(pred[0], pred[1]);  // matching must undo the order
  geom::Sim3 T;
  T.s = 1.2;
  T.t = Eigen::Vector3d(0.1, -0.2, 0.3);
  const auto inv = T.inverse();
  for (auto& q : pred) q = inv.apply_rows(q);
  const PersonMetrics m = person_metrics(pred, gt, T, 1.0, valid);
  // The obvious reference: drop the invalid rows first, then score without masks.
  std::vector<Joints> g_red, p_red;
  for (int p = 0; p < 2; ++p) {
    std::vector<int> rows;
    for (int j = 0; j < J; ++j)
      if (valid[std::size_t(p)][std::size_t(j)]) rows.push_back(j);
    Joints a(Eigen::Index(rows.size()), 3), b(Eigen::Index(rows.size()), 3);
    for (std::size_t k = 0; k < rows.size(); ++k) {
      a.row(Eigen::Index(k)) = gt[std::size_t(p)].row(rows[k]);
      b.row(Eigen::Index(k)) = pred[std::size_t(1 - p)].row(rows[k]);
    }
    g_red.push_back(a);
    p_red.push_back(b);
  }
  // Both reduced persons need the same joint count for the unmasked call: score them one at a time and pool.
  double ca = 0, pa = 0;
  int joints = 0;
  for (int p = 0; p < 2; ++p) {
    const PersonMetrics r =
        person_metrics(std::span(&p_red[std::size_t(p)], 1), std::span(&g_red[std::size_t(p)], 1), T, 1.0);
    ASSERT_EQ(r.matched, 1);
    ca += *r.CA_MPJPE * double(g_red[std::size_t(p)].rows());
    pa += *r.PA_MPJPE * double(g_red[std::size_t(p)].rows());
    joints += int(g_red[std::size_t(p)].rows());
  }
  ASSERT_EQ(m.matched, 2);
  EXPECT_EQ(m.gt_to_pred, (std::vector<int>{1, 0}));
  EXPECT_NEAR(*m.CA_MPJPE, ca / joints, 1e-12);
  EXPECT_NEAR(*m.PA_MPJPE, pa / joints, 1e-12);
  EXPECT_LT(*m.CA_MPJPE, 0.2);
  // Unmasked, the origin-stored joints dominate (metres off) or break the matching.
  const PersonMetrics raw = person_metrics(pred, gt, T, 10.0);
  EXPECT_GT(*raw.CA_MPJPE, 0.5);
  // A person with no valid joint is never matched: missed, its prediction extra.
  valid[1].assign(J, false);
  const PersonMetrics none = person_metrics(pred, gt, T, 1.0, valid);
  EXPECT_EQ(none.matched, 1);
  EXPECT_EQ(none.missed, 1);
  EXPECT_EQ(none.extra, 1);
  valid.pop_back();
  EXPECT_THROW(person_metrics(pred, gt, T, 1.0, valid), std::invalid_argument);
  // The mean-pose baseline's PA-MPJPE, masked, equals the reduced computation too.
  const std::vector<JointMask> v0 = {JointMask(J, true)};
  JointMask half(J, true);
  for (int j = 0; j < J; j += 2) half[std::size_t(j)] = false;
  const std::vector<JointMask> vh = {half};
  const std::vector<Joints> target = {gt[1]};
  EXPECT_NEAR(pa_mpjpe_of_pose(pred[0], target, v0), pa_mpjpe_of_pose(pred[0], target), 1e-12);
  Joints x(J / 2, 3), g(J / 2, 3);
  for (int j = 1, k = 0; j < J; j += 2, ++k) x.row(k) = pred[0].row(j), g.row(k) = gt[1].row(j);
  const std::vector<Joints> gr = {g};
  EXPECT_NEAR(pa_mpjpe_of_pose(pred[0], target, vh), pa_mpjpe_of_pose(x, gr), 1e-12);
}

TEST(CameraMetrics, InvariantToASimilarityOfThePrediction) {
  std::mt19937_64 rng(11);
  const auto gt = random_rig(4, rng);
  auto noisy = gt;
  std::normal_distribution<double> n(0, 0.05);
  for (auto& c : noisy) {
    c.R = c.R * Eigen::AngleAxisd(0.05, Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized()).matrix();
    c.t += Eigen::Vector3d(n(rng), n(rng), n(rng));
  }
  geom::Sim3 S;
  S.s = 3;
  S.R = random_rotation(rng);
  S.t = Eigen::Vector3d(1, 2, 3);
  const auto moved = transform_rig(noisy, S);
  const CameraMetrics a = camera_metrics(noisy, gt, align_cameras(noisy, gt));
  const CameraMetrics b = camera_metrics(moved, gt, align_cameras(moved, gt));
  EXPECT_NEAR(a.AE, b.AE, 1e-7);
  EXPECT_NEAR(a.sTE, b.sTE, 1e-6);
  EXPECT_NEAR(a.AUC10, b.AUC10, 1e-12);
  EXPECT_GT(a.AE, 0.5);
}

// AUC@10 against the published definition written out: (1/T) Σ_{k=1..T} share of errors < k, except that the last
// bin is closed (np.histogram), so the k = T term counts errors ≤ T.
TEST(CameraMetrics, PoseAucMatchesTheHistogramDefinition) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0, 14);
  for (int trial = 0; trial < 50; ++trial) {
    std::vector<double> e;
    const int n = 1 + int(rng() % 12);
    for (int i = 0; i < n; ++i) e.push_back(rng() % 3 == 0 ? double(rng() % 12) : u(rng));  // integers hit edges
    double ref = 0;
    for (int k = 1; k <= 10; ++k) {
      int below = 0;
      for (double x : e) below += k < 10 ? x < k : x <= k;
      ref += double(below) / n;
    }
    EXPECT_NEAR(pose_auc(e, 10), ref / 10, 1e-12) << "trial " << trial;
  }
  const std::vector<double> ten(4, 10.0), nine_half(4, 9.5), beyond(4, 10.000001);
  EXPECT_NEAR(pose_auc(ten, 10), 0.1, 1e-12);  // inside the last bin, as 9.5
  EXPECT_NEAR(pose_auc(nine_half, 10), 0.1, 1e-12);
  EXPECT_EQ(pose_auc(beyond, 10), 0.0);
  EXPECT_EQ(pose_auc({}, 10), 0.0);
  const std::vector<double> nan = {std::nan(""), 0.5};
  EXPECT_NEAR(pose_auc(nan, 10), 0.5, 1e-12);  // a NaN error is a failure, not a crash
  EXPECT_THROW(pose_auc(ten, 0), std::invalid_argument);
}

// The published protocol aligns the centres alone: exact centres with noisy rotations score s-TE 0 and s-CCA@10 1,
// where the joint fit lets the rotations pull the centres off.
TEST(Alignment, CentresProtocolIgnoresRotations) {
  std::mt19937_64 rng(17);
  const auto gt = random_rig(5, rng);
  geom::Sim3 S;
  S.s = 0.7;
  S.R = random_rotation(rng);
  S.t = Eigen::Vector3d(1, -2, 0.5);
  auto pred = transform_rig(gt, S);
  // Turn every camera about its own centre: the centres stay, the rotations do not.
  std::normal_distribution<double> n(0, 0.05);
  for (auto& c : pred) {
    const Eigen::Vector3d centre = c.center();
    const Eigen::Matrix3d d = Eigen::AngleAxisd(Eigen::Vector3d(n(rng), n(rng), n(rng)).norm(),
                                                Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized())
                                  .matrix();
    c.R = d * c.R;
    c.t = -c.R * centre;
  }
  const CameraAlignment centres = align_cameras(pred, gt, CameraProtocol::kCentres);
  EXPECT_EQ(centres.init, "umeyama");
  EXPECT_NEAR(centres.sim.s, S.s, 1e-9);
  EXPECT_LT((centres.sim.R - S.R).norm(), 1e-9);
  const CameraMetrics mc = camera_metrics(pred, gt, centres);
  EXPECT_NEAR(mc.sTE, 0, 1e-9);
  EXPECT_EQ(mc.sCCA10, 1.0);
  const CameraMetrics mj = camera_metrics(pred, gt, align_cameras(pred, gt, CameraProtocol::kJoint));
  EXPECT_GT(mj.sTE, 1e-4);
  EXPECT_NEAR(mc.AE, mj.AE, 1e-12);  // the pair metrics do not depend on the alignment
  // Fewer than three cameras do not determine a similarity from the centres: the joint fit.
  const std::vector<Camera> two_gt(gt.begin(), gt.begin() + 2), two_pred(pred.begin(), pred.begin() + 2);
  const CameraAlignment two = align_camera_centres(two_pred, two_gt);
  EXPECT_EQ(two.init, "rotation");
  EXPECT_THROW(align_camera_centres({}, {}), std::invalid_argument);
}

TEST(PersonMetrics, MatchingAndMpjpeVariants) {
  std::mt19937_64 rng(2);
  std::normal_distribution<double> n(0, 0.3);
  std::vector<Joints> gt(2, Joints(24, 3));
  for (auto& g : gt)
    for (int j = 0; j < 24; ++j) g.row(j) = Eigen::RowVector3d(n(rng), n(rng) + 1, n(rng));
  gt[1].col(0).array() += 2.0;  // a second person 2 m away
  geom::Sim3 S;                 // predictions live in another frame: x_gt = S x_pred
  S.s = 1.5;
  S.R = random_rotation(rng);
  S.t = Eigen::Vector3d(0.5, 0, -1);
  const geom::Sim3 Sinv = S.inverse();
  std::vector<Joints> pred = {Sinv.apply_rows(gt[1]), Sinv.apply_rows(gt[0])};  // swapped order
  PersonMetrics m = person_metrics(pred, gt, S);
  EXPECT_THAT(m.gt_to_pred, ::testing::ElementsAre(1, 0));
  EXPECT_NEAR(*m.CA_MPJPE, 0, 1e-12);
  EXPECT_NEAR(*m.GA_MPJPE, 0, 1e-9);
  EXPECT_NEAR(*m.PA_MPJPE, 0, 1e-9);
  // Move one joint of one predicted person by 0.24 m (in gt units): CA = 0.24 / 48 joints.
  Joints shifted = gt[0];
  shifted(3, 0) += 0.24;
  pred[1] = Sinv.apply_rows(shifted);
  m = person_metrics(pred, gt, S);
  EXPECT_NEAR(*m.CA_MPJPE, 0.24 / 48, 1e-12);
  // A wrong global offset hurts CA but not GA/PA.
  geom::Sim3 off = S;
  off.t += Eigen::Vector3d(0.1, 0, 0);
  pred = {Sinv.apply_rows(gt[1]), Sinv.apply_rows(gt[0])};
  m = person_metrics(pred, gt, off);
  EXPECT_NEAR(*m.CA_MPJPE, 0.1, 1e-12);
  EXPECT_NEAR(*m.GA_MPJPE, 0, 1e-9);
  EXPECT_NEAR(*m.PA_MPJPE, 0, 1e-9);
  // Missed and extra persons are counted, not averaged in.
  std::vector<Joints> one = {pred[0]};
  m = person_metrics(one, gt, S);
  EXPECT_EQ(m.matched, 1);
  EXPECT_EQ(m.missed, 1);
  std::vector<Joints> three = {pred[0], pred[1], pred[1]};
  EXPECT_EQ(person_metrics(three, gt, S).extra, 1);
  EXPECT_FALSE(person_metrics({}, gt, S).CA_MPJPE.has_value());
}

// A prediction far from every person is not paired with the one left over: a miss and an extra, not a 30 m CA.
TEST(PersonMetrics, TheGateTurnsAFarPairingIntoAMissAndAnExtra) {
  std::vector<Joints> gt(2, Joints::Zero(24, 3));
  gt[1].col(0).array() += 2.0;
  Joints far = gt[1];
  far.col(2).array() += 30.0;
  const std::vector<Joints> pred = {gt[0], far};
  const geom::Sim3 id;
  PersonMetrics m = person_metrics(pred, gt, id);
  EXPECT_THAT(m.gt_to_pred, ::testing::ElementsAre(0, -1));
  EXPECT_EQ(m.matched, 1);
  EXPECT_EQ(m.missed, 1);
  EXPECT_EQ(m.extra, 1);
  EXPECT_NEAR(*m.CA_MPJPE, 0, 1e-12);
  // With a gate wider than 30 m it is the old pairing: CA = 30 m over half the joints.
  m = person_metrics(pred, gt, id, 100.0);
  EXPECT_EQ(m.matched, 2);
  EXPECT_NEAR(*m.CA_MPJPE, 15.0, 1e-9);
  // The boundary: a mean joint distance equal to the gate is a match, just beyond it is not.
  Joints at = gt[0];
  at.col(0).array() += 0.5;
  const std::vector<Joints> one = {at};
  EXPECT_EQ(person_metrics(one, std::span<const Joints>(gt.data(), 1), id, 0.5).matched, 1);
  EXPECT_EQ(person_metrics(one, std::span<const Joints>(gt.data(), 1), id, 0.4999).matched, 0);
  EXPECT_THROW(person_metrics(one, gt, id, 0.0), std::invalid_argument);
}

// The gated assignment against every partial matching of up to 4 × 4 persons: the most pairs within the gate, then
// the least summed cost.
TEST(PersonMetrics, GatedMatchingAgreesWithExhaustiveSearch) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.5, 1.5);
  const geom::Sim3 id;
  const double gate = 0.8;
  for (int trial = 0; trial < 200; ++trial) {
    const int P = 1 + int(rng() % 4), Q = 1 + int(rng() % 4);
    auto person = [&] {
      Joints j(3, 3);
      const Eigen::RowVector3d c(u(rng), 0, u(rng));
      for (int k = 0; k < 3; ++k) j.row(k) = c + Eigen::RowVector3d(0.1 * u(rng), k * 0.3, 0.1 * u(rng));
      return j;
    };
    std::vector<Joints> gt, pred;
    for (int p = 0; p < P; ++p) gt.push_back(person());
    for (int q = 0; q < Q; ++q) pred.push_back(person());
    Eigen::MatrixXd c(P, Q);
    for (int p = 0; p < P; ++p)
      for (int q = 0; q < Q; ++q) c(p, q) = (pred[std::size_t(q)] - gt[std::size_t(p)]).rowwise().norm().mean();
    int best_n = -1;
    double best_cost = 0;
    std::vector<int> assign(std::size_t(P), -1);
    std::vector<bool> used(std::size_t(Q), false);
    std::function<void(int, int, double)> search = [&](int p, int n, double cost) {
      if (p == P) {
        if (n > best_n || (n == best_n && cost < best_cost - 1e-12)) best_n = n, best_cost = cost;
        return;
      }
      search(p + 1, n, cost);
      for (int q = 0; q < Q; ++q)
        if (!used[std::size_t(q)] && c(p, q) <= gate) {
          used[std::size_t(q)] = true;
          search(p + 1, n + 1, cost + c(p, q));
          used[std::size_t(q)] = false;
        }
    };
    search(0, 0, 0.0);
    const PersonMetrics m = person_metrics(pred, gt, id, gate);
    ASSERT_EQ(m.matched, best_n) << "trial " << trial;
    EXPECT_EQ(m.missed, P - best_n);
    EXPECT_EQ(m.extra, Q - best_n);
    if (best_n > 0) {
      EXPECT_NEAR(*m.CA_MPJPE, best_cost / best_n, 1e-9) << "trial " << trial;
    }
  }
}

// The mean pose: copies of one pose under random similarities have that pose as their mean (PA 0 against each);
// for two poses, the mean lies between them, closer in PA than either is to the other.
TEST(PersonMetrics, ProcrustesMeanPose) {
  std::mt19937_64 rng(23);
  std::normal_distribution<double> n(0, 0.3);
  Joints base(24, 3);
  for (int j = 0; j < 24; ++j) base.row(j) = Eigen::RowVector3d(n(rng), n(rng), n(rng));
  std::vector<Joints> copies;
  for (int k = 0; k < 5; ++k) {
    geom::Sim3 S;
    S.s = 0.5 + k;
    S.R = random_rotation(rng);
    S.t = Eigen::Vector3d(n(rng), n(rng), n(rng));
    copies.push_back(S.apply_rows(base));
  }
  const Joints mean = procrustes_mean_pose(copies);
  EXPECT_NEAR(mean.norm(), 1.0, 1e-12);
  EXPECT_NEAR(mean.colwise().mean().norm(), 0.0, 1e-12);
  EXPECT_NEAR(pa_mpjpe_of_pose(mean, copies), 0.0, 1e-9);
  Joints other = base;
  for (int j = 0; j < 24; ++j) other.row(j) += Eigen::RowVector3d(n(rng), n(rng), n(rng));
  const std::vector<Joints> two = {base, other};
  const Joints m2 = procrustes_mean_pose(two);
  const std::vector<Joints> just_other = {other};
  const double apart = pa_mpjpe_of_pose(base, just_other);
  EXPECT_LT(pa_mpjpe_of_pose(m2, two), apart);
  EXPECT_GT(pa_mpjpe_of_pose(m2, two), 0.0);
  // PA of a pose against itself, any similarity away, is 0; against a target set it averages the joints.
  const std::vector<Joints> self = {copies[3]};
  EXPECT_NEAR(pa_mpjpe_of_pose(base, self), 0.0, 1e-9);
  EXPECT_THROW(procrustes_mean_pose({}), std::invalid_argument);
  const std::vector<Joints> mixed = {base, Joints::Zero(17, 3)};
  EXPECT_THROW(procrustes_mean_pose(mixed), std::invalid_argument);
}

TEST(Association, StrictAidpAndCoverageByHand) {
  ViewIdentities perfect = {{"a", {{1, 7}, {2, 8}}}, {"b", {{1, 7}, {2, 8}}}, {"c", {{1, 7}, {2, 8}}}};
  AssociationMetrics m = association_metrics(perfect);
  EXPECT_EQ(*m.AIDP_strict, 100);
  EXPECT_EQ(*m.id_coverage, 1);
  EXPECT_EQ(m.pairs, 6);
  // Swapped ids in view c: the 4 (pair, person) entries involving c are wrong → 2/6.
  ViewIdentities swapped = perfect;
  swapped["c"] = {{1, 8}, {2, 7}};
  EXPECT_NEAR(*association_metrics(swapped).AIDP_strict, 100.0 / 3, 1e-12);
  // One id given to both persons in view b: nothing involving b counts as correct → 2/6.
  ViewIdentities dup = perfect;
  dup["b"] = {{1, 7}, {2, 7}};
  EXPECT_NEAR(*association_metrics(dup).AIDP_strict, 100.0 / 3, 1e-12);
  // Person 2 not found in view a (−1), person 1 not visible in view c.
  ViewIdentities partial = {{"a", {{1, 7}, {2, -1}}}, {"b", {{1, 7}, {2, 8}}}, {"c", {{2, 8}}}};
  m = association_metrics(partial);
  EXPECT_EQ(m.pairs, 2);  // (a,b,1) and (b,c,2)
  EXPECT_EQ(*m.AIDP_strict, 100);
  EXPECT_NEAR(*m.id_coverage, 4.0 / 5, 1e-12);
  EXPECT_FALSE(association_metrics({{"a", {{1, 3}}}}).AIDP_strict.has_value());
  EXPECT_FALSE(association_metrics({{"a", {{1, 3}}}}).AIDP.has_value());  // one view: no pair
}

// AIDP and AIDR against MvMHAT's eval/Eval_code/evaluation_MHA.m, run unmodified (GNU Octave) on MOT files of
// these cases with exact boxes: the values it printed.
TEST(Association, AidpAsMvmhatComputesIt) {
  // A fresh id in one view (person 1: 1, 1, 7): a recall error only. The strict precision counts it.
  ViewIdentities fresh = {{"v0", {{1, 1}, {2, 2}}}, {"v1", {{1, 1}, {2, 2}}}, {"v2", {{1, 7}, {2, 2}}}};
  AssociationMetrics m = association_metrics(fresh);
  EXPECT_NEAR(*m.AIDP, 100.0, 1e-12);
  EXPECT_NEAR(*m.AIDR, 100.0 * 4 / 6, 1e-12);
  EXPECT_NEAR(*m.AIDP_strict, 100.0 * 4 / 6, 1e-12);
  // Two persons share an id in a view: the first of them (the lower person id) keeps it.
  ViewIdentities shared = {{"v0", {{1, 1}, {2, 1}}}, {"v1", {{1, 1}, {2, 2}}}};
  m = association_metrics(shared);
  EXPECT_NEAR(*m.AIDP, 100.0, 1e-12);
  EXPECT_NEAR(*m.AIDR, 50.0, 1e-12);
  EXPECT_NEAR(*m.AIDP_strict, 0.0, 1e-12);
  // The same case with the sharing persons' order reversed (in the reference: the other row first in its files):
  // the person who keeps the id in v0 has another in v1, so 0.
  ViewIdentities shared2 = {{"v0", {{1, 1}, {2, 1}}}, {"v1", {{1, 2}, {2, 1}}}};
  EXPECT_NEAR(*association_metrics(shared2).AIDP, 0.0, 1e-12);
  // A view with k detections and no person: every pair with it adds k to the denominator, 1 / (1 + 2k).
  ViewIdentities empty_view = {{"v0", {{1, 1}}}, {"v1", {{1, 1}}}, {"v2", {}}};
  EXPECT_NEAR(*association_metrics(empty_view, {{"v2", 1}}).AIDP, 100.0 / 3, 1e-12);
  EXPECT_NEAR(*association_metrics(empty_view, {{"v2", 2}}).AIDP, 100.0 / 5, 1e-12);
  EXPECT_NEAR(*association_metrics(empty_view).AIDP, 100.0, 1e-12);
  EXPECT_NEAR(*association_metrics(empty_view).AIDR, 100.0, 1e-12);
  // Detections of views with persons are not read.
  EXPECT_NEAR(*association_metrics(empty_view, {{"v0", 5}, {"v1", 3}}).AIDP, 100.0, 1e-12);
  // Fresh ids on both sides of the only pair: 0/0, which the reference scores 0.
  ViewIdentities fresh2 = {{"v0", {{1, 1}}}, {"v1", {{1, 7}}}};
  EXPECT_NEAR(*association_metrics(fresh2).AIDP, 0.0, 1e-12);
  EXPECT_NEAR(*association_metrics(fresh2).AIDR, 0.0, 1e-12);
  // Swapped ids: two false links.
  ViewIdentities swap = {{"v0", {{1, 1}, {2, 2}}}, {"v1", {{1, 2}, {2, 1}}}};
  EXPECT_NEAR(*association_metrics(swap).AIDP, 0.0, 1e-12);
  // A person not found (−1) in one view: recall only.
  ViewIdentities unmatched = {{"v0", {{1, 1}, {2, 2}}}, {"v1", {{1, 1}, {2, -1}}}};
  m = association_metrics(unmatched);
  EXPECT_NEAR(*m.AIDP, 100.0, 1e-12);
  EXPECT_NEAR(*m.AIDR, 50.0, 1e-12);
}

// Pooled scenes: AIDP and AIDR are the means of the scenes' own values (the reference averages its frames), not the
// pooled counts.
TEST(Association, AidpAveragesScenes) {
  ViewIdentities a = {{"v0", {{1, 1}}}, {"v1", {{1, 1}}}};                                  // 1/1
  ViewIdentities b = {{"v0", {{1, 1}, {2, 2}, {3, 3}}}, {"v1", {{1, 2}, {2, 1}, {3, 3}}}};  // 1/3
  ViewIdentities all;
  append_scene_identities(all, "a", 0, a);
  append_scene_identities(all, "b", 1, b);
  const AssociationMetrics m = association_metrics(all);
  EXPECT_EQ(m.scenes, 2);
  EXPECT_NEAR(*m.AIDP, 100.0 * (1.0 + 1.0 / 3) / 2, 1e-12);  // pooled counts would give 2/4
  EXPECT_NEAR(*association_metrics(a).AIDP, 100.0, 1e-12);
  EXPECT_NEAR(*association_metrics(b).AIDP, 100.0 / 3, 1e-12);
  // Detections are pooled under the same names.
  ViewDetections dets;
  ViewIdentities all2;
  append_scene_identities(all2, "a", 0, {{"v0", {{1, 1}}}, {"v1", {{1, 1}}}, {"v2", {}}}, &dets, {{"v2", 1}});
  EXPECT_EQ(dets.at("a/v2"), 1);
  EXPECT_NEAR(*association_metrics(all2, dets).AIDP, 100.0 / 3, 1e-12);
}

TEST(Association, IdentitiesFromInstanceMaps) {
  using Map = Eigen::Matrix<std::uint16_t, Eigen::Dynamic, Eigen::Dynamic>;
  Map gt = Map::Zero(4, 6), pred = Map::Zero(4, 6);
  gt.block(0, 0, 4, 2).setConstant(1);  // person 1: left 8 pixels
  gt.block(0, 3, 4, 3).setConstant(2);  // person 2: right 12 pixels
  pred.block(0, 0, 4, 2).setConstant(5);
  pred.block(0, 4, 4, 2).setConstant(9);  // IoU with person 2 = 8/12 ≥ 0.5
  auto ids = identities_from_instances(gt, pred);
  EXPECT_EQ(ids.at(1), 5);
  EXPECT_EQ(ids.at(2), 9);
  pred.block(0, 3, 4, 3).setZero();
  pred(0, 5) = 9;  // IoU 1/12 < 0.5: not found
  ids = identities_from_instances(gt, pred);
  EXPECT_EQ(ids.at(2), -1);
  EXPECT_THROW(identities_from_instances(gt, Map::Zero(3, 6)), std::invalid_argument);
}

TEST(TokenMetrics, PrecisionRecallAndAveragePrecision) {
  const std::vector<double> s = {0.9, 0.8, 0.7, 0.6};
  const std::vector<std::uint8_t> y = {1, 0, 1, 0};
  const TokenMetrics m = token_metrics(s, y, 0.75);
  EXPECT_DOUBLE_EQ(m.precision, 0.5);
  EXPECT_DOUBLE_EQ(m.recall, 0.5);
  EXPECT_DOUBLE_EQ(m.F1, 0.5);
  // AP: thresholds 0.9 (R .5, P 1), 0.8 (R .5), 0.7 (R 1, P 2/3): 0.5·1 + 0.5·2/3.
  EXPECT_NEAR(m.PR_AUC, 0.5 + 0.5 * 2.0 / 3.0, 1e-12);
  // Ties form one threshold: all equal scores give AP = the positive rate.
  const std::vector<double> tied = {0.5, 0.5, 0.5, 0.5};
  EXPECT_NEAR(token_metrics(tied, y, 0.5).PR_AUC, 0.5, 1e-12);
  const std::vector<double> perfect = {0.9, 0.1, 0.8, 0.2};
  EXPECT_NEAR(token_metrics(perfect, y, 0.5).PR_AUC, 1.0, 1e-12);
}

// Pooling scenes: person 1 of scene A and person 1 of scene B are different people, so no pair spans two scenes.
TEST(Association, PooledScenesCountOnlyPairsWithinAScene) {
  // Each scene alone: views agree on every person (AIDP 100), but the predicted ids differ between scenes.
  const ViewIdentities a = {{"cam0", {{1, 7}, {2, 8}}}, {"cam1", {{1, 7}, {2, 8}}}};
  const ViewIdentities b = {{"cam0", {{1, 3}, {2, -1}}}, {"cam1", {{1, 3}, {2, 4}}}};
  ViewIdentities all;
  append_scene_identities(all, "sA", 0, a);
  append_scene_identities(all, "sB", 1, b);
  const AssociationMetrics m = association_metrics(all);
  EXPECT_EQ(m.pairs, 3);  // A: persons 1 and 2; B: person 1 (person 2 has no id in cam0)
  EXPECT_NEAR(*m.AIDP, 100.0, 1e-12);
  EXPECT_NEAR(*m.id_coverage, 7.0 / 8, 1e-12);
  // Without the renumbering, the views of A and B would be compared with each other: the old pooled AIDP.
  ViewIdentities naive;
  for (const auto& [v, ids] : a) naive["sA/" + v] = ids;
  for (const auto& [v, ids] : b) naive["sB/" + v] = ids;
  EXPECT_GT(association_metrics(naive).pairs, m.pairs);
  EXPECT_LT(*association_metrics(naive).AIDP_strict, 100.0);
  EXPECT_THROW(append_scene_identities(all, "sC", -1, a), std::invalid_argument);
  EXPECT_THROW(append_scene_identities(all, "sC", 2, {{"cam0", {{1 << 20, 1}}}}), std::invalid_argument);
}

// The PR curve against the obvious computation: for each distinct score s, precision and recall of "score ≥ s";
// its step integral is PR-AUC; the subset keeps both ends.
TEST(TokenMetrics, PrCurveMatchesBruteForceAndIntegratesToPrAuc) {
  std::mt19937_64 rng(5);
  std::uniform_int_distribution<int> q(0, 40);  // quantised scores: many ties
  std::vector<double> s(500);
  std::vector<std::uint8_t> y(500);
  for (std::size_t i = 0; i < s.size(); ++i) {
    s[i] = q(rng) / 40.0;
    y[i] = std::uniform_real_distribution<double>(0, 1)(rng) < 0.2 + 0.6 * s[i];
  }
  const PrCurve c = pr_curve(s, y, 1000);
  std::vector<double> distinct(s.begin(), s.end());
  std::sort(distinct.begin(), distinct.end(), std::greater<>());
  distinct.erase(std::unique(distinct.begin(), distinct.end()), distinct.end());
  ASSERT_EQ(c.recall.size(), distinct.size());
  const double positives = double(std::count(y.begin(), y.end(), 1));
  double ap = 0, prev = 0;
  for (std::size_t k = 0; k < distinct.size(); ++k) {
    double tp = 0, fp = 0;
    for (std::size_t i = 0; i < s.size(); ++i)
      if (s[i] >= distinct[k]) (y[i] ? tp : fp) += 1;
    EXPECT_DOUBLE_EQ(c.threshold[k], distinct[k]);
    EXPECT_NEAR(c.recall[k], tp / positives, 1e-12);
    EXPECT_NEAR(c.precision[k], tp / (tp + fp), 1e-12);
    ap += (c.recall[k] - prev) * c.precision[k];
    prev = c.recall[k];
  }
  EXPECT_NEAR(c.recall.back(), 1.0, 1e-12);
  EXPECT_NEAR(ap, token_metrics(s, y, 0.5).PR_AUC, 1e-12);
  const PrCurve few = pr_curve(s, y, 7);
  ASSERT_EQ(few.recall.size(), 7u);
  EXPECT_EQ(few.threshold.front(), c.threshold.front());
  EXPECT_EQ(few.threshold.back(), c.threshold.back());
  for (std::size_t k = 1; k < 7; ++k) EXPECT_LT(few.threshold[k], few.threshold[k - 1]) << "a subset, in order";
  EXPECT_TRUE(pr_curve(s, std::vector<std::uint8_t>(500, 0)).recall.empty());
  EXPECT_THROW(pr_curve(s, std::vector<std::uint8_t>(3, 0)), std::invalid_argument);
}

}  // namespace
}  // namespace mvhr::eval

namespace mvhr::eval {
namespace {

// GA- and PA-MPJPE are invariant to any similarity applied to the prediction.
TEST(PersonMetrics, GaAndPaAreInvariantToASimilarityOfThePrediction) {
  std::mt19937_64 rng(21);
  std::normal_distribution<double> n(0, 0.3);
  std::vector<Joints> gt(2, Joints(17, 3)), pred(2, Joints(17, 3));
  for (int p = 0; p < 2; ++p)
    for (int j = 0; j < 17; ++j) {
      gt[std::size_t(p)].row(j) = Eigen::RowVector3d(n(rng) + 2 * p, n(rng), n(rng));
      pred[std::size_t(p)].row(j) = gt[std::size_t(p)].row(j) + 0.05 * Eigen::RowVector3d(n(rng), n(rng), n(rng));
    }
  const PersonMetrics a = person_metrics(pred, gt, geom::Sim3{});
  geom::Sim3 S;
  S.s = 0.4;
  S.R = random_rotation(rng);
  S.t = Eigen::Vector3d(3, -2, 1);
  std::vector<Joints> moved = {S.apply_rows(pred[0]), S.apply_rows(pred[1])};
  const PersonMetrics b = person_metrics(moved, gt, S.inverse());  // the alignment undoes S: same matching
  EXPECT_NEAR(*a.GA_MPJPE, *b.GA_MPJPE, 1e-9);
  EXPECT_NEAR(*a.PA_MPJPE, *b.PA_MPJPE, 1e-9);
  EXPECT_NEAR(*a.CA_MPJPE, *b.CA_MPJPE, 1e-9);
  EXPECT_GT(*a.PA_MPJPE, 0.01);
  EXPECT_LE(*a.PA_MPJPE, *a.CA_MPJPE + 1e-12);  // per-person alignment can only lower the error
}

}  // namespace
}  // namespace mvhr::eval

namespace mvhr::eval {
namespace {

// s-TE and s-CCA@10 by hand, with a given (identity) alignment: one of three centres 0.3 m off.
TEST(CameraMetrics, TranslationErrorByHand) {
  std::vector<Camera> gt = {cam(Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 0, 0)),
                            cam(Eigen::Matrix3d::Identity(), Eigen::Vector3d(-2, 0, 0)),
                            cam(Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, -2, 0))};
  std::vector<Camera> pred = gt;
  pred[2].t.z() -= 0.3;  // centre c = −Rᵀt moves by 0.3 along z
  CameraAlignment id;
  id.scene_scale = 2.0;  // 0.10 · L = 0.2 < 0.3: that camera is not "close"
  const CameraMetrics m = camera_metrics(pred, gt, id);
  EXPECT_NEAR(m.sTE, 0.1, 1e-12);
  EXPECT_NEAR(m.sCCA10, 2.0 / 3.0, 1e-12);
  id.scene_scale = 4.0;  // 0.4 > 0.3
  EXPECT_NEAR(camera_metrics(pred, gt, id).sCCA10, 1.0, 1e-12);
}

}  // namespace
}  // namespace mvhr::eval
