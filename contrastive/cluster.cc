#include "contrastive/cluster.h"

#include <algorithm>
#include <numeric>
#include <stdexcept>

namespace mvhr::contrastive {

std::vector<std::int32_t> cluster_embeddings(const Eigen::MatrixXf& e, const Eigen::MatrixX3f& x,
                                             const Eigen::VectorXf& w, const ClusterOptions& o) {
  const Eigen::Index N = e.rows();
  if (x.rows() != N || w.size() != N)
    throw std::invalid_argument("cluster_embeddings: embeddings, positions and weights need the same count");
  std::vector<std::int32_t> label(std::size_t(N), -1);  // −1: not yet decided
  std::vector<Eigen::Index> order(static_cast<std::size_t>(N));
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](Eigen::Index a, Eigen::Index b) { return w[a] > w[b]; });
  const float r2 = float(o.link_radius * o.link_radius);
  std::int32_t next = 1;
  for (Eigen::Index seed : order) {
    if (label[std::size_t(seed)] != -1) continue;
    Eigen::VectorXf proto = e.row(seed).transpose();
    std::vector<Eigen::Index> members;
    for (int it = 0; it < o.iterations; ++it) {
      members.clear();
      Eigen::VectorXf sum = Eigen::VectorXf::Zero(e.cols());
      for (Eigen::Index i = 0; i < N; ++i)
        if (label[std::size_t(i)] == -1 && e.row(i).dot(proto) > o.similarity) {
          members.push_back(i);
          sum += w[i] * e.row(i).transpose();
        }
      if (members.empty() || sum.norm() == 0) break;
      proto = sum.normalized();
    }
    // Keep the members spatially connected to the seed (breadth-first over steps < link_radius).
    std::vector<char> reached(static_cast<std::size_t>(N), 0);
    std::vector<Eigen::Index> queue = {seed}, component;
    reached[std::size_t(seed)] = 1;
    while (!queue.empty()) {
      const Eigen::Index i = queue.back();
      queue.pop_back();
      component.push_back(i);
      for (Eigen::Index j : members)
        if (!reached[std::size_t(j)] && (x.row(i) - x.row(j)).squaredNorm() < r2) {
          reached[std::size_t(j)] = 1;
          queue.push_back(j);
        }
    }
    double weight = 0;
    for (Eigen::Index i : component) weight += w[i];
    const std::int32_t id = weight >= o.min_weight ? next++ : 0;
    for (Eigen::Index i : component) label[std::size_t(i)] = id;
  }
  return label;
}

std::vector<std::int32_t> merge_stacked_clusters(const std::vector<std::int32_t>& labels, const Eigen::MatrixX3f& x,
                                                 const Eigen::VectorXf& w, const Eigen::Vector3d& up_in,
                                                 double radius) {
  const Eigen::Index N = x.rows();
  if (Eigen::Index(labels.size()) != N || w.size() != N)
    throw std::invalid_argument("merge_stacked_clusters: labels, positions and weights need the same count");
  if (!(radius > 0)) return labels;
  if (!(up_in.norm() > 0) || !up_in.allFinite())
    throw std::invalid_argument("merge_stacked_clusters: the up direction must be finite and non-zero");
  const Eigen::Vector3d up = up_in.normalized();
  int P = 0;
  for (std::int32_t l : labels) {
    if (l < 0) throw std::invalid_argument("merge_stacked_clusters: labels must be ≥ 0");
    P = std::max(P, int(l));
  }
  std::vector<Eigen::Vector3d> centre(std::size_t(P) + 1, Eigen::Vector3d::Zero());
  std::vector<double> mass(std::size_t(P) + 1, 0);
  std::vector<char> present(std::size_t(P) + 1, 0);
  for (Eigen::Index i = 0; i < N; ++i) {
    const std::size_t l = std::size_t(labels[std::size_t(i)]);
    if (l == 0) continue;
    centre[l] += double(w[i]) * x.row(i).transpose().cast<double>();
    mass[l] += double(w[i]);
    present[l] = 1;
  }
  // Union–find over the clusters present; the root of a set is its lowest label.
  std::vector<int> parent(std::size_t(P) + 1);
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int a) {
    while (parent[std::size_t(a)] != a) a = parent[std::size_t(a)] = parent[std::size_t(parent[std::size_t(a)])];
    return a;
  };
  for (int a = 1; a <= P; ++a) {
    if (!(mass[std::size_t(a)] > 0)) continue;
    const Eigen::Vector3d ca = centre[std::size_t(a)] / mass[std::size_t(a)];
    for (int b = a + 1; b <= P; ++b) {
      if (!(mass[std::size_t(b)] > 0)) continue;
      const Eigen::Vector3d d = centre[std::size_t(b)] / mass[std::size_t(b)] - ca;
      if ((d - d.dot(up) * up).norm() >= radius) continue;
      const int ra = find(a), rb = find(b);
      parent[std::size_t(std::max(ra, rb))] = std::min(ra, rb);
    }
  }
  std::vector<std::int32_t> renumber(std::size_t(P) + 1, 0);
  std::int32_t next = 1;
  for (int a = 1; a <= P; ++a)
    if (present[std::size_t(a)] && find(a) == a) renumber[std::size_t(a)] = next++;
  std::vector<std::int32_t> out(labels.size(), 0);
  for (std::size_t i = 0; i < labels.size(); ++i)
    if (labels[i] > 0) out[i] = renumber[std::size_t(find(int(labels[i])))];
  return out;
}

Eigen::Vector3d up_from_cameras(const std::vector<Eigen::Matrix3d>& rotations) {
  if (rotations.empty()) throw std::invalid_argument("up_from_cameras: no cameras");
  Eigen::Vector3d up = Eigen::Vector3d::Zero();
  for (const Eigen::Matrix3d& R : rotations) up -= R.row(1).transpose();  // Rᵀ e_y is R's second row
  up /= double(rotations.size());
  if (!(up.norm() >= kMinUpAgreement))
    throw std::invalid_argument(
        "up_from_cameras: the cameras do not agree on an up direction (their mean upright "
        "vector has length " +
        std::to_string(up.norm()) + ", below " + std::to_string(kMinUpAgreement) +
        "; e.g. cameras looking straight down)");
  return up.normalized();
}

}  // namespace mvhr::contrastive
