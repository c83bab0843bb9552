// fusion/ stage-2 pieces: visibility and map sampling on a hand-built scene; CrossModalFusion leaves tokens
// without samples alone, weights views by m / (Σm + δ), and passes the gradient checker.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "autodiff/gradcheck.h"
#include "fusion/cross_modal.h"
#include "fusion/reproject.h"

namespace mvhr::fusion {
namespace {

geom::Camera cam(const std::string& name, double tx) {
  geom::Camera c;
  c.name = name;
  c.width = c.height = 32;
  c.fx = c.fy = 32;
  c.cx = c.cy = 16;
  c.t = Eigen::Vector3d(tx, 0, 0);
  return c;
}

TEST(SampleViews, VisibilityAgainstTheBackboneDepthAndBilinearSamples) {
  // Two views 4×4 feature maps at depth 2 everywhere; map value = feature pixel index.
  RowMatrixXf m(16, 1);
  for (int q = 0; q < 16; ++q) m(q, 0) = float(q);
  std::vector<float> depth(16, 2.0f);
  std::vector<SampleView> views(2);
  views[0] = {cam("a", 0), 4, 4, depth, {&m}};
  views[1] = {cam("b", 50), 4, 4, depth, {&m}};  // shifted far: nothing projects inside
  Eigen::MatrixX3f p(3, 3);
  p << 0, 0, 2,       // on the surface, image centre (16, 16) → feature point (2, 2): bilinear mean of 5, 6, 9, 10
      0, 0, 3,        // behind the surface: hidden
      0.5f, 0, 2.1f;  // on the surface within ε = 0.1
  const std::vector<std::int32_t> tokens = {0, 1, 2};
  const Samples s = sample_views(p, tokens, views, 0.1);
  ASSERT_EQ(s.size(), 2u);
  EXPECT_EQ(s.token, (std::vector<std::int32_t>{0, 2}));
  EXPECT_EQ(s.view, (std::vector<std::int32_t>{0, 0}));
  EXPECT_NEAR(s.uv[0].x(), 16, 1e-5);
  EXPECT_NEAR(s.g(0, 0), 0.25f * (5 + 6 + 9 + 10), 1e-5);
  // Only the listed tokens are considered.
  EXPECT_EQ(sample_views(p, std::vector<std::int32_t>{1}, views, 0.1).size(), 0u);
}

TEST(CrossModalFusion, ResidualPerTokenWithViewWeights) {
  ad::ParameterStore<double> store;
  CrossModalOptions o;
  o.hidden = {5};
  o.delta = 0.0;
  CrossModalFusion<double> fuse(store, "fuse_mlp", 3, 2, o, 1);
  ad::Taped tape;
  const ad::Tensord f = ad::random_tensor(ad::Shape{3, 3}, 1), g = ad::random_tensor(ad::Shape{2, 2}, 2);
  // At initialisation the residual is zero (last layer zero): f̃ = f, so stage 2 starts from stage 1's decoding.
  const ad::Vard init = fuse.forward(tape, tape.constant(f), tape.constant(g), std::vector<std::int32_t>{0, 2});
  for (int k = 0; k < 9; ++k) EXPECT_EQ(init.value()[k], f[k]);
  // Trained-like parameters for the rest of the test.
  std::uint64_t seed = 10;
  for (ad::Parameter<double>* q : store.all()) q->value = ad::random_tensor(q->value.shape(), seed++);
  // Token 1 has two identical samples: with δ = 0 its update equals one sample's MLP output (weights ½ + ½).
  ad::Tensord g2(ad::Shape{2, 2}, {g[0], g[1], g[0], g[1]});
  const ad::Vard two = fuse.forward(tape, tape.constant(f), tape.constant(g2), std::vector<std::int32_t>{1, 1});
  ad::Tensord g1(ad::Shape{1, 2}, {g[0], g[1]});
  const ad::Vard one = fuse.forward(tape, tape.constant(f), tape.constant(g1), std::vector<std::int32_t>{1});
  for (int k = 0; k < 9; ++k) EXPECT_NEAR(two.value()[k], one.value()[k], 1e-12);
  for (int k : {0, 1, 2, 6, 7, 8}) EXPECT_EQ(two.value()[k], f[k]) << "tokens without samples keep f";
  const auto fn = [&](ad::Taped& t, std::span<const ad::Vard> in) {
    return fuse.forward(t, in[0], in[1], std::vector<std::int32_t>{2, 0});
  };
  const ad::GradCheckResult r = ad::check_gradients(
      fn, {ad::random_tensor(ad::Shape{3, 3}, 4), ad::random_tensor(ad::Shape{2, 2}, 5)}, {1e-6, 1e-6, 1e-8, 7, {}});
  EXPECT_TRUE(r.ok) << r.report;
}

}  // namespace
}  // namespace mvhr::fusion
