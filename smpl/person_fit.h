// Test-time person fit (test_time.person_fit): the regressed body moved, turned and scaled about its pelvis so that its
// joints project onto a 2D keypoint detector's joints in every view, robustly, with a prior that keeps the
// correction small. With pose_prior_deg > 0 each joint's local rotation is corrected as well (a prior of that σ per
// axis towards the network's pose), the bones keeping their lengths; the shape stays the network's. The views'
// evidence is what the triangulation baseline triangulates: the regressed body replaces the per-joint DLT as the
// model the detections are explained by.
#pragma once

#include <Eigen/Core>
#include <array>
#include <span>
#include <vector>

#include "geom/camera.h"
#include "smpl/model_io.h"
#include "util/options.h"

namespace mvhr::smpl {

struct PersonFitOptions {
  bool enabled = true;
  int max_iterations = 50;         // Levenberg–Marquardt iterations per person
  double sigma_px = 3.0;           // expected error of a detected joint (px): the residuals' unit
  double huber = 2.0;              // Huber threshold of a residual, in sigma_px
  double min_confidence = 0.5;     // detections below are not used
  int min_views = 2;               // a person detected in fewer views is left as regressed
  int min_joints = 8;              // ... or with fewer detected joints over all views
  double rotation_prior_deg = 10;  // σ of the rotation correction (deg)
  double translation_prior = 1.0;  // σ of the translation, as a multiple of the body's joint spread (RMS distance)
  double scale_prior = 0.1;        // σ of the log scale correction; 0 keeps the scale
  double pose_prior_deg = 0;       // σ of each joint's local rotation correction (deg); 0 keeps the articulation
  bool cameras = false;            // then the views (all but the first) refined with the bodies (fit_cameras)
  double camera_rotation_prior_deg = 2.0;  // σ of a view's rotation correction (deg)
  double camera_translation_prior = 0.03;  // σ of its translation, as a fraction of its detected joints' mean depth
  int camera_min_joints = 10;              // a view with fewer detected joints (all persons) is not moved
  template <class V>
  void visit(V& v) {
    v("enabled", enabled,
      "fit each predicted person's pose in the scene (rotation, translation and scale about its pelvis) to the 2D "
      "keypoint detections of its mask regions (views/<v>/keypoints2d.json) at test time");
    v("max_iterations", max_iterations, "solver iterations per person", InRange{1, 1000});
    v("sigma_px", sigma_px, "expected error of a detected joint (px)", Positive{});
    v("huber", huber, "Huber threshold of a joint's residual, in sigma_px", Positive{});
    v("min_confidence", min_confidence, "detected joints below this confidence are not used", InRange{0, 1});
    v("min_views", min_views, "fewest views with detections for a person to be fitted", InRange{1, 1000});
    v("min_joints", min_joints, "fewest detected joints (all views) for a person to be fitted", InRange{1, 100000});
    v("rotation_prior_deg", rotation_prior_deg, "σ of the rotation correction (deg)", Positive{});
    v("translation_prior", translation_prior,
      "σ of the translation correction, as a multiple of the body's joint spread", Positive{});
    v("scale_prior", scale_prior, "σ of the log-scale correction (0: the scale is kept)", NonNegative{});
    v("pose_prior_deg", pose_prior_deg,
      "σ of each body joint's local rotation correction, per axis (deg; 0: the network's articulation is kept)",
      NonNegative{});
    v("cameras", cameras,
      "after the persons, refine the cameras of all views but the first jointly with the persons' rotations, "
      "translations and scales from the same detections (the articulation stays as fitted)");
    v("camera_rotation_prior_deg", camera_rotation_prior_deg, "σ of a view's rotation correction (deg)", Positive{});
    v("camera_translation_prior", camera_translation_prior,
      "σ of a view's translation correction, as a fraction of the mean depth of its detected joints", Positive{});
    v("camera_min_joints", camera_min_joints,
      "fewest detected joints (all fitted persons) for a view's camera to be refined", InRange{1, 100000});
  }
};

// One detected joint: the joint's index in the body's joints, the view's camera and the detection.
struct JointObservation {
  int camera = 0;  // index into the cameras
  int joint = 0;
  Eigen::Vector2d uv = Eigen::Vector2d::Zero();
  double weight = 1;  // the detection's confidence
};

// A body's kinematic tree and each joint's rotation in the estimated frame (the product of the local rotations down
// the chain, the global orientation first), for the pose correction.
struct Articulation {
  std::array<int, kNumJoints> parents{};           // the root's is −1; every other parent precedes its child
  std::array<Eigen::Matrix3d, kNumJoints> global;  // G_k = G_parent · R_k
};

// The joints with local rotation corrections: joint k ≥ 1 rotates by R_k·Exp(pose[k]) (pose[0] is not used: the root
// turns with the similarity), x'_k = x'_p + G'_p·G_pᵀ·(x_k − x_p), G'_k = G'_p·G_pᵀ·G_k·Exp(pose[k]), G'_0 = G_0. An
// empty pose returns the joints. Throws std::invalid_argument for a tree or size that does not fit the joints.
Eigen::MatrixX3d articulate(const Eigen::MatrixX3d& joints, const Articulation& articulation,
                            std::span<const Eigen::Vector3d> pose);

// x ↦ centre + t + exp(log_scale)·R·(x − centre), after the pose correction when there is one.
struct BodyCorrection {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  double log_scale = 0;
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> pose;  // per joint, the local rotation correction (axis-angle); empty: none
  bool fitted = false;                // false: too little evidence (the identity)
  int views = 0, joints = 0;
  double cost_before = 0, cost_after = 0;  // the robust cost (priors included) at the identity and the solution
  Eigen::Vector3d apply(const Eigen::Vector3d& x) const;
  Eigen::MatrixX3d apply(const Eigen::MatrixX3d& points) const;
};

// The correction of a body with `joints` (rows; estimated frame) about `centre` (its pelvis) that best explains the
// observations through the cameras (OpenCV distortion applied where a camera has it). Observations of joints
// outside the rows, of cameras outside the list, or behind a camera at the start are an error (std::out_of_range)
// or dropped (behind), respectively. The pose is corrected when options.pose_prior_deg > 0 and an articulation of
// the joints is given (kNumJoints rows); the similarity acts on the articulated joints (apply(articulate(...))).
BodyCorrection fit_person(const Eigen::MatrixX3d& joints, const Eigen::Vector3d& centre,
                          std::span<const geom::Camera> cameras, std::span<const JointObservation> observations,
                          const PersonFitOptions& options, const Articulation* articulation = nullptr);

// The camera refinement of `cameras`: a person's fitted joints (rows; estimated frame), the pelvis it turns about and
// its detections.
struct BodyObservations {
  Eigen::MatrixX3d joints;
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  std::vector<JointObservation> observations;
};

struct CameraFit {
  std::vector<geom::Camera> cameras;   // the views, corrected where `moved`
  std::vector<BodyCorrection> bodies;  // per body, its similarity (no pose); fitted = false: left out
  std::vector<bool> moved;
  bool fitted = false;  // false: the cameras and bodies as given
  double cost_before = 0, cost_after = 0;
};

// One joint least-squares problem over every body with enough evidence (options.min_views, min_joints): a
// similarity per body about its centre (the person fit's priors, about where it is now) and an se(3) correction per
// view but the first (x_c ↦ exp(ω)·x_c + τ, so R' = exp(ω)·R, t' = exp(ω)·t + τ, as fusion/register.h), with the
// priors camera_rotation_prior_deg and camera_translation_prior × the view's mean joint depth, robust reprojection
// residuals as fit_person's. Views with fewer than camera_min_joints detected joints stay as given; the first view
// fixes the frame. Out-of-range observations are an error (std::out_of_range).
CameraFit fit_cameras(std::span<const geom::Camera> cameras, std::span<const BodyObservations> bodies,
                      const PersonFitOptions& options);

}  // namespace mvhr::smpl
