// The paper's metrics as pure functions (no files): camera accuracy, person matching and MPJPE variants,
// association (AIDP, id coverage), and token-level human-confidence scores. Each formula is in a comment.
#pragma once

#include "scene/predictions.h"

#include <Eigen/Core>
#include <map>
#include <optional>
#include <span>
#include <vector>

#include "eval/alignment.h"
#include "geom/camera.h"

namespace mvhr::eval {

struct CameraMetrics {
  double AE = 0;      // mean over pairs i<j of ∠(R_i^pred R_j^predᵀ, R_i^gt R_j^gtᵀ), degrees
  double RRA10 = 0;   // share of those pairs with angle < 10°
  double sTE = 0;     // mean_i ‖s R c_i^pred + t − c_i^gt‖ (metres)
  double sCCA10 = 0;  // share of cameras with that error < 0.10·L
  double AUC10 = 0;   // AUC of max(rotation, unsigned translation-direction) error of relative poses, 1° bins
                      // [0,1), …, [9,10]: an error of exactly 10° is in the last bin (as np.histogram closes it)
  int pairs = 0;      // camera pairs (0 for a single camera: the pair metrics are then undefined)
};

// AUC@max_deg of relative-pose errors (degrees), as the published camera metrics compute it: a histogram of the
// errors over 1° bins [0,1), …, [max_deg−1, max_deg] (the last bin closed, as np.histogram), its cumulative sum
// over the number of errors, averaged over the bins. Errors above max_deg, negative or NaN count as failures.
// 0 for no errors; max_deg must be a positive integer (std::invalid_argument otherwise).
double pose_auc(std::span<const double> errors_deg, int max_deg = 10);

// Cameras paired by index; `align` from align_cameras on the same lists.
CameraMetrics camera_metrics(std::span<const geom::Camera> pred, std::span<const geom::Camera> gt,
                             const CameraAlignment& align);

// A person's joints [J, 3] (rows).
using Joints = Eigen::MatrixX3d;

struct PersonMetrics {
  std::vector<int> gt_to_pred;  // matched predicted index per ground-truth person, −1 when missed
  int missed = 0, extra = 0, matched = 0;
  std::optional<double> CA_MPJPE, GA_MPJPE, PA_MPJPE;  // metres; nullopt without matches
  // Per ground-truth person: its own CA- and PA-MPJPE (metres, over its valid joints); NaN when it was missed.
  std::vector<double> CA_per_gt, PA_per_gt;
};

// The person-matching gate (metres): a ground-truth person and a prediction whose mean joint distance after the
// camera alignment exceeds it are never a match; the person counts as missed and the prediction as extra.
inline constexpr double kDefaultMatchGate = 1.0;

// Which joints of a person are scored: one flag per joint; empty means every joint.
using JointMask = std::vector<bool>;

// Matching: Hungarian on C_pq = mean_j ‖T(x̂_qj) − x_pj‖ with T the camera alignment, pairs with C_pq > gate
// excluded (the assignment maximises the number of pairs within the gate, then minimises their summed cost). Then
//   CA-MPJPE = mean over matched (p, q) and joints j of ‖T(x̂_qj) − x_pj‖,
//   GA-MPJPE: one Umeyama Sim(3) G over the joints of all matched persons together, mean ‖G(x̂_qj) − x_pj‖,
//   PA-MPJPE: one Umeyama Sim(3) per matched person, mean distance.
// (A similarity fitted on fewer than 3 joints, or a degenerate one, falls back to the camera alignment T.)
// `gt_valid` (empty, or one mask per ground-truth person) restricts every sum, mean and fit above to the valid
// joints of each person; a person without a valid joint is never matched and counts as missed. Throws
// std::invalid_argument when joint counts or mask sizes differ or the gate is not positive.
PersonMetrics person_metrics(std::span<const Joints> pred, std::span<const Joints> gt, const geom::Sim3& align,
                             double match_gate = kDefaultMatchGate, std::span<const JointMask> gt_valid = {});

// The generalised-Procrustes mean of poses [J, 3]: each pose centred and scaled to unit Frobenius norm, then, until
// the mean moves less than 1e-12 (or 100 rounds), every pose turned onto the mean (Umeyama, no scale) and the mean
// recomputed and normalised. Returned centred with unit norm. A constant prediction of it is the mean-pose baseline:
// a body regressor that learnt nothing scores about its PA-MPJPE. Throws std::invalid_argument for no poses or
// differing joint counts.
Joints procrustes_mean_pose(std::span<const Joints> poses);

// PA-MPJPE of `pose` against each of `targets` (one Umeyama similarity each), averaged over all their joints;
// with `valid` (one mask per target, or empty) over their valid joints only, each fit on those joints.
double pa_mpjpe_of_pose(const Joints& pose, std::span<const Joints> targets, std::span<const JointMask> valid = {});

// Per view: ground-truth person id → predicted id (−1 = visible but not found). Persons absent from a view's map
// are not visible in it.
using ViewIdentities = scene::ViewIdentities;  // view → gt id → predicted id (−1 none)

// Per view: how many instances the prediction has in it (matched to a person or not). Only views without any
// visible person read it (see AIDP); a view missing here has none.
using ViewDetections = std::map<std::string, int>;

struct AssociationMetrics {
  // AIDP as MvMHAT's evaluation computes its MVIDP (realgump/MvMHAT, eval/Eval_code/evaluation_MHA.m), per scene
  // and averaged over scenes (its frames), in %: over the view pairs v < w of a scene,
  //   TP  = #persons visible in both whose predicted id is the same in v and w,
  //   den = #predicted ids carried by a person in v and by a person in w (whichever persons), or, when w (else v)
  //         shows no person at all, that view's detections,
  //   AIDP_scene = 100 · ΣTP / Σden (0 when 0/0, as there), with an id carried by several persons of a view kept
  //   only by the first of them (the lowest person id, as the first row of its files). A fresh id in one view lowers
  //   AIDR, not AIDP. nullopt for scenes with fewer than two views.
  std::optional<double> AIDP;
  // MvMHAT's MVIDR the same way: 100 · ΣTP / Σ #persons visible in both views.
  std::optional<double> AIDR;
  // The stricter pooled precision: 100 · |{(v, w, p): v < w, id_v(p) = id_w(p) ≠ −1, and that id is given to no
  // other person in v or w}| / |{(v, w, p): v < w, id_v(p) ≠ −1, id_w(p) ≠ −1}|; nullopt when no person has an id
  // in two views.
  std::optional<double> AIDP_strict;
  std::optional<double> id_coverage;  // share of (view, visible person) pairs with a predicted id
  int pairs = 0;                      // (view pair, person) pairs counted by AIDP_strict
  int scenes = 0;                     // scenes averaged by AIDP and AIDR
};

// Views named "<scene>/<view>" (append_scene_identities) are grouped by scene: AIDP and AIDR average the scenes,
// AIDP_strict and id_coverage pool them; other names form one scene.
AssociationMetrics association_metrics(const ViewIdentities& ids, const ViewDetections& detections = {});

// Pools one scene's identities into `all` for a dataset-wide AIDP and id_coverage: views become "<scene>/<view>"
// and ground-truth ids are renumbered per scene (scene_index · 2^20 + id), so association_metrics counts only pairs
// of views of the same scene — person 1 of one scene is not person 1 of another. `detections` (per view of the
// scene) go to `all_detections` under the same names. Throws std::invalid_argument for a negative scene index or
// ids outside [0, 2^20).
void append_scene_identities(ViewIdentities& all, const std::string& scene, int scene_index, const ViewIdentities& ids,
                             ViewDetections* all_detections = nullptr, const ViewDetections& detections = {});

// The number of instances (distinct labels > 0) in a map.
int count_instances(const Eigen::Matrix<std::uint16_t, Eigen::Dynamic, Eigen::Dynamic>& map);

// Identities of one view from instance maps: Hungarian on 1 − IoU between ground-truth and predicted instance
// masks (labels > 0), keeping matches with IoU ≥ 0.5. Every gt id present in the map appears in the result.
// Both maps must be the same size (std::invalid_argument otherwise).
std::map<int, int> identities_from_instances(const Eigen::Matrix<std::uint16_t, Eigen::Dynamic, Eigen::Dynamic>& gt,
                                             const Eigen::Matrix<std::uint16_t, Eigen::Dynamic, Eigen::Dynamic>& pred);

struct TokenMetrics {
  double precision = 0, recall = 0, F1 = 0;  // at score > threshold
  double PR_AUC = 0;  // average precision Σ_n (R_n − R_{n−1}) P_n over descending thresholds
  int positives = 0, total = 0;
};

// Scores in [0, 1] against binary labels. Ties in score form one threshold (as sklearn's average_precision).
TokenMetrics token_metrics(std::span<const double> scores, std::span<const std::uint8_t> labels, double threshold);

// The precision-recall curve behind TokenMetrics::PR_AUC: one point per distinct score (threshold "score ≥ s",
// descending), recall increasing. With more than max_points points, an evenly spaced subset by rank that keeps the
// first and the last (max_points ≥ 2). Empty without positives. Sizes must agree (std::invalid_argument).
struct PrCurve {
  std::vector<double> recall, precision, threshold;
};
PrCurve pr_curve(std::span<const double> scores, std::span<const std::uint8_t> labels, std::size_t max_points = 200);

}  // namespace mvhr::eval
