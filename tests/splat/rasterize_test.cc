#include "splat/rasterize.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <omp.h>

#include <numeric>

#include "autodiff/gradcheck.h"
#include "autodiff/ops_elementwise.h"
#include "autodiff/ops_reduce.h"
#include "splat/sh.h"
#include "tests/splat/reference.h"

namespace mvhr::splat {
namespace {

using ad::Index;
using ad::Shape;
using ad::Taped;
using ad::Tensord;
using ad::Vard;
using testing::edge_scene;
using testing::random_scene;
using testing::reference_render;
using testing::SceneTensors;
using testing::test_camera;

std::vector<Tensord> as_inputs(const SceneTensors& s) {
  std::vector<Tensord> v = {s.means, s.log_scales, s.quats, s.opacity_logits, s.sh};
  if (!s.features.empty()) v.push_back(s.features);
  if (!s.delta.empty()) v.push_back(s.delta);
  return v;
}

// Builds the op on inputs in as_inputs order.
Vard render_inputs(std::span<const Vard> x, bool has_features, bool has_delta, const geom::Camera& cam,
                   const RasterizeOptions& opt, RasterizeStats* stats = nullptr) {
  GaussianVars<double> g{x[0], x[1], x[2], x[3], x[4], {}};
  std::size_t k = 5;
  if (has_features) g.features = x[k++];
  Vard delta = has_delta ? x[k] : Vard();
  return rasterize(g, cam, delta, opt, stats);
}

std::vector<double> fast_render(const SceneTensors& s, const geom::Camera& cam, const RasterizeOptions& opt,
                                RasterizeStats* stats = nullptr) {
  Taped tape;
  std::vector<Tensord> in = as_inputs(s);
  std::vector<Vard> x;
  for (auto& t : in) x.push_back(tape.constant(t));
  Vard out = render_inputs(x, !s.features.empty(), !s.delta.empty(), cam, opt, stats);
  return {out.value().data(), out.value().data() + out.value().numel()};
}

// The gradients of Σ W ⊙ image (scene with features, no pose delta) with respect to every input, in as_inputs order.
std::vector<double> weighted_sum_grads(const SceneTensors& s, const geom::Camera& cam, const RasterizeOptions& opt,
                                       const Tensord& W) {
  std::vector<Tensord> in = as_inputs(s);
  Taped tape;
  std::vector<Vard> x;
  for (auto& t : in) x.push_back(tape.input(t));
  tape.backward(ad::dot(render_inputs(x, true, false, cam, opt), tape.constant(W)));
  std::vector<double> all;
  for (auto& v : x) all.insert(all.end(), v.grad().data(), v.grad().data() + v.grad().numel());
  return all;
}

double max_abs_diff(const std::vector<double>& a, const std::vector<double>& b) {
  EXPECT_EQ(a.size(), b.size());
  double m = 0;
  for (std::size_t i = 0; i < a.size(); ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}

// The op's backward (double) against central differences of the reference rasterizer, for the loss Σ wts · image
// with seeded weights in [−1, 1].
void expect_gradients_match_reference(const SceneTensors& s, const geom::Camera& cam, const RasterizeOptions& opt,
                                      std::uint64_t weight_seed) {
  const int C = 3 + int(s.features.empty() ? 0 : s.features.cols()) + 2;
  Tensord wts(Shape{cam.height, cam.width, C});
  std::mt19937_64 rng(weight_seed);
  std::uniform_real_distribution<double> U(-1, 1);
  for (Index k = 0; k < wts.numel(); ++k) wts[k] = U(rng);
  std::vector<Tensord> in = as_inputs(s);
  Taped tape;
  std::vector<Vard> x;
  for (auto& t : in) x.push_back(tape.input(t));
  Vard out = render_inputs(x, !s.features.empty(), !s.delta.empty(), cam, opt);
  tape.backward(ad::sum(out * tape.constant(wts)));
  auto loss_of = [&](const std::vector<Tensord>& v) {
    SceneTensors t;
    t.means = v[0], t.log_scales = v[1], t.quats = v[2], t.opacity_logits = v[3], t.sh = v[4];
    std::size_t k = 5;
    if (!s.features.empty()) t.features = v[k++];
    if (!s.delta.empty()) t.delta = v[k];
    const std::vector<double> img = reference_render(t, cam, opt);
    double L = 0;
    for (std::size_t i = 0; i < img.size(); ++i) L += wts[Index(i)] * img[i];
    return L;
  };
  const double eps = 1e-6;
  for (std::size_t a = 0; a < in.size(); ++a) {
    const ad::TensorRef<double> g = x[a].grad();
    for (Index e = 0; e < in[a].numel(); ++e) {
      std::vector<Tensord> p = in, m = in;
      p[a][e] += eps;
      m[a][e] -= eps;
      const double num = (loss_of(p) - loss_of(m)) / (2 * eps);
      const double ana = g.empty() ? 0.0 : g[e];
      // Central differences: truncation O(eps²) and cancellation ~1e-16·|L|/eps ≈ 1e-9 with |L| ~ 10.
      EXPECT_NEAR(ana, num, 2e-6 + 1e-5 * std::abs(num)) << "input " << a << " element " << e;
    }
  }
}

struct Case {
  int n, K, F;
  bool delta, antialiased;
  double scale;
  std::array<double, 3> bg;
};

class RasterizeVsReference : public ::testing::TestWithParam<Case> {};

TEST_P(RasterizeVsReference, ImagesAgree) {
  const Case c = GetParam();
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    const SceneTensors s = random_scene(c.n, c.K, c.F, seed, c.delta, c.scale);
    const geom::Camera cam = test_camera(40, 36);
    RasterizeOptions opt;
    opt.antialiased = c.antialiased;
    opt.background = c.bg;
    RasterizeStats st;
    const std::vector<double> fast = fast_render(s, cam, opt, &st), ref = reference_render(s, cam, opt);
    // Same algorithm, same order of every per-pixel sum, both in double: only round-off in the projection
    // (Eigen quaternion/inverse vs closed forms) differs, ~1e-15 relative.
    EXPECT_LT(max_abs_diff(fast, ref), 1e-10) << "seed " << seed;
    EXPECT_GT(st.pairs, 0);
    EXPECT_GT(st.intersections, 0);
    const int C = 3 + c.F + 2;
    double mean_alpha = 0;
    for (std::size_t p = 0; p < ref.size() / std::size_t(C); ++p)
      mean_alpha += ref[p * std::size_t(C) + std::size_t(C - 1)];
    EXPECT_GT(mean_alpha / double(ref.size() / std::size_t(C)), 0.05) << "scene too empty to test anything";
  }
}

// Reference gradients: central differences of the reference rasterizer; analytic: the op's backward (double).
TEST_P(RasterizeVsReference, GradientsAgree) {
  const Case c = GetParam();
  RasterizeOptions opt;
  opt.antialiased = c.antialiased;
  opt.background = c.bg;
  expect_gradients_match_reference(random_scene(c.n, c.K, c.F, 11, c.delta, c.scale), test_camera(24, 20), opt, 5);
}

INSTANTIATE_TEST_SUITE_P(Scenes, RasterizeVsReference,
                         ::testing::Values(Case{20, 1, 0, false, false, 0.08, {0, 0, 0}},
                                           Case{20, 16, 2, true, false, 0.08, {0.2, 0.5, 0.9}},
                                           Case{16, 9, 1, true, true, 0.12, {0, 0, 0}},
                                           Case{12, 4, 0, false, false, 0.3, {0.1, 0.1, 0.1}},
                                           // 11 features: exactly 16 output channels, one whole 16-wide block
                                           Case{14, 1, 11, false, false, 0.1, {0.4, 0.1, 0.2}},
                                           // 13 features: 18 output channels, more than one 16-wide block per pixel
                                           Case{16, 4, 13, true, false, 0.1, {0.3, 0.2, 0.1}}));

// Scenes at the projection's limits: Gaussians beside the image whose x/z is clamped, Gaussians about the near
// plane, alpha at its 0.99 cap. The images and the gradients agree with the reference's own constants.
TEST(Rasterize, EdgeScenesMatchTheReference) {
  const geom::Camera cam = test_camera(40, 36);
  int clamped = 0, culled = 0, in_front = 0, capped = 0;
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    const SceneTensors s = edge_scene(12, 16, 1, seed, seed == 2);
    const std::vector<double> fast = fast_render(s, cam, {}), ref = reference_render(s, cam, {});
    EXPECT_LT(max_abs_diff(fast, ref), 1e-10) << "seed " << seed;
    // What the scene reaches, in the camera's frame.
    const double lim_x = (cam.width - cam.cx) / cam.fx + 0.3 * 0.5 * cam.width / cam.fx;
    for (Index i = 0; i < s.means.rows(); ++i) {
      const Eigen::Vector3d p = cam.R * Eigen::Vector3d(s.means[3 * i], s.means[3 * i + 1], s.means[3 * i + 2]) + cam.t;
      if (p.z() > 0 && std::abs(p.x() / p.z()) > lim_x) ++clamped;
      if (p.z() > 0 && p.z() <= 0.01) ++culled;
      if (p.z() > 0.01 && p.z() < 0.03) ++in_front;
      if (1 / (1 + std::exp(-s.opacity_logits[i])) > 0.99) ++capped;
    }
    // The clamped Gaussians do reach the image: without them it changes.
    SceneTensors without = s;
    for (Index i = 12; i < 18; ++i) without.opacity_logits[i] = -30;
    EXPECT_GT(max_abs_diff(reference_render(without, cam, {}), ref), 1e-3) << "seed " << seed;
  }
  EXPECT_GT(clamped, 3);
  EXPECT_GT(culled, 0);
  EXPECT_GT(in_front, 0);
  EXPECT_GT(capped, 3);
  // Gradients against central differences of the reference, on a smaller image.
  expect_gradients_match_reference(edge_scene(6, 4, 0, 5, true, 4, 2, 2), test_camera(24, 20), {}, 9);
}

// The production constants are the literature's (the reference spells them out from their sources).
TEST(Rasterize, ConstantsAreTheLiteratures) {
  EXPECT_DOUBLE_EQ(kShC0, testing::ref::kC0);
  EXPECT_DOUBLE_EQ(kShC1, testing::ref::kC1);
  for (int k = 0; k < 5; ++k) EXPECT_DOUBLE_EQ(kShC2[k], testing::ref::kC2[k]) << k;
  for (int k = 0; k < 7; ++k) EXPECT_DOUBLE_EQ(kShC3[k], testing::ref::kC3[k]) << k;
  EXPECT_EQ(kNear, testing::ref::kNear);
  EXPECT_EQ(kDilation, testing::ref::kDilation);
  EXPECT_EQ(kFovClamp, 1 + testing::ref::kFovMargin);
  EXPECT_EQ(kAlphaMin, testing::ref::kAlphaMin);
  EXPECT_EQ(kAlphaMax, testing::ref::kAlphaMax);
  EXPECT_EQ(kTransmittanceMin, testing::ref::kTransmittanceMin);
}

TEST(Rasterize, DenseSceneMatchesReferenceIncludingEarlyStop) {
  // Many overlapping, opaque Gaussians: most pixels stop at T ≤ 1e-4 and the 0.99 clamp is active.
  SceneTensors s = random_scene(300, 4, 1, 3, false, 0.25);
  for (Index i = 0; i < s.opacity_logits.numel(); ++i) s.opacity_logits[i] = 6.0;
  const geom::Camera cam = test_camera(48, 40);
  const std::vector<double> fast = fast_render(s, cam, {}), ref = reference_render(s, cam, {});
  EXPECT_LT(max_abs_diff(fast, ref), 1e-10);  // round-off only (double, same order)
  const int C = 3 + 1 + 2;
  int stopped = 0;
  for (std::size_t p = 0; p < fast.size() / C; ++p) stopped += fast[p * C + C - 1] > 1 - 1e-3;
  EXPECT_GT(stopped, 100);
}

TEST(Rasterize, FloatMatchesDouble) {
  const SceneTensors s = random_scene(40, 9, 2, 7, false);
  const geom::Camera cam = test_camera(40, 36);
  const std::vector<double> ref = reference_render(s, cam, {});
  ad::Tapef tape;
  auto f = [](const Tensord& t) { return t.cast<float>(); };
  ad::Tensorf m = f(s.means), l = f(s.log_scales), q = f(s.quats), o = f(s.opacity_logits), sh = f(s.sh),
              fe = f(s.features);
  GaussianVars<float> g{tape.constant(m), tape.constant(l),  tape.constant(q),
                        tape.constant(o), tape.constant(sh), tape.constant(fe)};
  ad::Varf out = rasterize(g, cam, ad::Varf());
  // float32 round-off ~1e-6 relative; a pixel whose α sits within round-off of 1/255 may flip by ≤ 1/255·|c|, so
  // compare the mean error and allow rare flips in the maximum.
  double sum = 0, mx = 0;
  for (Index k = 0; k < out.value().numel(); ++k) {
    const double d = std::abs(double(out.value()[k]) - ref[std::size_t(k)]);
    sum += d;
    mx = std::max(mx, d);
  }
  EXPECT_LT(sum / double(out.value().numel()), 1e-5);
  EXPECT_LT(mx, 2e-2);
}

// A scene at the sizes training runs at: ~9000 visible Gaussians, so the tile binning cuts the depth order into
// several chunks and the backward's per-Gaussian and camera sums span many blocks. Compared by value with the
// reference on sub-sampled pixels (forward), with central differences of the reference for parameters that reach
// a strip of pixels (backward, double), and the float backward with the double one.
TEST(Rasterize, ProductionSizeSceneMatchesTheReference) {
  const int n = 9000;
  const SceneTensors s = random_scene(n, 4, 2, 31, true, 0.02);
  const geom::Camera cam = test_camera(128, 112);
  const int W = cam.width, H = cam.height, C = 3 + 2 + 2;
  RasterizeStats st;
  const std::vector<double> fast = fast_render(s, cam, {}, &st);
  ASSERT_GE(st.visible, 5000) << "binning must take several chunks";
  std::vector<std::int64_t> every7;
  for (std::int64_t q = 0; q < std::int64_t(W) * H; q += 7) every7.push_back(q);
  const std::vector<double> ref = reference_render(s, cam, {}, &every7);
  double worst = 0, covered = 0;
  for (const std::int64_t q : every7)
    for (int k = 0; k < C; ++k)
      worst = std::max(worst, std::abs(fast[std::size_t(q * C + k)] - ref[std::size_t(q * C + k)]));
  for (const std::int64_t q : every7) covered += ref[std::size_t(q * C + C - 1)];
  EXPECT_LT(worst, 1e-10);
  EXPECT_GT(covered / double(every7.size()), 0.3) << "scene too empty to test anything";

  // Backward: the loss Σ w · image over a strip of pixels crossing several tiles.
  std::vector<std::int64_t> strip;
  for (int c = 8; c < W - 8; c += 3) strip.push_back(std::int64_t(H / 2 + (c % 5)) * W + c);
  Tensord wts = Tensord::zeros(Shape{H, W, C});
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> U(-1, 1);
  for (const std::int64_t q : strip)
    for (int k = 0; k < C; ++k) wts[q * C + k] = U(rng);
  std::vector<Tensord> in = as_inputs(s);
  Taped tape;
  std::vector<Vard> x;
  for (auto& t : in) x.push_back(tape.input(t));
  Vard out = render_inputs(x, true, true, cam, {});
  tape.backward(ad::sum(out * tape.constant(wts)));
  auto loss_of = [&](const std::vector<Tensord>& v) {
    SceneTensors t = s;
    t.means = v[0], t.log_scales = v[1], t.quats = v[2], t.opacity_logits = v[3], t.sh = v[4], t.features = v[5];
    t.delta = v[6];
    const std::vector<double> img = reference_render(t, cam, {}, &strip);
    double L = 0;
    for (const std::int64_t q : strip)
      for (int k = 0; k < C; ++k) L += wts[q * C + k] * img[std::size_t(q * C + k)];
    return L;
  };
  // The Gaussians whose projected centre lies within 3 px of the strip, in front of the camera.
  std::vector<Index> near_strip;
  for (Index i = 0; i < n; ++i) {
    const Eigen::Vector3d p = cam.R * Eigen::Vector3d(s.means[3 * i], s.means[3 * i + 1], s.means[3 * i + 2]) + cam.t;
    if (p.z() <= 0.1) continue;
    const double u = cam.fx * p.x() / p.z() + cam.cx, v = cam.fy * p.y() / p.z() + cam.cy;
    if (u > 8 && u < W - 8 && std::abs(v - (H / 2 + 2.5)) < 4) near_strip.push_back(i);
  }
  ASSERT_GE(near_strip.size(), 20u);
  std::vector<std::pair<std::size_t, Index>> probes;  // (input, element)
  const Index per[] = {3, 3, 4, 1, 4 * 3, 2};
  for (std::size_t k = 0; k < 60; ++k) {
    const std::size_t a = k % 6;
    const Index i = near_strip[(k * 7919) % near_strip.size()];
    probes.emplace_back(a, i * per[a] + Index(k / 6) % per[a]);
  }
  for (Index e = 0; e < 6; ++e) probes.emplace_back(6, e);  // the camera: a sum over every visible Gaussian
  const double eps = 1e-6;
  int nonzero = 0;
  for (const auto& [a, e] : probes) {
    std::vector<Tensord> p = in, m = in;
    p[a][e] += eps;
    m[a][e] -= eps;
    const double num = (loss_of(p) - loss_of(m)) / (2 * eps);
    const double ana = x[a].grad()[e];
    EXPECT_NEAR(ana, num, 2e-6 + 1e-5 * std::abs(num)) << "input " << a << " element " << e;
    nonzero += std::abs(num) > 1e-4;
  }
  EXPECT_GT(nonzero, 30) << "the probes must reach the strip";

  // The float backward against the double one, every element, on dense weights.
  for (Index k = 0; k < wts.numel(); ++k) wts[k] = U(rng);
  Taped dtape;
  std::vector<Vard> xd;
  for (auto& t : in) xd.push_back(dtape.input(t));
  dtape.backward(ad::sum(render_inputs(xd, true, true, cam, {}) * dtape.constant(wts)));
  ad::Tapef ftape;
  std::vector<ad::Tensorf> in_f;
  for (auto& t : in) in_f.push_back(t.cast<float>());
  const ad::Tensorf wts_f = wts.cast<float>();
  std::vector<ad::Varf> xf;
  for (auto& t : in_f) xf.push_back(ftape.input(t));
  GaussianVars<float> gf{xf[0], xf[1], xf[2], xf[3], xf[4], xf[5]};
  ftape.backward(ad::sum(rasterize(gf, cam, xf[6], {}) * ftape.constant(wts_f)));
  for (std::size_t a = 0; a < in.size(); ++a) {
    const ad::TensorRef<double> gd = xd[a].grad();
    const ad::TensorRef<float> gf32 = xf[a].grad();
    double scale = 0, err_sum = 0;
    std::vector<double> err(std::size_t(gd.numel()));
    for (Index e = 0; e < gd.numel(); ++e) scale = std::max(scale, std::abs(gd[e]));
    for (Index e = 0; e < gd.numel(); ++e) {
      err[std::size_t(e)] = std::abs(double(gf32[e]) - gd[e]) / scale;
      err_sum += err[std::size_t(e)];
    }
    std::sort(err.begin(), err.end());
    // float32 round-off over sums of thousands of terms; a pixel whose alpha sits at 1/255 may switch a term on
    // or off, so the largest error is allowed to be a few of those.
    EXPECT_LT(err_sum / double(err.size()), 1e-5) << "input " << a;
    EXPECT_LT(err[err.size() * 99 / 100], 1e-4) << "input " << a;
    EXPECT_LT(err.back(), 2e-2) << "input " << a;
  }
}

// The shared gradient checker (double) on every parameter group, the camera included.
TEST(Rasterize, GradientCheckEveryGroup) {
  for (bool aa : {false, true}) {
    const SceneTensors s = random_scene(8, 16, 2, 21, true, 0.1);
    const geom::Camera cam = test_camera(20, 18);
    RasterizeOptions opt;
    opt.antialiased = aa;
    opt.background = {0.3, 0.2, 0.1};
    auto fn = [&](Taped&, std::span<const Vard> x) { return render_inputs(x, true, true, cam, opt); };
    ad::GradCheckOptions go;
    go.rtol = 1e-5;  // smooth away from the α ≥ 1/255 and T thresholds; central differences with eps = 1e-6
    go.atol = 1e-7;
    const ad::GradCheckResult r = ad::check_gradients(fn, as_inputs(s), go);
    EXPECT_TRUE(r.ok) << "antialiased " << aa << "\n" << r.report;
    EXPECT_GT(r.checked, 8 * (3 + 3 + 4 + 1 + 48 + 2));
  }
}

TEST(Rasterize, DetachGeometryGivesGradientsToColoursOnly) {
  const SceneTensors s = random_scene(10, 4, 2, 4, true);
  const geom::Camera cam = test_camera(24, 20);
  RasterizeOptions opt;
  opt.detach_geometry = true;
  std::vector<Tensord> in = as_inputs(s);
  Taped tape;
  std::vector<Vard> x;
  for (auto& t : in) x.push_back(tape.input(t));
  Vard out = render_inputs(x, true, true, cam, opt);
  tape.backward(ad::sum(out));
  for (int a : {0, 1, 2, 3, 6}) {
    const auto g = x[std::size_t(a)].grad();
    for (Index k = 0; k < g.numel(); ++k) EXPECT_EQ(g[k], 0.0) << "input " << a;
  }
  double fsum = 0;
  for (Index k = 0; k < x[5].grad().numel(); ++k) fsum += std::abs(x[5].grad()[k]);
  EXPECT_GT(fsum, 0);
  // The image itself is unchanged by the option.
  EXPECT_EQ(max_abs_diff(fast_render(s, cam, opt), fast_render(s, cam, {})), 0.0);
}

// Geometry given as constants (e.g. fixed token positions): the other inputs' gradients are those of the run
// where every input carries a gradient.
TEST(Rasterize, ConstantGeometryInputsStillGiveTheOtherGradients) {
  const SceneTensors s = random_scene(10, 4, 2, 4, true);
  const geom::Camera cam = test_camera(24, 20);
  std::vector<Tensord> in = as_inputs(s);
  Taped all, part;
  std::vector<Vard> xa, xp;
  for (auto& t : in) xa.push_back(all.input(t));
  for (std::size_t a = 0; a < in.size(); ++a) xp.push_back(a <= 1 ? part.constant(in[a]) : part.input(in[a]));
  all.backward(ad::sum(render_inputs(xa, true, true, cam, {})));
  part.backward(ad::sum(render_inputs(xp, true, true, cam, {})));
  for (std::size_t a = 2; a < in.size(); ++a)
    for (Index k = 0; k < xa[a].grad().numel(); ++k) EXPECT_EQ(xp[a].grad()[k], xa[a].grad()[k]) << "input " << a;
}

TEST(Rasterize, TransmittanceInUnitIntervalAndBehindCameraContributesNothing) {
  SceneTensors s = random_scene(60, 4, 0, 9, false, 0.2);
  const geom::Camera cam = test_camera(40, 36);
  const std::vector<double> img = fast_render(s, cam, {});
  const int C = 5;
  for (std::size_t p = 0; p < img.size() / C; ++p) {
    EXPECT_GE(img[p * C + 4], 0.0);
    EXPECT_LE(img[p * C + 4], 1.0);
  }
  // Move Gaussian 5 behind the camera (z_c < 0, mirrored): the image equals the image without it.
  SceneTensors behind = s, without = s;
  behind.means[3 * 5] *= -1;
  behind.means[3 * 5 + 1] *= -1;
  behind.means[3 * 5 + 2] *= -1;
  without.opacity_logits[5] = -50;  // o < 1/255: culled
  EXPECT_EQ(max_abs_diff(fast_render(behind, cam, {}), fast_render(without, cam, {})), 0.0);
  // Its gradient is zero.
  std::vector<Tensord> in = as_inputs(behind);
  Taped tape;
  std::vector<Vard> x;
  for (auto& t : in) x.push_back(tape.input(t));
  tape.backward(ad::sum(render_inputs(x, false, false, cam, {})));
  for (std::size_t a = 0; a < 5; ++a) {
    const auto g = x[a].grad();
    const Index cols = g.numel() / 60;
    for (Index k = 0; k < cols; ++k) EXPECT_EQ(g[5 * cols + k], 0.0) << "input " << a;
  }
}

TEST(Rasterize, PermutingGaussiansDoesNotChangeTheImage) {
  const SceneTensors s = random_scene(50, 9, 3, 13, false, 0.15);
  const geom::Camera cam = test_camera(40, 36);
  std::vector<int> perm(50);
  std::iota(perm.begin(), perm.end(), 0);
  std::shuffle(perm.begin(), perm.end(), std::mt19937_64(3));
  SceneTensors p = s;
  auto permute = [&](const Tensord& src, Tensord& dst) {
    const Index cols = src.numel() / 50;
    for (int i = 0; i < 50; ++i)
      for (Index k = 0; k < cols; ++k) dst[i * cols + k] = src[perm[std::size_t(i)] * cols + k];
  };
  permute(s.means, p.means);
  permute(s.log_scales, p.log_scales);
  permute(s.quats, p.quats);
  permute(s.opacity_logits, p.opacity_logits);
  permute(s.sh, p.sh);
  permute(s.features, p.features);
  // Depths are distinct, so the blending order is the same: identical sums, bit for bit.
  EXPECT_EQ(max_abs_diff(fast_render(s, cam, {}), fast_render(p, cam, {})), 0.0);
}

TEST(Rasterize, GradientsAreIdenticalAcrossThreadCounts) {
  const SceneTensors s = random_scene(400, 4, 2, 17, true, 0.1);
  const geom::Camera cam = test_camera(96, 80);
  auto grads = [&](int threads) {
    omp_set_num_threads(threads);
    std::vector<Tensord> in = as_inputs(s);
    Taped tape;
    std::vector<Vard> x;
    for (auto& t : in) x.push_back(tape.input(t));
    tape.backward(ad::sum(render_inputs(x, true, true, cam, {})));
    std::vector<double> all;
    for (auto& v : x) all.insert(all.end(), v.grad().data(), v.grad().data() + v.grad().numel());
    return all;
  };
  const int prev = omp_get_max_threads();
  const std::vector<double> a = grads(1), b = grads(2), c = grads(2);
  omp_set_num_threads(prev);
  EXPECT_EQ(a, b);  // per-intersection slots summed in tile order, camera in fixed blocks
  EXPECT_EQ(b, c);
}

TEST(Rasterize, SteadyStateMakesNoArenaAllocation) {
  const SceneTensors s = random_scene(300, 9, 4, 23, true, 0.1);
  const geom::Camera cam = test_camera(80, 64);
  std::vector<Tensord> in = as_inputs(s);
  Taped tape;
  std::int64_t after_warmup = 0;
  for (int step = 0; step < 4; ++step) {
    tape.reset();
    std::vector<Vard> x;
    for (auto& t : in) x.push_back(tape.input(t));
    tape.backward(ad::sum(render_inputs(x, true, true, cam, {})));
    if (step == 1) after_warmup = tape.arena().system_allocations();
  }
  // Scratch, saved state and gradient slots all live in the tape's arena, reused after the first steps.
  EXPECT_EQ(tape.arena().system_allocations(), after_warmup);
}

// RasterizeOptions::active: tiles no active Gaussian touches are empty; the others are the full render's, with the
// full render's gradients for a loss that reads only them.
TEST(Rasterize, ActiveGaussiansRenderOnlyTheTilesTheyTouch) {
  SceneTensors s = random_scene(60, 1, 3, 29, false, 0.04);
  const geom::Camera cam = test_camera(96, 80);  // 6 × 5 tiles
  const Index n = s.means.shape()[0];
  std::vector<std::uint8_t> active(std::size_t(n), 0);
  for (Index i = 0; i < n; i += 5) active[std::size_t(i)] = 1;
  for (Index i = 0; i < n; ++i) s.features[i * 3 + 2] = active[std::size_t(i)];  // channel 5: Σ w · active
  RasterizeOptions gated;
  gated.active = active;
  gated.background = {0.2, 0.3, 0.4};
  RasterizeOptions full;
  full.background = gated.background;
  const std::vector<double> a = fast_render(s, cam, full), b = fast_render(s, cam, gated);
  const RenderLayout lay{3};
  const int C = lay.channels(), tx = (cam.width + 15) / 16, ty = (cam.height + 15) / 16;
  std::vector<char> tile_on(std::size_t(tx * ty), 0);
  int on = 0, off = 0;
  for (int t = 0; t < tx * ty; ++t) {
    bool same = true, empty = true, reached = false;
    for (int y = (t / tx) * 16; y < std::min(cam.height, (t / tx) * 16 + 16); ++y)
      for (int x = (t % tx) * 16; x < std::min(cam.width, (t % tx) * 16 + 16); ++x)
        for (int c = 0; c < C; ++c) {
          const double v = b[std::size_t((y * cam.width + x) * C + c)];
          same = same && v == a[std::size_t((y * cam.width + x) * C + c)];
          empty = empty && v == (c < 3 ? gated.background[std::size_t(c)] : 0.0);
          reached = reached || (c == lay.feature(2) && a[std::size_t((y * cam.width + x) * C + c)] > 1e-12);
        }
    ASSERT_TRUE(same || empty) << "tile " << t << " is neither the full render nor empty";
    // A tile where an active Gaussian has weight in the full render is rendered.
    EXPECT_TRUE(!reached || (same && !empty)) << "tile " << t;
    tile_on[std::size_t(t)] = same && !empty;
    (same && !empty ? on : off) += 1;
  }
  EXPECT_GT(on, 0);
  EXPECT_GT(off, 0) << "the scene should leave some tiles to skip";
  // Everything active: the full render; nothing active: an empty image.
  const std::vector<std::uint8_t> all(std::size_t(n), 1);  // (active is a view: the vector must outlive it)
  gated.active = all;
  EXPECT_EQ(fast_render(s, cam, gated), a);
  const std::vector<std::uint8_t> none(std::size_t(n), 0);
  gated.active = none;
  const std::vector<double> blank = fast_render(s, cam, gated);
  for (std::size_t k = 0; k < blank.size(); ++k)
    ASSERT_EQ(blank[k], int(k % std::size_t(C)) < 3 ? gated.background[k % std::size_t(C)] : 0.0);
  // Gradients of Σ W ⊙ image with W zero outside the rendered tiles: those of the full render.
  Tensord W(Shape{cam.height, cam.width, C});
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x)
      for (int c = 0; c < C; ++c)
        W[(Index(y) * cam.width + x) * C + c] =
            tile_on[std::size_t((y / 16) * tx + x / 16)] ? std::sin(0.37 * double(y * 131 + x * 7 + c)) : 0.0;
  gated.active = active;
  auto grads = [&](const RasterizeOptions& opt) { return weighted_sum_grads(s, cam, opt, W); };
  const std::vector<double> ga = grads(full), gb = grads(gated);
  ASSERT_EQ(ga.size(), gb.size());
  for (std::size_t k = 0; k < ga.size(); ++k) EXPECT_NEAR(gb[k], ga[k], 1e-12 * (1 + std::abs(ga[k]))) << k;
  const std::vector<std::uint8_t> short_mask(3, 1);
  gated.active = short_mask;
  EXPECT_THROW(fast_render(s, cam, gated), std::invalid_argument);
}

// RasterizeOptions::stop_after_active: a channel only active Gaussians carry is the full render's, bit for bit,
// and so are the gradients of a loss that reads only it; fewer pairs are blended, and RGB changes where Gaussians
// behind a tile's last active one were cut off.
TEST(Rasterize, StopAfterActiveKeepsTheActiveChannelsAndCutsWhatLiesBehind) {
  SceneTensors s = random_scene(80, 1, 3, 31, false, 0.05);
  const geom::Camera cam = test_camera(96, 80);
  const Index n = s.means.shape()[0];
  std::vector<std::uint8_t> active(std::size_t(n), 0);
  for (Index i = 0; i < n; i += 4) active[std::size_t(i)] = 1;
  for (Index i = 0; i < n; ++i) s.features[i * 3 + 2] = active[std::size_t(i)] ? 0.5 + 0.01 * double(i) : 0.0;
  RasterizeOptions gated;
  gated.active = active;
  RasterizeOptions cut = gated;
  cut.stop_after_active = true;
  RasterizeStats sg, sc;
  const std::vector<double> a = fast_render(s, cam, gated, &sg), b = fast_render(s, cam, cut, &sc);
  const RenderLayout lay{3};
  const int C = lay.channels();
  int rgb_changed = 0;
  for (Index p = 0; p < Index(cam.width) * cam.height; ++p) {
    ASSERT_EQ(b[std::size_t(p * C + lay.feature(2))], a[std::size_t(p * C + lay.feature(2))]) << "pixel " << p;
    rgb_changed += b[std::size_t(p * C)] != a[std::size_t(p * C)];
  }
  EXPECT_LT(sc.pairs, sg.pairs);
  EXPECT_GT(rgb_changed, 0) << "the scene should have Gaussians behind the last active one of a tile";
  // Gradients of Σ W ⊙ (the active channel): those of the render that blends every Gaussian.
  Tensord W(Shape{cam.height, cam.width, C});
  for (Index p = 0; p < Index(cam.width) * cam.height; ++p) W[p * C + lay.feature(2)] = std::sin(0.37 * double(p));
  auto grads = [&](const RasterizeOptions& opt) { return weighted_sum_grads(s, cam, opt, W); };
  const std::vector<double> ga = grads(RasterizeOptions{}), gb = grads(cut);
  ASSERT_EQ(ga.size(), gb.size());
  // The inputs in order: means, log_scales, quats, opacities, SH (3 + 3 + 4 + 1 + 3 = 14 values per Gaussian), then
  // the features. An inactive Gaussian's feature value is 0 in that channel, but its gradient is its weight summed
  // over the pixels, without the tiles where it was cut off: the one gradient allowed to differ.
  const std::size_t features = std::size_t(n) * 14;
  ASSERT_EQ(ga.size(), features + std::size_t(n) * 3);
  int cut_off = 0;
  for (std::size_t k = 0; k < ga.size(); ++k) {
    if (k >= features && !active[(k - features) / 3]) {
      cut_off += gb[k] != ga[k];
      continue;
    }
    EXPECT_NEAR(gb[k], ga[k], 1e-12 * (1 + std::abs(ga[k]))) << k;
  }
  EXPECT_GT(cut_off, 0);
  RasterizeOptions orphan;
  orphan.stop_after_active = true;  // nothing to stop after
  EXPECT_THAT(orphan.validate(), ::testing::HasSubstr("stop_after_active needs active"));
}

TEST(Rasterize, RejectsBadShapes) {
  Taped tape;
  Tensord m(Shape{3, 3}), l(Shape{3, 3}), q(Shape{3, 3}), o(Shape{3}), sh(Shape{3, 1, 3});
  GaussianVars<double> g{tape.constant(m), tape.constant(l), tape.constant(q), tape.constant(o), tape.constant(sh), {}};
  EXPECT_THROW(
      {
        try {
          rasterize(g, test_camera(), Vard());
        } catch (const std::invalid_argument& e) {
          EXPECT_THAT(e.what(), ::testing::HasSubstr("quats must be [3, 4], got [3, 3]"));
          throw;
        }
      },
      std::invalid_argument);
  RasterizeOptions bad;
  bad.sh_degree = 5;
  EXPECT_FALSE(bad.validate().empty());
}

}  // namespace
}  // namespace mvhr::splat
