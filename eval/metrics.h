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
  int pairs = 0;      // camera pairs (0 for a single camera: the pair metrics are then undefined)
};

// Cameras paired by index; `align` from align_cameras on the same lists.
CameraMetrics camera_metrics(std::span<const geom::Camera> pred, std::span<const geom::Camera> gt,
                             const CameraAlignment& align);

// A person's joints [J, 3] (rows).
using Joints = Eigen::MatrixX3d;

struct PersonMetrics {
  std::vector<int> gt_to_pred;  // matched predicted index per ground-truth person, −1 when missed
  int missed = 0, extra = 0, matched = 0;
  std::optional<double> CA_MPJPE, GA_MPJPE, PA_MPJPE;  // metres; nullopt without matches
};

// Matching: Hungarian on C_pq = mean_j ‖T(x̂_qj) − x_pj‖ with T the camera alignment. Then
//   CA-MPJPE = mean over matched (p, q) and joints j of ‖T(x̂_qj) − x_pj‖,
//   GA-MPJPE: one Umeyama Sim(3) G over the joints of all matched persons together, mean ‖G(x̂_qj) − x_pj‖,
//   PA-MPJPE: one Umeyama Sim(3) per matched person, mean distance.
// Throws std::invalid_argument when joint counts differ.
PersonMetrics person_metrics(std::span<const Joints> pred, std::span<const Joints> gt, const geom::Sim3& align);

// Per view: ground-truth person id → predicted id (−1 = visible but not found). Persons absent from a view's map
// are not visible in it.
using ViewIdentities = scene::ViewIdentities;  // view → gt id → predicted id (−1 none)

struct AssociationMetrics {
  std::optional<double> AIDP;         // %, nullopt when no person has an id in two views
  std::optional<double> id_coverage;  // share of (view, visible person) pairs with a predicted id
  int pairs = 0;                      // (view pair, person) pairs counted by AIDP
};

// AIDP = 100 · |{(v, w, p): v < w, id_v(p) = id_w(p) ≠ −1, and that id is given to no other person in v or w}|
//        / |{(v, w, p): v < w, id_v(p) ≠ −1, id_w(p) ≠ −1}|.
AssociationMetrics association_metrics(const ViewIdentities& ids);

// Pools one scene's identities into `all` for a dataset-wide AIDP and id_coverage: views become "<scene>/<view>"
// and ground-truth ids are renumbered per scene (scene_index · 2^20 + id), so association_metrics counts only pairs
// of views of the same scene — person 1 of one scene is not person 1 of another. Throws std::invalid_argument for
// a negative scene index or ids outside [0, 2^20).
void append_scene_identities(ViewIdentities& all, const std::string& scene, int scene_index, const ViewIdentities& ids);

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
