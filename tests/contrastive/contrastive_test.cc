// contrastive/: the prototype loss against a slow reference written plainly and the gradient checker; clustering
// on separated and touching blobs.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <map>
#include <random>
#include <set>

#include "autodiff/gradcheck.h"
#include "contrastive/cluster.h"
#include "contrastive/prototype_loss.h"

namespace mvhr::contrastive {
namespace {

// L = mean over labelled samples of −log softmax_k(ê·û_k/τ)[y], plain loops in double.
double slow_loss(const ad::Tensord& e, const std::vector<std::int32_t>& y, double tau) {
  const ad::Index N = e.rows(), D = e.cols();
  std::vector<std::vector<double>> en(static_cast<std::size_t>(N), std::vector<double>(static_cast<std::size_t>(D)));
  for (ad::Index i = 0; i < N; ++i) {
    double n = 0;
    for (ad::Index d = 0; d < D; ++d) n += e[i * D + d] * e[i * D + d];
    for (ad::Index d = 0; d < D; ++d) en[std::size_t(i)][std::size_t(d)] = e[i * D + d] / std::sqrt(n);
  }
  std::vector<int> classes;
  for (int l : y)
    if (l > 0 && std::find(classes.begin(), classes.end(), l) == classes.end()) classes.push_back(l);
  std::sort(classes.begin(), classes.end());
  std::vector<std::vector<double>> u(classes.size(), std::vector<double>(static_cast<std::size_t>(D), 0.0));
  for (std::size_t k = 0; k < classes.size(); ++k) {
    int cnt = 0;
    for (ad::Index i = 0; i < N; ++i)
      if (y[std::size_t(i)] == classes[k]) {
        ++cnt;
        for (ad::Index d = 0; d < D; ++d) u[k][std::size_t(d)] += en[std::size_t(i)][std::size_t(d)];
      }
    double n = 0;
    for (double& x : u[k]) x /= cnt, n += x * x;
    for (double& x : u[k]) x /= std::sqrt(n);
  }
  double total = 0;
  int m = 0;
  for (ad::Index i = 0; i < N; ++i) {
    if (y[std::size_t(i)] <= 0) continue;
    std::vector<double> logit(classes.size());
    double mx = -1e300;
    for (std::size_t k = 0; k < classes.size(); ++k) {
      double s = 0;
      for (ad::Index d = 0; d < D; ++d) s += en[std::size_t(i)][std::size_t(d)] * u[k][std::size_t(d)];
      logit[k] = s / tau;
      mx = std::max(mx, logit[k]);
    }
    double z = 0;
    for (double l : logit) z += std::exp(l - mx);
    const std::size_t target =
        std::size_t(std::find(classes.begin(), classes.end(), y[std::size_t(i)]) - classes.begin());
    total += -(logit[target] - mx - std::log(z));
    ++m;
  }
  return total / m;
}

TEST(PrototypeLoss, MatchesTheSlowReferenceAndIgnoresBackground) {
  const ad::Tensord e = ad::random_tensor(ad::Shape{12, 5}, 3);
  const std::vector<std::int32_t> y = {1, 2, 3, 1, 0, 2, 3, 3, -1, 1, 2, 7};
  ad::Taped tape;
  const ad::Vard l = prototype_contrastive_loss(tape.constant(e), y, 0.1);
  ASSERT_TRUE(l.valid());
  EXPECT_NEAR(l.item(), slow_loss(e, y, 0.1), 1e-12);
  // One class only: nothing to contrast.
  EXPECT_FALSE(prototype_contrastive_loss(tape.constant(e), std::vector<std::int32_t>(12, 4), 0.1).valid());
  EXPECT_THROW(prototype_contrastive_loss(tape.constant(e), std::vector<std::int32_t>(3, 1), 0.1),
               std::invalid_argument);
}

TEST(PrototypeLoss, GradientsFlowIntoSamplesAndPrototypes) {
  const std::vector<std::int32_t> y = {1, 2, 2, 1, 3, 0, 3};
  const auto fn = [&](ad::Taped&, std::span<const ad::Vard> in) { return prototype_contrastive_loss(in[0], y, 0.5); };
  const ad::GradCheckResult r = ad::check_gradients(fn, {ad::random_tensor(ad::Shape{7, 4}, 9)});
  EXPECT_TRUE(r.ok) << r.report;
  EXPECT_EQ(r.checked, 28);
}

// Blobs: points around centres, embeddings around per-blob directions.
struct Blobs {
  Eigen::MatrixXf e;
  Eigen::MatrixX3f x;
  Eigen::VectorXf w;
  std::vector<int> truth;
};

Blobs make_blobs(const std::vector<Eigen::Vector3f>& centres, const std::vector<Eigen::VectorXf>& dirs, int per,
                 float spread, float noise) {
  std::mt19937 rng(4);
  std::normal_distribution<float> n(0, 1);
  Blobs b;
  const int N = int(centres.size()) * per;
  b.e.resize(N, dirs[0].size());
  b.x.resize(N, 3);
  b.w = Eigen::VectorXf::Ones(N);
  for (int k = 0; k < N; ++k) {
    const int c = k / per;
    for (int a = 0; a < 3; ++a) b.x(k, a) = centres[std::size_t(c)][a] + spread * n(rng);
    Eigen::VectorXf d = dirs[std::size_t(c)];
    for (int a = 0; a < d.size(); ++a) d[a] += noise * n(rng);
    b.e.row(k) = d.normalized().transpose();
    b.truth.push_back(c);
  }
  return b;
}

TEST(Cluster, SeparatedBlobsGiveOneClusterEach) {
  Eigen::VectorXf d0 = Eigen::VectorXf::Zero(4), d1 = d0, d2 = d0;
  d0[0] = 1, d1[1] = 1, d2[2] = 1;
  const Blobs b = make_blobs({{0, 0, 0}, {1, 0, 0}, {0, 0, 1}}, {d0, d1, d2}, 40, 0.01f, 0.1f);
  ClusterOptions o;
  o.link_radius = 0.05;
  const std::vector<std::int32_t> l = cluster_embeddings(b.e, b.x, b.w, o);
  std::map<int, std::set<int>> by_truth;
  for (std::size_t k = 0; k < l.size(); ++k) {
    EXPECT_GT(l[k], 0);
    by_truth[b.truth[k]].insert(l[k]);
  }
  std::set<int> used;
  for (const auto& [t, ids] : by_truth) {
    EXPECT_EQ(ids.size(), 1u) << "blob " << t << " split";
    used.insert(*ids.begin());
  }
  EXPECT_EQ(used.size(), 3u);
}

TEST(Cluster, TouchingBlobsSeparateByEmbeddingAndFarBlobsBySpace) {
  Eigen::VectorXf d0 = Eigen::VectorXf::Zero(4), d1 = d0;
  d0[0] = 1, d1[1] = 1;
  // Blobs 0 and 1 touch in space but differ in embedding; blob 2 shares blob 0's embedding but is far away.
  const Blobs b = make_blobs({{0, 0, 0}, {0.03f, 0, 0}, {2, 0, 0}}, {d0, d1, d0}, 40, 0.01f, 0.1f);
  ClusterOptions o;
  o.link_radius = 0.05;
  const std::vector<std::int32_t> l = cluster_embeddings(b.e, b.x, b.w, o);
  std::map<int, std::set<int>> by_truth;
  for (std::size_t k = 0; k < l.size(); ++k) by_truth[b.truth[k]].insert(l[k]);
  for (const auto& [t, ids] : by_truth) EXPECT_EQ(ids.size(), 1u) << "blob " << t;
  EXPECT_NE(*by_truth[0].begin(), *by_truth[1].begin());
  EXPECT_NE(*by_truth[0].begin(), *by_truth[2].begin()) << "the connectivity check keeps far blobs apart";
  // A cluster below the minimum weight is dropped.
  o.min_weight = 100;
  for (std::int32_t v : cluster_embeddings(b.e, b.x, b.w, o)) EXPECT_EQ(v, 0);
}

// Tokens of labelled clusters around given centres (unit weights unless given).
struct Labelled {
  Eigen::MatrixX3f x;
  Eigen::VectorXf w;
  std::vector<std::int32_t> labels;
};
Labelled labelled(const std::vector<std::pair<std::int32_t, Eigen::Vector3f>>& clusters, int per) {
  std::mt19937 rng(5);
  std::normal_distribution<float> n(0, 0.005f);
  Labelled L;
  L.x.resize(Eigen::Index(clusters.size()) * per, 3);
  L.w = Eigen::VectorXf::Ones(L.x.rows());
  for (std::size_t c = 0; c < clusters.size(); ++c)
    for (int k = 0; k < per; ++k) {
      const Eigen::Index i = Eigen::Index(c) * per + k;
      for (int a = 0; a < 3; ++a) L.x(i, a) = clusters[c].second[a] + n(rng);
      L.labels.push_back(clusters[c].first);
    }
  return L;
}

TEST(MergeStackedClusters, MergesClustersAboveOneAnotherAndRenumbers) {
  const Eigen::Vector3d up(0, 2, 0);  // any length
  // Labels with gaps: 2 (a torso), 5 (its legs, under it), 7 (a second person beside it), 0 (no cluster).
  const Labelled L = labelled({{2, {0, 1, 0}}, {5, {0.02f, 0.3f, 0.01f}}, {7, {0.5f, 1, 0}}, {0, {0, 0.6f, 0}}}, 10);
  const std::vector<std::int32_t> m = merge_stacked_clusters(L.labels, L.x, L.w, up, 0.05);
  for (int k = 0; k < 10; ++k) {
    EXPECT_EQ(m[std::size_t(k)], 1) << "torso";
    EXPECT_EQ(m[std::size_t(10 + k)], 1) << "legs, merged into the torso";
    EXPECT_EQ(m[std::size_t(20 + k)], 2) << "the other person";
    EXPECT_EQ(m[std::size_t(30 + k)], 0) << "no cluster stays none";
  }
  // Across another up direction (z) the legs are 0.7 away: nothing merges, the labels are only renumbered.
  const std::vector<std::int32_t> side = merge_stacked_clusters(L.labels, L.x, L.w, {0, 0, 1}, 0.05);
  for (int k = 0; k < 10; ++k)
    EXPECT_EQ(std::vector<std::int32_t>({side[std::size_t(k)], side[std::size_t(10 + k)], side[std::size_t(20 + k)]}),
              std::vector<std::int32_t>({1, 2, 3}));
  // A radius of 0 changes nothing.
  EXPECT_EQ(merge_stacked_clusters(L.labels, L.x, L.w, up, 0), L.labels);
}

TEST(MergeStackedClusters, MergesTransitivelyByWeightedCentroids) {
  // 1–2 and 2–3 are 0.04 apart across up (y), 1–3 are 0.08 apart: all three become one.
  Labelled L = labelled({{1, {0, 1, 0}}, {2, {0.04f, 0.5f, 0}}, {3, {0.08f, 0.2f, 0}}}, 8);
  std::vector<std::int32_t> m = merge_stacked_clusters(L.labels, L.x, L.w, {0, 1, 0}, 0.05);
  for (std::int32_t v : m) EXPECT_EQ(v, 1);
  // A heavy token of cluster 2 far to the side moves its weighted centroid out of reach of both.
  L.x.row(8) << 1.0f, 0.5f, 0;
  L.w[8] = 100;
  m = merge_stacked_clusters(L.labels, L.x, L.w, {0, 1, 0}, 0.05);
  EXPECT_EQ(m[0], 1);
  EXPECT_EQ(m[8], 2);
  EXPECT_EQ(m[16], 3) << "1 and 3 are 0.08 apart";
}

TEST(MergeStackedClusters, BadInputsAreErrors) {
  const Labelled L = labelled({{1, {0, 0, 0}}}, 3);
  EXPECT_THROW(merge_stacked_clusters({1, 1}, L.x, L.w, {0, 1, 0}, 0.05), std::invalid_argument);
  EXPECT_THROW(merge_stacked_clusters(L.labels, L.x, L.w, {0, 0, 0}, 0.05), std::invalid_argument);
  EXPECT_THROW(merge_stacked_clusters({1, -1, 1}, L.x, L.w, {0, 1, 0}, 0.05), std::invalid_argument);
}

// Cameras on a ring around the origin at some height, looking at it (so pitched), image y down.
TEST(UpFromCameras, TheMeanUprightDirectionOfARingOfCameras) {
  const Eigen::Vector3d u = Eigen::Vector3d(0.3, -1, 0.2).normalized();
  const Eigen::Vector3d a = u.unitOrthogonal(), b = u.cross(a);
  std::vector<Eigen::Matrix3d> rotations;
  for (int k = 0; k < 6; ++k) {
    const double phi = 2 * M_PI * k / 6;
    const Eigen::Vector3d centre = 4 * (std::cos(phi) * a + std::sin(phi) * b) + 1.5 * u;
    const Eigen::Vector3d z = (-centre).normalized(), x = z.cross(u).normalized(), y = z.cross(x);
    Eigen::Matrix3d R;
    R.row(0) = x.transpose(), R.row(1) = y.transpose(), R.row(2) = z.transpose();
    rotations.push_back(R);
    EXPECT_GT(-y.dot(u), 0.9) << "camera " << k << " is held upright, pitched down";
  }
  EXPECT_LT((up_from_cameras(rotations) - u).norm(), 1e-9);
  EXPECT_THROW(up_from_cameras({}), std::invalid_argument);
  // Cameras looking straight down from a ring, image tops pointing outwards: no agreed up direction.
  std::vector<Eigen::Matrix3d> down;
  for (int k = 0; k < 4; ++k) {
    const double phi = 2 * M_PI * k / 4;
    const Eigen::Vector3d z = -u, y = -(std::cos(phi) * a + std::sin(phi) * b), x = y.cross(z);
    Eigen::Matrix3d R;
    R.row(0) = x.transpose(), R.row(1) = y.transpose(), R.row(2) = z.transpose();
    down.push_back(R);
  }
  try {
    up_from_cameras(down);
    ADD_FAILURE() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(std::string(e.what()), ::testing::HasSubstr("do not agree"));
  }
}

}  // namespace
}  // namespace mvhr::contrastive
