// fusion/: lifting against the camera model, soft aggregation and the neighbour graph against slow O(N²)
// references written plainly here, and the GaussianHead's outputs (shapes, identity start, gradients).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <omp.h>

#include <Eigen/Geometry>
#include <numeric>
#include <random>

#include "autodiff/gradcheck.h"
#include "autodiff/ops_reduce.h"
#include "autodiff/ops_shape.h"
#include "fusion/aggregate.h"
#include "fusion/gaussian_head.h"
#include "fusion/lift.h"

namespace mvhr::fusion {
namespace {

geom::Camera camera(int W, int H) {
  geom::Camera c;
  c.name = "cam";
  c.width = W;
  c.height = H;
  c.fx = c.fy = 1.1 * W;
  c.cx = 0.5 * W + 0.3;
  c.cy = 0.5 * H - 0.2;
  c.R = Eigen::AngleAxisd(0.3, Eigen::Vector3d(0.2, 1, -0.1).normalized()).toRotationMatrix();
  c.t = Eigen::Vector3d(0.2, -0.1, 0.5);
  return c;
}

TEST(Lift, UnprojectsFeaturePixelsAtTheirImagePoints) {
  const geom::Camera cam = camera(32, 24);
  const int w = 8, h = 6;
  std::vector<float> depth(w * h), conf(w * h, 0.9f), image(32 * 24 * 3);
  for (int k = 0; k < w * h; ++k) depth[std::size_t(k)] = 2.0f + 0.01f * float(k);
  for (std::size_t k = 0; k < image.size(); ++k) image[k] = float(k % 97) / 97.f;
  conf[5] = 0.01f;   // below min_confidence
  depth[7] = -1.0f;  // invalid
  RowMatrixXf feat(w * h, 2);
  for (int k = 0; k < w * h; ++k) feat.row(k) << float(k), -float(k);
  ViewInput v{cam, w, h, depth, conf, &feat, image};
  const LiftedPoints P = lift(std::span<const ViewInput>(&v, 1), 0.05f);
  ASSERT_EQ(P.size(), w * h - 2);
  ASSERT_EQ(P.f.cols(), 5);
  for (Eigen::Index n = 0; n < P.size(); ++n) {
    const int q = P.pixel[std::size_t(n)], i = q / w, j = q % w;
    // Projecting the point back lands on ((j + 0.5)·W/w, (i + 0.5)·H/h) at depth Z.
    const auto uv = cam.project(P.x.row(n).transpose().cast<double>());
    ASSERT_TRUE(uv.has_value());
    EXPECT_NEAR(uv->x(), (j + 0.5) * 4, 1e-3);
    EXPECT_NEAR(uv->y(), (i + 0.5) * 4, 1e-3);
    EXPECT_NEAR(cam.to_camera(P.x.row(n).transpose().cast<double>()).z(), depth[std::size_t(q)], 1e-5);
    EXPECT_EQ(P.f(n, 0), float(q));
    // The feature pixel's image point (4j + 2, 4i + 2) lies between pixel centres: the bilinear mean of four.
    const int r0 = 4 * i + 1, c0 = 4 * j + 1;
    for (int ch = 0; ch < 3; ++ch) {
      const auto px = [&](int r, int c) { return image[(std::size_t(r) * 32 + std::size_t(c)) * 3 + std::size_t(ch)]; };
      const float expect = 0.25f * (px(r0, c0) + px(r0, c0 + 1) + px(r0 + 1, c0) + px(r0 + 1, c0 + 1));
      EXPECT_NEAR(P.f(n, 2 + ch), expect, 1e-6);
    }
  }
  std::vector<float> short_depth(5);
  ViewInput bad{cam, w, h, short_depth, conf, &feat, image};
  EXPECT_THROW(lift(std::span<const ViewInput>(&bad, 1)), std::invalid_argument);
}

// Random clustered points in the unit cube.
LiftedPoints random_points(int n, std::uint64_t seed) {
  std::mt19937 rng{static_cast<unsigned>(seed)};
  std::uniform_real_distribution<float> U(0, 1);
  std::normal_distribution<float> G(0, 0.03f);
  LiftedPoints P;
  P.x.resize(n, 3);
  P.f.resize(n, 4);
  P.c.resize(n);
  for (int k = 0; k < n; ++k) {
    const int cluster = k % 5;
    P.x.row(k) << 0.2f * float(cluster) + G(rng), 0.5f + G(rng), 0.3f * float(cluster % 2) + G(rng);
    P.f.row(k) << U(rng), U(rng), float(cluster), 1.f;
    P.c[k] = 0.2f + 0.8f * U(rng);
  }
  return P;
}

// aggregate against seeds found by brute force and every point weighed against every seed.
void expect_aggregate_matches_reference(int n) {
  const LiftedPoints P = random_points(n, 1);
  AggregateOptions o;
  o.sigma = 0.02;
  o.min_weight = 0.5;
  AggregateStats st;
  const TokenSet T = aggregate(P, o, &st);
  EXPECT_EQ(st.points, n);
  EXPECT_EQ(st.tokens + st.dropped, st.seeds);
  EXPECT_GT(st.tokens, 20);
  EXPECT_GT(st.dropped, 0) << "the threshold was not exercised";
  // Reference: seeds from cells by brute force, then every point against every seed.
  std::map<std::tuple<long, long, long>, std::vector<int>> cells;
  for (int k = 0; k < n; ++k)
    cells[{long(std::floor(P.x(k, 0) / o.sigma)), long(std::floor(P.x(k, 1) / o.sigma)),
           long(std::floor(P.x(k, 2) / o.sigma))}]
        .push_back(k);
  Eigen::Index t = 0;
  for (const auto& [key, members] : cells) {
    Eigen::Vector3d s = Eigen::Vector3d::Zero();
    double cs = 0;
    for (int j : members) s += P.c[j] * P.x.row(j).transpose().cast<double>(), cs += P.c[j];
    s /= cs;
    const double ci = cs / double(members.size());
    double W = 0;
    Eigen::Vector3d p = Eigen::Vector3d::Zero();
    Eigen::Vector4d f = Eigen::Vector4d::Zero();
    for (int j = 0; j < n; ++j) {
      const Eigen::Vector3d x = P.x.row(j).transpose().cast<double>();
      const double d2 = (x - s).squaredNorm();
      if (d2 > 9 * o.sigma * o.sigma) continue;
      const double w = ci * P.c[j] * std::exp(-d2 / (2 * o.sigma * o.sigma));
      W += w, p += w * x, f += w * P.f.row(j).transpose().cast<double>();
    }
    if (W < o.min_weight) continue;
    ASSERT_LT(t, T.size());
    EXPECT_NEAR(T.weight[t], W, 1e-4 * W);
    for (int a = 0; a < 3; ++a) EXPECT_NEAR(T.p(t, a), p[a] / W, 1e-5);
    for (int a = 0; a < 4; ++a) EXPECT_NEAR(T.f(t, a), f[a] / W, 1e-5);
    EXPECT_NEAR(T.c[t], ci, 1e-6);
    ++t;
  }
  EXPECT_EQ(t, T.size());
}

TEST(Aggregate, MatchesASlowReference) { expect_aggregate_matches_reference(600); }

// Enough seeds (> 256) that the seeds are weighed on several threads.
TEST(Aggregate, MatchesASlowReferenceOnSeveralThreads) {
  omp_set_num_threads(2);
  expect_aggregate_matches_reference(5000);
}

// Every seed's sums run in a fixed order whatever the threads: the tokens are the same to the bit.
TEST(Aggregate, TheSameTokensOnOneAndTwoThreads) {
  const LiftedPoints P = random_points(5000, 3);
  AggregateOptions o;
  omp_set_num_threads(1);
  const TokenSet a = aggregate(P, o);
  omp_set_num_threads(2);
  const TokenSet b = aggregate(P, o);
  ASSERT_GT(a.size(), 256);
  EXPECT_TRUE(a.p == b.p);
  EXPECT_TRUE(a.f == b.f);
  EXPECT_TRUE(a.c == b.c);
  EXPECT_TRUE(a.weight == b.weight);
}

TEST(Aggregate, NeighbourPairsMatchBruteForce) {
  const LiftedPoints P = random_points(400, 2);
  const double r = 0.025;
  const auto pairs = neighbour_pairs(P.x, r);
  std::vector<std::pair<std::int32_t, std::int32_t>> ref;
  for (int i = 0; i < 400; ++i)
    for (int j = i + 1; j < 400; ++j)
      if ((P.x.row(i) - P.x.row(j)).squaredNorm() < r * r) ref.emplace_back(i, j);
  EXPECT_GT(ref.size(), 50u);
  EXPECT_EQ(pairs, ref);
}

// merge_tokens against the greedy pass written plainly: heaviest first, each token joins the nearest kept token
// (brute force over all of them) within the radius, else it is kept.
TEST(MergeTokens, MatchesASlowReference) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0.f, 0.2f), w(0.3f, 3.f);
  const int n = 900;
  TokenSet t;
  t.p.resize(n, 3);
  t.f.resize(n, 2);
  t.c.resize(n);
  t.weight.resize(n);
  for (int i = 0; i < n; ++i) {
    t.p.row(i) << u(rng), u(rng), u(rng);
    t.f.row(i) << u(rng), w(rng);
    t.c[i] = u(rng);
    t.weight[i] = w(rng);
  }
  t.weight[7] = t.weight[3];  // a tie: the earlier token goes first
  const double r = 0.02;
  const TokenSet m = merge_tokens(t, r);
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return t.weight[a] > t.weight[b]; });
  std::vector<int> owner(n, -1), kept;
  for (int i : order) {
    int best = -1;
    double bd = r * r;
    for (int j : kept) {
      const double d = (t.p.row(i) - t.p.row(j)).cast<double>().squaredNorm();
      if (d < bd) best = j, bd = d;
    }
    owner[i] = best >= 0 ? best : i;
    if (best < 0) kept.push_back(i);
  }
  std::sort(kept.begin(), kept.end());
  ASSERT_EQ(m.size(), Eigen::Index(kept.size()));
  EXPECT_LT(m.size(), n / 2) << "the radius merged too little to test anything";
  EXPECT_GT(m.size(), 20);
  double total = 0, merged_total = 0;
  for (int i = 0; i < n; ++i) total += t.weight[i];
  for (std::size_t k = 0; k < kept.size(); ++k) {
    double W = 0, C = 0;
    Eigen::Vector3d P = Eigen::Vector3d::Zero();
    Eigen::Vector2d Fv = Eigen::Vector2d::Zero();
    for (int i = 0; i < n; ++i) {
      if (owner[i] != kept[k]) continue;
      W += t.weight[i], C += t.weight[i] * t.c[i];
      P += t.weight[i] * t.p.row(i).transpose().cast<double>();
      Fv += t.weight[i] * t.f.row(i).transpose().cast<double>();
    }
    const Eigen::Index s = Eigen::Index(k);
    EXPECT_NEAR(m.weight[s], W, 1e-5 * W);
    EXPECT_NEAR(m.c[s], C / W, 1e-6);
    for (int a = 0; a < 3; ++a) EXPECT_NEAR(m.p(s, a), P[a] / W, 1e-6);
    for (int a = 0; a < 2; ++a) EXPECT_NEAR(m.f(s, a), Fv[a] / W, 1e-6);
    merged_total += m.weight[s];
  }
  EXPECT_NEAR(merged_total, total, 1e-5 * total);
  EXPECT_THROW(merge_tokens(t, 0), std::invalid_argument);
}

// One noisy plane seen again and again (each view its own depth noise): without merging the tokens grow with
// the views as the noise thickens the surface; merged within σ they converge to the surface's own count.
TEST(MergeTokens, TokensConvergeAsViewsOfOneSurfaceAreAdded) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(0.f, 0.4f);
  std::normal_distribution<float> noise(0.f, 0.015f);
  auto points = [&](int views) {
    rng.seed(11);
    const int per = 1500;
    LiftedPoints P;
    P.x.resize(views * per, 3);
    P.f = RowMatrixXf::Zero(views * per, 1);
    P.c = Eigen::VectorXf::Constant(views * per, 0.9f);
    for (int v = 0; v < views; ++v)
      for (int k = 0; k < per; ++k) P.x.row(v * per + k) << u(rng), u(rng), 1.f + noise(rng);
    return P;
  };
  AggregateOptions plain, merged;
  merged.merge_radius = 1.0;
  auto count = [&](int views, const AggregateOptions& o) { return double(aggregate(points(views), o).size()); };
  const double p8 = count(8, plain), p32 = count(32, plain), m8 = count(8, merged), m32 = count(32, merged);
  EXPECT_GT(p32 / p8, 1.1) << p8 << " → " << p32 << " tokens: the test no longer thickens the surface";
  EXPECT_LT(m32 / m8, 1.05) << m8 << " → " << m32 << " merged tokens";
  EXPECT_LT(m32, 0.5 * p32);
  AggregateStats st;
  const TokenSet t = aggregate(points(8), merged, &st);
  EXPECT_EQ(st.tokens, t.size());
  EXPECT_EQ(st.tokens + st.merged + st.dropped, st.seeds);
}

TEST(GaussianHead, StartsAtIdentityRotationTokenColourAndSigmaScale) {
  ad::ParameterStore<double> store;
  GaussianHeadOptions o;
  o.hidden = {8};
  o.sh_degree = 1;
  const double sigma = 0.05;
  GaussianHead<double> head(store, "g", 5, o, sigma, 3);
  // Zero the last layer: the outputs are then exactly the offsets the head adds.
  for (ad::Parameter<double>* p : store.with_prefix("g.mlp.layers.1")) p->value.fill(0);
  ad::Taped tape;
  ad::Tensord f = ad::random_tensor(ad::Shape{4, 5}, 1, 0, 1), x = ad::random_tensor(ad::Shape{4, 3}, 2);
  const GaussianParams<double> g = head.forward(tape, tape.constant(f), tape.constant(x));
  EXPECT_EQ(g.sh.shape(), (ad::Shape{4, 4, 3}));
  EXPECT_EQ(g.quats.shape(), (ad::Shape{4, 4}));
  for (int n = 0; n < 4; ++n) {
    EXPECT_EQ(g.quats.value()[n * 4], 1.0);
    EXPECT_EQ(g.quats.value()[n * 4 + 1], 0.0);
    for (int a = 0; a < 3; ++a) EXPECT_NEAR(g.log_scales.value()[n * 3 + a], std::log(sigma), 1e-12);
    for (int c = 0; c < 3; ++c) {
      // colour = max(0, 0.5 + C0·SH_0) equals the token colour (the last 3 feature columns).
      EXPECT_NEAR(0.5 + 0.28209479177387814 * g.sh.value()[n * 12 + c], f[n * 5 + 2 + c], 1e-12);
      EXPECT_EQ(g.sh.value()[n * 12 + 3 + c], 0.0);
    }
    EXPECT_NEAR(g.alpha.value()[n], 1 / (1 + std::exp(-1.0)), 1e-12);
    EXPECT_EQ(g.human.value()[n], 0.5);
    for (int a = 0; a < 3; ++a) EXPECT_EQ(g.means.value()[n * 3 + a], x[n * 3 + a]);
  }
  EXPECT_THROW(head.forward(tape, tape.constant(x), tape.constant(x)), std::invalid_argument);
}

TEST(GaussianHead, GradientsWithRespectToFeaturesAndPositions) {
  ad::ParameterStore<double> store;
  GaussianHeadOptions o;
  o.hidden = {6};
  o.activation = "tanh";  // smooth: no kinks for the finite differences
  o.learn_offset = true;
  o.sh_degree = 1;
  GaussianHead<double> head(store, "g", 5, o, 0.05, 4);
  const auto fn = [&](ad::Taped& tape, std::span<const ad::Vard> in) {
    const GaussianParams<double> g = head.forward(tape, in[0], in[1]);
    return ad::concat(
        {g.means, g.log_scales, g.quats, g.alpha, g.human, ad::reshape(g.sh, ad::Shape{in[0].shape()[0], 12})}, 1);
  };
  const ad::GradCheckResult r =
      ad::check_gradients(fn, {ad::random_tensor(ad::Shape{3, 5}, 5), ad::random_tensor(ad::Shape{3, 3}, 6)});
  EXPECT_TRUE(r.ok) << r.report;
  EXPECT_GT(r.checked, 20);
}

}  // namespace
}  // namespace mvhr::fusion
