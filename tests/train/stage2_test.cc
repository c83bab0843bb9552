// Stage 2's "w/o SCL" baseline linking: per-view shuffled ids are linked only through tokens two views share.
#include "train/stage2.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "train/stage2_model.h"

namespace mvhr::train {
namespace {

TEST(NoSclBaseline, LinksViewsOnlyThroughSharedTokens) {
  // 3 views; person A is id 5 in view 0, 9 in view 1, 2 in view 2; person B is 6, 8, 3.
  std::vector<std::vector<int>> tv;
  for (int k = 0; k < 10; ++k) tv.push_back({5, 9, 0});  // A's tokens seen in views 0 and 1
  for (int k = 0; k < 10; ++k) tv.push_back({6, 8, 0});  // B's tokens seen in views 0 and 1
  for (int k = 0; k < 3; ++k) tv.push_back({0, 9, 2});   // A between views 1 and 2
  tv.push_back({6, 9, 0});                               // one stray token: outvoted by the Hungarian matching
  const std::vector<std::map<int, int>> g = link_by_shared_tokens(tv);
  ASSERT_EQ(g.size(), 3u);
  EXPECT_EQ(g[0].at(5), g[1].at(9));
  EXPECT_EQ(g[1].at(9), g[2].at(2));
  EXPECT_EQ(g[0].at(6), g[1].at(8));
  EXPECT_NE(g[0].at(5), g[0].at(6));
  // Without shared tokens nothing links: each view keeps its own ids.
  const std::vector<std::map<int, int>> apart = link_by_shared_tokens({{5, 0}, {0, 9}});
  EXPECT_NE(apart[0].at(5), apart[1].at(9));
}

// Pruned instance maps (only tiles some Gaussian with h > 0.5 touches) equal the maps of the full render.
TEST(InstanceMaps, PruningTilesKeepsTheMaps) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<float> U(0, 1);
  const ad::Index N = 400;
  ad::Tensorf means(ad::Shape{N, 3}), ls(ad::Shape{N, 3}), q(ad::Shape{N, 4}), op(ad::Shape{N, 1}),
      sh(ad::Shape{N, 1, 3}), h(ad::Shape{N, 1});
  std::vector<std::int32_t> labels(static_cast<std::size_t>(N));
  for (ad::Index i = 0; i < N; ++i) {
    const bool person = i < N / 4;  // a quarter are people, in two groups, the rest background around them
    const float z = 2 + 2 * U(rng);
    const float x = person ? (i % 2 ? -0.4f : 0.3f) + 0.15f * (U(rng) - 0.5f) : 1.6f * (U(rng) - 0.5f);
    means[3 * i] = x * z;
    means[3 * i + 1] = (person ? 0.3f : 1.2f) * (U(rng) - 0.5f) * z;
    means[3 * i + 2] = z;
    for (int a = 0; a < 3; ++a) ls[3 * i + a] = std::log(0.03f + 0.03f * U(rng));
    q[4 * i] = 1;
    op[i] = person ? 3 : 2 * U(rng) - 0.5f;
    for (int c = 0; c < 3; ++c) sh[3 * i + c] = U(rng);
    // One person clearly human (h 0.8–1), the other just above the threshold (0.55–0.7): pruning at any higher
    // threshold would lose it.
    h[i] = person ? (i % 2 ? 0.8f + 0.2f * U(rng) : 0.55f + 0.15f * U(rng)) : 0.45f * U(rng);
    labels[std::size_t(i)] = person && h[i] > 0.5f ? 1 + int(i % 2) : 0;
  }
  ad::Tapef tape;
  auto guard = tape.no_grad();
  fusion::GaussianParams<float> g;
  g.means = tape.constant(means);
  g.log_scales = tape.constant(ls);
  g.quats = tape.constant(q);
  g.opacity_logits = tape.constant(op);
  g.sh = tape.constant(sh);
  g.human = tape.constant(h);
  std::vector<ViewData> views(2);
  for (std::size_t v = 0; v < views.size(); ++v) {
    geom::Camera& c = views[v].camera;
    c.width = 96 + 16 * int(v);
    c.height = 80;
    c.fx = c.fy = 90;
    c.cx = c.width / 2.0;
    c.cy = 40;
    c.R = Eigen::AngleAxisd(0.1 * double(v), Eigen::Vector3d::UnitY()).toRotationMatrix();
  }
  const std::vector<scene::InstanceMap> full = render_instance_maps(g, labels, views, false);
  const std::vector<scene::InstanceMap> pruned = render_instance_maps(g, labels, views, true);
  ASSERT_EQ(full.size(), pruned.size());
  for (std::size_t v = 0; v < full.size(); ++v) {
    EXPECT_GT((full[v].array() > 0).count(), 0) << "some person pixels in view " << v;
    EXPECT_TRUE(full[v] == pruned[v]) << "view " << v;
  }
}

}  // namespace
}  // namespace mvhr::train
