// fusion/ stage-2 pieces: visibility and map sampling on a hand-built scene; CrossModalFusion leaves tokens
// without samples alone, weights views by m / (Σm + δ), and passes the gradient checker.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <omp.h>

#include "autodiff/gradcheck.h"
#include "fusion/cross_modal.h"
#include "fusion/reproject.h"
#include "geom/rotation.h"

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

// Many tokens (several chunks, on two threads) give the samples of each token alone, joined in the order listed.
TEST(SampleViews, ManyTokensAreTheSamplesOfEachTokenInOrder) {
  omp_set_num_threads(2);
  const int w = 8, h = 8;
  RowMatrixXf geo(w * h, 3), pose(w * h, 2);
  std::vector<float> depth(std::size_t(w * h));
  for (int q = 0; q < w * h; ++q) {
    depth[std::size_t(q)] = 2.0f + 0.01f * float(q % 7);
    for (int c = 0; c < 3; ++c) geo(q, c) = float(q * 3 + c);
    for (int c = 0; c < 2; ++c) pose(q, c) = -float(q + c);
  }
  std::vector<SampleView> views(3);
  for (int v = 0; v < 3; ++v)
    views[std::size_t(v)] = {cam(std::string(1, char('a' + v)), 0.1 * v), w, h, depth, {&geo, &pose}};
  const int n = 1500;
  Eigen::MatrixX3f p(n, 3);
  std::vector<std::int32_t> tokens;
  for (int t = 0; t < n; ++t) {
    const float z = 2.0f + 0.3f * float(t % 3 == 0);  // every third token hidden behind the surface in some views
    p.row(t) << 0.9f * (float(t % 37) / 37 - 0.5f) * z, 0.9f * (float(t % 23) / 23 - 0.5f) * z, z;
    tokens.push_back(std::int32_t((t * 7) % n));  // a permuted order
  }
  const Samples all = sample_views(p, tokens, views, 0.05);
  Samples ref;
  std::vector<float> rows;
  for (std::int32_t t : tokens) {
    const Samples one = sample_views(p, std::vector<std::int32_t>{t}, views, 0.05);
    ref.token.insert(ref.token.end(), one.token.begin(), one.token.end());
    ref.view.insert(ref.view.end(), one.view.begin(), one.view.end());
    ref.uv.insert(ref.uv.end(), one.uv.begin(), one.uv.end());
    rows.insert(rows.end(), one.g.data(), one.g.data() + one.g.size());
  }
  ASSERT_GT(all.size(), 1000u);
  ASSERT_LT(all.size(), 3u * n) << "some samples must be invisible";
  EXPECT_EQ(all.token, ref.token);
  EXPECT_EQ(all.view, ref.view);
  ASSERT_EQ(all.uv.size(), ref.uv.size());
  for (std::size_t k = 0; k < all.uv.size(); ++k) EXPECT_EQ(all.uv[k], ref.uv[k]);
  ASSERT_EQ(all.g.cols(), 5);
  ASSERT_EQ(std::size_t(all.g.size()), rows.size());
  EXPECT_TRUE(std::equal(rows.begin(), rows.end(), all.g.data()));
}

TEST(MeanSamples, ViewAverageWithTheFusionWeightsAndZeroRowsForTokensWithoutSamples) {
  Samples s;
  s.token = {2, 0, 2, 2};
  s.view = {0, 0, 1, 2};
  s.uv.assign(4, Eigen::Vector2f::Zero());
  s.g.resize(4, 2);
  s.g << 1, 2, 3, 4, 5, 6, 7, 9;
  const double delta = 0.5;
  const RowMatrixXf m = mean_samples(s, 4, delta);
  ASSERT_EQ(m.rows(), 4);
  ASSERT_EQ(m.cols(), 2);
  EXPECT_FLOAT_EQ(m(0, 0), 3 / 1.5f);
  EXPECT_FLOAT_EQ(m(0, 1), 4 / 1.5f);
  EXPECT_FLOAT_EQ(m(2, 0), (1 + 5 + 7) / 3.5f);
  EXPECT_FLOAT_EQ(m(2, 1), (2 + 6 + 9) / 3.5f);
  for (int t : {1, 3}) EXPECT_EQ(m.row(t).squaredNorm(), 0.f) << "token " << t << " has no samples";
  s.token[1] = 4;
  EXPECT_THAT([&] { mean_samples(s, 4, delta); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("sample 1 has token 4")));
}

// Three views whose cameras differ by large rotations, each with a map holding the camera-frame 6D of R_v R★ (a
// regressor that sees the same body orientation R★ from every view; view 2's 6D unnormalised): every token's mean
// in the shared frame is R★. Zeros of the map (off the regressor's support) and bilinear samples with less than
// half support weight are left out; bad views, tokens and maps are named.
TEST(MeanSampledRotations, CameraFrameRotationsMeetInTheSharedFrame) {
  const Eigen::Matrix3d truth = geom::axis_angle_to_matrix(Eigen::Vector3d(0.4, 2.2, -0.3));
  const int w = 4, h = 4;
  std::vector<RowMatrixXf> maps(3, RowMatrixXf::Zero(w * h, 6));
  std::vector<RotationView> views;
  const Eigen::Vector3d axes[3] = {{0, 0, 0}, {0, 1.5, 0}, {-0.7, 0.3, 2.9}};
  for (int v = 0; v < 3; ++v) {
    geom::Camera c = cam(std::string(1, char('a' + v)), 0);
    c.R = geom::axis_angle_to_matrix(axes[v]);
    const geom::Vector6d six = geom::matrix_to_rot6d(c.R * truth) * (v == 2 ? 3.0 : 1.0);
    for (int q = 0; q < w * h; ++q)
      if (q % w < 2)  // the left half of each map is on the person
        for (int a = 0; a < 6; ++a) maps[std::size_t(v)](q, a) = float(six[a]);
    views.push_back({c, w, h, &maps[std::size_t(v)]});
  }
  Samples s;
  // Feature point = image point / 8 (32 px over 4 feature pixels), pixel centres at +½. Token 0 in all views at
  // the centre of feature pixel (column 0, row 1); token 1 on the zero half (column 3); token 2 at feature x 2.25,
  // between the centres of columns 1 (support, weight 1/4) and 2 (zero); token 3 at the centre of (1, 2) in view
  // 2; token 4 has no samples.
  s.token = {0, 0, 0, 1, 2, 3};
  s.view = {0, 1, 2, 1, 0, 2};
  s.uv = {{4, 12}, {4, 12}, {4, 12}, {28, 12}, {18, 12}, {12, 20}};
  const RowMatrixXf m = mean_sampled_rotations(s, views, 5);
  ASSERT_EQ(m.rows(), 5);
  ASSERT_EQ(m.cols(), 9);
  for (int t : {0, 3})
    for (int a = 0; a < 9; ++a) EXPECT_NEAR(m(t, a), truth(a / 3, a % 3), 1e-5) << "token " << t << " entry " << a;
  for (int t : {1, 2, 4}) EXPECT_EQ(m.row(t).squaredNorm(), 0.f) << "token " << t;
  s.view[5] = 3;
  EXPECT_THAT([&] { mean_sampled_rotations(s, views, 5); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("sample 5 has token 3 and view 3")));
  s.view[5] = 2;
  const RowMatrixXf narrow(w * h, 5);
  views[1].map = &narrow;
  EXPECT_THAT([&] { mean_sampled_rotations(s, views, 5); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("view 1: the map must be [16, 6]")));
}

// Centre maps ((u / W, v / H, support) on a person's pixels): each sample reads the feature pixel its image point
// falls in, not a bilinear mix, so a sample on the border between two persons gets one of their centres whole;
// samples where the support is below 1/2 or outside the map are left out; bad views, tokens and maps are named.
TEST(SampledCentres, EachSampleReadsItsFeaturePixelsCentre) {
  const int w = 4, h = 4;  // 32 × 32 images: feature pixel = image point / 8
  std::vector<RowMatrixXf> maps(2, RowMatrixXf::Zero(w * h, 3));
  for (int q = 0; q < w * h; ++q) {
    if (q % w == 0) maps[0].row(q) << 0.25f, 0.5f, 1.f;    // person A in column 0
    if (q % w == 1) maps[0].row(q) << 0.75f, 0.125f, 1.f;  // person B in column 1
    if (q % w == 3) maps[0].row(q) << 0.5f, 0.5f, 0.4f;    // weak support
    maps[1].row(q) << 0.5f, 0.25f, 1.f;
  }
  std::vector<RotationView> views;
  for (int v = 0; v < 2; ++v) views.push_back({cam(std::string(1, char('a' + v)), 0), w, h, &maps[std::size_t(v)]});
  Samples s;
  // token 0: inside column 0 just left of the border with B (x 7.9); token 1: just right of it (x 8.1); token 2:
  // in column 2 (0); token 3: the weak column 3; token 4: outside the image; token 5: view 1.
  s.token = {0, 1, 2, 3, 4, 5};
  s.view = {0, 0, 0, 0, 0, 1};
  s.uv = {{7.9f, 12}, {8.1f, 12}, {20, 12}, {28, 12}, {40, 12}, {3, 3}};
  const std::vector<CentreSample> c = sampled_centres(s, views, 6);
  ASSERT_EQ(c.size(), 3u);
  EXPECT_EQ(c[0].token, 0);
  EXPECT_EQ(c[0].view, 0);
  EXPECT_DOUBLE_EQ(c[0].pixel.x(), 0.25 * 32);
  EXPECT_DOUBLE_EQ(c[0].pixel.y(), 0.5 * 32);
  EXPECT_EQ(c[1].token, 1);
  EXPECT_DOUBLE_EQ(c[1].pixel.x(), 0.75 * 32);
  EXPECT_DOUBLE_EQ(c[1].pixel.y(), 0.125 * 32);
  EXPECT_EQ(c[2].token, 5);
  EXPECT_EQ(c[2].view, 1);
  EXPECT_DOUBLE_EQ(c[2].pixel.x(), 16);
  EXPECT_DOUBLE_EQ(c[2].pixel.y(), 8);
  s.view[5] = 2;
  EXPECT_THAT([&] { sampled_centres(s, views, 6); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("sample 5 has token 5 and view 2")));
  s.view[5] = 1;
  EXPECT_THAT([&] { sampled_centres(s, views, 5); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("sample 5 has token 5")));
  const RowMatrixXf narrow(w * h, 6);
  views[1].map = &narrow;
  EXPECT_THAT([&] { sampled_centres(s, views, 6); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("view 1: the map must be [16, 3]")));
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
