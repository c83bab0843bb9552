#include "eval/metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <set>
#include <stdexcept>

#include "geom/rotation.h"
#include "geom/se3.h"
#include "util/hungarian.h"

namespace mvhr::eval {

namespace {
constexpr double kDeg = 180.0 / M_PI;

// Angle between two directions taken as unsigned: arccos |â·b̂| (degrees); 0 when both are zero, 90 when one is.
double unsigned_direction_angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const double na = a.norm(), nb = b.norm();
  if (na < 1e-12 && nb < 1e-12) return 0;
  if (na < 1e-12 || nb < 1e-12) return 90;
  return std::acos(std::clamp(std::abs(a.dot(b)) / (na * nb), 0.0, 1.0)) * kDeg;
}
}  // namespace

double pose_auc(std::span<const double> errors_deg, int max_deg) {
  if (max_deg <= 0) throw std::invalid_argument("pose_auc: max_deg must be positive, got " + std::to_string(max_deg));
  if (errors_deg.empty()) return 0;
  std::vector<double> hist(std::size_t(max_deg), 0.0);
  for (double e : errors_deg) {
    if (!(e >= 0 && e <= max_deg)) continue;                    // beyond the last bin, or not a number
    const int bin = std::min(int(std::floor(e)), max_deg - 1);  // the last bin is closed: [max_deg − 1, max_deg]
    hist[std::size_t(bin)] += 1.0;
  }
  double cum = 0, auc = 0;
  for (double h : hist) {
    cum += h / double(errors_deg.size());
    auc += cum;
  }
  return auc / max_deg;
}

CameraMetrics camera_metrics(std::span<const geom::Camera> pred, std::span<const geom::Camera> gt,
                             const CameraAlignment& align) {
  if (pred.size() != gt.size() || pred.empty())
    throw std::invalid_argument("camera_metrics: camera lists differ in length or are empty");
  const std::size_t n = pred.size();
  CameraMetrics m;
  // s-TE, s-CCA@10
  int close = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double e = (align.sim.apply(pred[i].center()) - gt[i].center()).norm();
    m.sTE += e;
    close += e < 0.10 * align.scene_scale;
  }
  m.sTE /= double(n);
  m.sCCA10 = double(close) / double(n);
  // Pair metrics over i < j.
  std::vector<double> errors;
  double ae = 0;
  int rra = 0;
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i + 1; j < n; ++j) {
      ++m.pairs;
      // Relative pose E_i E_j⁻¹ of world-to-camera matrices: R_ij = R_i R_jᵀ, t_ij = t_i − R_ij t_j.
      const Eigen::Matrix3d Rp = pred[i].R * pred[j].R.transpose(), Rg = gt[i].R * gt[j].R.transpose();
      const Eigen::Vector3d tp = pred[i].t - Rp * pred[j].t, tg = gt[i].t - Rg * gt[j].t;
      const double rot = geom::rotation_angle_between(Rp, Rg) * kDeg;
      ae += rot;
      rra += rot < 10.0;
      errors.push_back(std::max(rot, unsigned_direction_angle(tp, tg)));
    }
  if (m.pairs > 0) {
    m.AE = ae / m.pairs;
    m.RRA10 = double(rra) / m.pairs;
    m.AUC10 = pose_auc(errors, 10);
  }
  return m;
}

namespace {

// The rows of `x` whose flag is set (all rows for an empty mask).
Joints valid_rows(const Joints& x, const JointMask& valid) {
  if (valid.empty()) return x;
  Joints out(std::count(valid.begin(), valid.end(), true), 3);
  for (Eigen::Index j = 0, k = 0; j < x.rows(); ++j)
    if (valid[std::size_t(j)]) out.row(k++) = x.row(j);
  return out;
}

// `x` moved by the Umeyama similarity onto `target`, or `fallback` when there are fewer than 3 points or the fit
// is degenerate.
Joints similarity_fitted(const Joints& x, const Joints& target, const Joints& fallback) {
  if (x.rows() < 3) return fallback;
  const geom::UmeyamaResult u = geom::umeyama(x, target, true);
  return u.ok ? u.transform.apply_rows(x) : fallback;
}

const JointMask& mask_of(std::span<const JointMask> masks, std::size_t p) {
  static const JointMask kAll;
  return masks.empty() ? kAll : masks[p];
}

}  // namespace

PersonMetrics person_metrics(std::span<const Joints> pred, std::span<const Joints> gt, const geom::Sim3& align,
                             double match_gate, std::span<const JointMask> gt_valid) {
  if (!(match_gate > 0))
    throw std::invalid_argument("person_metrics: the match gate must be positive, got " + std::to_string(match_gate));
  PersonMetrics r;
  const int P = int(gt.size()), Q = int(pred.size());
  for (const auto& j : pred)
    if (!gt.empty() && j.rows() != gt[0].rows())
      throw std::invalid_argument("person_metrics: predicted persons have " + std::to_string(j.rows()) +
                                  " joints, ground truth " + std::to_string(gt[0].rows()));
  if (!gt_valid.empty() && gt_valid.size() != gt.size())
    throw std::invalid_argument("person_metrics: " + std::to_string(gt_valid.size()) + " joint masks for " +
                                std::to_string(P) + " persons");
  // Per person, the valid joints of the truth; the predictions' rows are taken at the same joints.
  std::vector<Joints> g_valid;
  for (int p = 0; p < P; ++p) {
    const JointMask& m = mask_of(gt_valid, std::size_t(p));
    if (!m.empty() && m.size() != std::size_t(gt[std::size_t(p)].rows()))
      throw std::invalid_argument("person_metrics: a joint mask of " + std::to_string(m.size()) + " flags for " +
                                  std::to_string(gt[std::size_t(p)].rows()) + " joints");
    g_valid.push_back(valid_rows(gt[std::size_t(p)], m));
  }
  std::vector<Joints> aligned;
  for (const auto& j : pred) aligned.push_back(align.apply_rows(j));
  Eigen::MatrixXd cost(P, Q);
  for (int p = 0; p < P; ++p)
    for (int q = 0; q < Q; ++q) {
      const JointMask& m = mask_of(gt_valid, std::size_t(p));
      cost(p, q) = g_valid[std::size_t(p)].rows() == 0
                       ? std::numeric_limits<double>::infinity()
                       : (valid_rows(aligned[std::size_t(q)], m) - g_valid[std::size_t(p)]).rowwise().norm().mean();
    }
  // Pairs beyond the gate cost more than any set of pairs within it, so the assignment takes as many pairs within
  // the gate as there can be; those it still makes beyond the gate are dropped.
  const double beyond = 1.0 + double(std::max(P, Q)) * match_gate;
  Eigen::MatrixXd gated = cost;
  for (Eigen::Index k = 0; k < gated.size(); ++k)
    if (!(gated.data()[k] <= match_gate)) gated.data()[k] = beyond;
  r.gt_to_pred = hungarian(gated);
  for (int p = 0; p < P; ++p) {
    int& q = r.gt_to_pred[std::size_t(p)];
    if (q >= 0 && !(cost(p, q) <= match_gate)) q = -1;
  }
  double ca = 0, pa = 0;
  r.CA_per_gt.assign(std::size_t(P), std::numeric_limits<double>::quiet_NaN());
  r.PA_per_gt = r.CA_per_gt;
  Eigen::MatrixX3d all_pred(0, 3), all_gt(0, 3);
  int joints = 0;
  for (int p = 0; p < P; ++p) {
    const int q = r.gt_to_pred[std::size_t(p)];
    if (q < 0) continue;
    ++r.matched;
    const JointMask& m = mask_of(gt_valid, std::size_t(p));
    const Joints& g = g_valid[std::size_t(p)];
    const Joints x = valid_rows(pred[std::size_t(q)], m), xa = valid_rows(aligned[std::size_t(q)], m);
    const double ca_p = (xa - g).rowwise().norm().sum(),
                 pa_p = (similarity_fitted(x, g, xa) - g).rowwise().norm().sum();
    ca += ca_p;
    pa += pa_p;
    r.CA_per_gt[std::size_t(p)] = ca_p / double(g.rows());
    r.PA_per_gt[std::size_t(p)] = pa_p / double(g.rows());
    all_pred.conservativeResize(all_pred.rows() + g.rows(), 3);
    all_gt.conservativeResize(all_gt.rows() + g.rows(), 3);
    all_pred.bottomRows(g.rows()) = x;
    all_gt.bottomRows(g.rows()) = g;
    joints += int(g.rows());
  }
  r.missed = P - r.matched;
  r.extra = Q - r.matched;
  if (r.matched > 0 && joints > 0) {
    r.CA_MPJPE = ca / joints;
    r.PA_MPJPE = pa / joints;
    r.GA_MPJPE = (similarity_fitted(all_pred, all_gt, align.apply_rows(all_pred)) - all_gt).rowwise().norm().mean();
  }
  return r;
}

namespace {

// The strict pooled precision and the coverage (AssociationMetrics::AIDP_strict, id_coverage).
void strict_association(const ViewIdentities& ids, AssociationMetrics& m) {
  std::vector<const std::map<int, int>*> views;
  for (const auto& [name, v] : ids) views.push_back(&v);
  int visible = 0, found = 0;
  for (const auto* v : views)
    for (const auto& [p, id] : *v) {
      ++visible;
      found += id != -1;
    }
  if (visible > 0) m.id_coverage = double(found) / visible;
  // How many persons carry each predicted id in a view (an id given to two persons is ambiguous).
  auto owners = [](const std::map<int, int>& v, int id) {
    int n = 0;
    for (const auto& [p, i] : v) n += i == id;
    return n;
  };
  int good = 0;
  for (std::size_t a = 0; a < views.size(); ++a)
    for (std::size_t b = a + 1; b < views.size(); ++b)
      for (const auto& [p, ida] : *views[a]) {
        auto it = views[b]->find(p);
        if (ida == -1 || it == views[b]->end() || it->second == -1) continue;
        ++m.pairs;
        good += ida == it->second && owners(*views[a], ida) == 1 && owners(*views[b], ida) == 1;
      }
  if (m.pairs > 0) m.AIDP_strict = 100.0 * good / m.pairs;
}

struct SceneCounts {
  double tp = 0, precision_den = 0, recall_den = 0;
};

// One scene's views (name → gt id → predicted id), MvMHAT's per-frame counts over its view pairs.
SceneCounts mvmhat_counts(const std::vector<std::pair<std::string, const std::map<int, int>*>>& views,
                          const ViewDetections& detections) {
  SceneCounts c;
  auto dets = [&](const std::string& name) {
    auto it = detections.find(name);
    return it == detections.end() ? 0 : it->second;
  };
  for (std::size_t a = 0; a < views.size(); ++a)
    for (std::size_t b = a + 1; b < views.size(); ++b) {
      const std::map<int, int>& A = *views[a].second;
      const std::map<int, int>& B = *views[b].second;
      if (B.empty()) {  // a view without persons: every detection in it is a false link
        c.precision_den += dets(views[b].first);
        continue;
      }
      if (A.empty()) {
        c.precision_den += dets(views[a].first);
        continue;
      }
      // The predicted ids of a view, each kept by its first person only (person ids ascending).
      auto first_owners = [](const std::map<int, int>& v) {
        std::map<int, int> id_to_person;
        for (const auto& [p, id] : v)
          if (id != -1) id_to_person.emplace(id, p);
        return id_to_person;
      };
      const std::map<int, int> fa = first_owners(A), fb = first_owners(B);
      for (const auto& [id, p] : fa) c.precision_den += fb.count(id);
      for (const auto& [p, ida] : A) {
        auto it = B.find(p);
        if (it == B.end()) continue;
        c.recall_den += 1;
        const int idb = it->second;
        if (ida == -1 || ida != idb) continue;
        // The id survives in both views only where this person is its first owner.
        if (fa.at(ida) == p && fb.at(idb) == p) c.tp += 1;
      }
    }
  return c;
}

}  // namespace

Joints procrustes_mean_pose(std::span<const Joints> poses) {
  if (poses.empty()) throw std::invalid_argument("procrustes_mean_pose: no poses");
  const Eigen::Index J = poses[0].rows();
  auto normalised = [](Joints x) {
    x.rowwise() -= x.colwise().mean();
    const double n = x.norm();
    if (n > 0) x /= n;
    return x;
  };
  std::vector<Joints> X;
  for (const Joints& p : poses) {
    if (p.rows() != J)
      throw std::invalid_argument("procrustes_mean_pose: poses have " + std::to_string(J) + " and " +
                                  std::to_string(p.rows()) + " joints");
    X.push_back(normalised(p));
  }
  Joints mean = X[0];
  for (int round = 0; round < 100; ++round) {
    Joints next = Joints::Zero(J, 3);
    for (const Joints& x : X) {
      const geom::UmeyamaResult u = geom::umeyama(x, mean, false);
      next += u.ok ? u.transform.apply_rows(x) : x;
    }
    next = normalised(next);
    const double moved = (next - mean).norm();
    mean = next;
    if (moved < 1e-12) break;
  }
  return mean;
}

double pa_mpjpe_of_pose(const Joints& pose, std::span<const Joints> targets, std::span<const JointMask> valid) {
  if (!valid.empty() && valid.size() != targets.size())
    throw std::invalid_argument("pa_mpjpe_of_pose: " + std::to_string(valid.size()) + " joint masks for " +
                                std::to_string(targets.size()) + " targets");
  double sum = 0;
  Eigen::Index joints = 0;
  for (std::size_t t = 0; t < targets.size(); ++t) {
    const Joints& target = targets[t];
    if (target.rows() != pose.rows())
      throw std::invalid_argument("pa_mpjpe_of_pose: the pose has " + std::to_string(pose.rows()) +
                                  " joints, a target " + std::to_string(target.rows()));
    const JointMask& m = mask_of(valid, t);
    if (!m.empty() && m.size() != std::size_t(target.rows()))
      throw std::invalid_argument("pa_mpjpe_of_pose: a joint mask of " + std::to_string(m.size()) + " flags for " +
                                  std::to_string(target.rows()) + " joints");
    const Joints x = valid_rows(pose, m), g = valid_rows(target, m);
    if (g.rows() < 3) continue;  // too few joints to fit the pose onto
    sum += (similarity_fitted(x, g, x) - g).rowwise().norm().sum();
    joints += g.rows();
  }
  return joints > 0 ? sum / double(joints) : 0.0;
}

AssociationMetrics association_metrics(const ViewIdentities& ids, const ViewDetections& detections) {
  AssociationMetrics m;
  strict_association(ids, m);
  // Views by scene: "<scene>/<view>" → scene, otherwise one scene.
  std::map<std::string, std::vector<std::pair<std::string, const std::map<int, int>*>>> scenes;
  for (const auto& [name, v] : ids) {
    const std::size_t slash = name.rfind('/');
    scenes[slash == std::string::npos ? std::string() : name.substr(0, slash)].emplace_back(name, &v);
  }
  double precision = 0, recall = 0;
  for (const auto& [scene, views] : scenes) {
    if (views.size() < 2) continue;
    const SceneCounts c = mvmhat_counts(views, detections);
    precision += c.precision_den > 0 ? c.tp / c.precision_den : 0.0;
    recall += c.recall_den > 0 ? c.tp / c.recall_den : 0.0;
    ++m.scenes;
  }
  if (m.scenes > 0) {
    m.AIDP = 100.0 * precision / m.scenes;
    m.AIDR = 100.0 * recall / m.scenes;
  }
  return m;
}

void append_scene_identities(ViewIdentities& all, const std::string& scene, int scene_index, const ViewIdentities& ids,
                             ViewDetections* all_detections, const ViewDetections& detections) {
  constexpr int kIds = 1 << 20;
  if (scene_index < 0 || scene_index >= (1 << 10))
    throw std::invalid_argument("append_scene_identities: scene index " + std::to_string(scene_index) +
                                " outside [0, 1024)");
  for (const auto& [view, m] : ids) {
    std::map<int, int>& dst = all[scene + "/" + view];
    for (const auto& [gt, pred] : m) {
      if (gt < 0 || gt >= kIds)
        throw std::invalid_argument("append_scene_identities: " + scene + "/" + view + ": person id " +
                                    std::to_string(gt) + " outside [0, 2^20)");
      dst[scene_index * kIds + gt] = pred;
    }
  }
  if (all_detections)
    for (const auto& [view, n] : detections) (*all_detections)[scene + "/" + view] = n;
}

int count_instances(const Eigen::Matrix<std::uint16_t, Eigen::Dynamic, Eigen::Dynamic>& map) {
  std::set<int> labels;
  for (Eigen::Index k = 0; k < map.size(); ++k)
    if (map.data()[k] > 0) labels.insert(map.data()[k]);
  return int(labels.size());
}

std::map<int, int> identities_from_instances(const Eigen::Matrix<std::uint16_t, Eigen::Dynamic, Eigen::Dynamic>& gt,
                                             const Eigen::Matrix<std::uint16_t, Eigen::Dynamic, Eigen::Dynamic>& pred) {
  if (gt.rows() != pred.rows() || gt.cols() != pred.cols())
    throw std::invalid_argument("identities_from_instances: maps differ in size (" + std::to_string(gt.rows()) + "x" +
                                std::to_string(gt.cols()) + " vs " + std::to_string(pred.rows()) + "x" +
                                std::to_string(pred.cols()) + ")");
  std::map<int, int> gi, pi;  // label → index
  std::vector<int> glabels, plabels;
  for (Eigen::Index k = 0; k < gt.size(); ++k) {
    const int g = gt.data()[k], p = pred.data()[k];
    if (g > 0 && !gi.count(g)) {
      gi[g] = 0;
      glabels.push_back(g);
    }
    if (p > 0 && !pi.count(p)) {
      pi[p] = 0;
      plabels.push_back(p);
    }
  }
  std::sort(glabels.begin(), glabels.end());
  std::sort(plabels.begin(), plabels.end());
  for (std::size_t i = 0; i < glabels.size(); ++i) gi[glabels[i]] = int(i);
  for (std::size_t i = 0; i < plabels.size(); ++i) pi[plabels[i]] = int(i);
  const int G = int(glabels.size()), P = int(plabels.size());
  Eigen::MatrixXd inter = Eigen::MatrixXd::Zero(G, P);
  Eigen::VectorXd ga = Eigen::VectorXd::Zero(G), pa = Eigen::VectorXd::Zero(P);
  for (Eigen::Index k = 0; k < gt.size(); ++k) {
    const int g = gt.data()[k], p = pred.data()[k];
    if (g > 0) ga[gi[g]] += 1;
    if (p > 0) pa[pi[p]] += 1;
    if (g > 0 && p > 0) inter(gi[g], pi[p]) += 1;
  }
  std::map<int, int> out;
  for (int g : glabels) out[g] = -1;
  if (G == 0 || P == 0) return out;
  Eigen::MatrixXd cost(G, P);
  for (int a = 0; a < G; ++a)
    for (int b = 0; b < P; ++b) cost(a, b) = 1.0 - inter(a, b) / (ga[a] + pa[b] - inter(a, b));  // 1 − IoU
  const std::vector<int> m = hungarian(cost);
  for (int a = 0; a < G; ++a)
    if (m[std::size_t(a)] >= 0 && 1.0 - cost(a, m[std::size_t(a)]) >= 0.5)
      out[glabels[std::size_t(a)]] = plabels[std::size_t(m[std::size_t(a)])];
  return out;
}

TokenMetrics token_metrics(std::span<const double> scores, std::span<const std::uint8_t> labels, double threshold) {
  if (scores.size() != labels.size())
    throw std::invalid_argument("token_metrics: " + std::to_string(scores.size()) + " scores but " +
                                std::to_string(labels.size()) + " labels");
  TokenMetrics m;
  m.total = int(scores.size());
  double tp = 0, fp = 0, fn = 0;
  for (std::size_t i = 0; i < scores.size(); ++i) {
    const bool pos = labels[i] != 0, pred = scores[i] > threshold;
    m.positives += pos;
    tp += pred && pos;
    fp += pred && !pos;
    fn += !pred && pos;
  }
  m.precision = tp + fp > 0 ? tp / (tp + fp) : 0;
  m.recall = tp + fn > 0 ? tp / (tp + fn) : 0;
  m.F1 = m.precision + m.recall > 0 ? 2 * m.precision * m.recall / (m.precision + m.recall) : 0;
  // Average precision: thresholds at each distinct score, descending; AP = Σ_n (R_n − R_{n−1}) P_n.
  if (m.positives > 0) {
    std::vector<std::size_t> order(scores.size());
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return scores[a] > scores[b]; });
    double ctp = 0, cfp = 0, prev_recall = 0, ap = 0;
    for (std::size_t k = 0; k < order.size(); ++k) {
      (labels[order[k]] ? ctp : cfp) += 1;
      if (k + 1 < order.size() && scores[order[k + 1]] == scores[order[k]]) continue;  // same threshold
      const double recall = ctp / m.positives, precision = ctp / (ctp + cfp);
      ap += (recall - prev_recall) * precision;
      prev_recall = recall;
    }
    m.PR_AUC = ap;
  }
  return m;
}

PrCurve pr_curve(std::span<const double> scores, std::span<const std::uint8_t> labels, std::size_t max_points) {
  if (scores.size() != labels.size())
    throw std::invalid_argument("pr_curve: " + std::to_string(scores.size()) + " scores but " +
                                std::to_string(labels.size()) + " labels");
  max_points = std::max<std::size_t>(max_points, 2);
  double positives = 0;
  for (std::uint8_t l : labels) positives += l != 0;
  PrCurve all;
  if (positives == 0) return all;
  std::vector<std::size_t> order(scores.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return scores[a] > scores[b]; });
  double tp = 0, fp = 0;
  for (std::size_t k = 0; k < order.size(); ++k) {
    (labels[order[k]] ? tp : fp) += 1;
    if (k + 1 < order.size() && scores[order[k + 1]] == scores[order[k]]) continue;  // same threshold
    all.recall.push_back(tp / positives);
    all.precision.push_back(tp / (tp + fp));
    all.threshold.push_back(scores[order[k]]);
  }
  const std::size_t n = all.recall.size();
  if (n <= max_points) return all;
  PrCurve r;
  for (std::size_t i = 0; i < max_points; ++i) {
    const std::size_t k = (i * (n - 1) + (max_points - 1) / 2) / (max_points - 1);
    r.recall.push_back(all.recall[k]);
    r.precision.push_back(all.precision[k]);
    r.threshold.push_back(all.threshold[k]);
  }
  return r;
}

}  // namespace mvhr::eval
