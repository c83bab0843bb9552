// Stage 2's per-view instance maps (rendered, or the 2D masks' regions labelled by the clusters); the "w/o SCL"
// baseline's linking is tested in tests/contrastive/association_test.cc.
#include "train/stage2.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <limits>
#include <numeric>
#include <random>
#include <sstream>

#include "splat/rasterize.h"
#include "tests/train/stage3_fixture.h"
#include "train/stage2_model.h"

namespace mvhr::train {
namespace {

// Gaussians held as constants of `tape` (the tensors must outlive it).
fusion::GaussianParams<float> constant_gaussians(ad::Tapef& tape, const ad::Tensorf& means,
                                                 const ad::Tensorf& log_scales, const ad::Tensorf& quats,
                                                 const ad::Tensorf& opacity_logits, const ad::Tensorf& sh,
                                                 const ad::Tensorf& human) {
  fusion::GaussianParams<float> g;
  g.means = tape.constant(means);
  g.log_scales = tape.constant(log_scales);
  g.quats = tape.constant(quats);
  g.opacity_logits = tape.constant(opacity_logits);
  g.sh = tape.constant(sh);
  g.human = tape.constant(human);
  return g;
}

// Pruned instance maps equal the maps of the full render: source "rendered" (only tiles some Gaussian with h > 0.5
// touches) and "masks" (only tiles some labelled Gaussian touches; the regions' soft IoUs read every label's weight
// over the whole image, so a weight lost outside the rendered tiles would change them).
// "masks" with pruning leaves out, per view, what lies behind every labelled Gaussian, and keeps what lies in
// front. A labelled disc with an opaque unlabelled one behind it (seen from the front) and in front of it (seen from
// behind): from the front its region takes the label; from behind the occluder hides it and the region stays
// unlabelled, pruned or not. Cutting the occluder (a depth from the wrong camera) would label it.
TEST(InstanceMaps, PruningCutsWhatLiesBehindTheLabelsAndKeepsWhatHidesThem) {
  const ad::Index N = 3;
  ad::Tensorf means(ad::Shape{N, 3}), ls(ad::Shape{N, 3}), q(ad::Shape{N, 4}), op(ad::Shape{N, 1}),
      sh(ad::Shape{N, 1, 3}), h(ad::Shape{N, 1});
  const float z[N] = {3, 5, 9}, scale[N] = {0.25f, 0.6f, 1.0f}, opacity[N] = {4, 6, 6};
  for (ad::Index i = 0; i < N; ++i) {
    means[3 * i + 2] = z[i];
    for (int a = 0; a < 3; ++a) ls[3 * i + a] = std::log(scale[i]);
    q[4 * i] = 1;
    op[i] = opacity[i];
    h[i] = i == 0 ? 0.9f : 0.1f;
  }
  const std::vector<std::int32_t> labels = {1, 0, 0};
  ad::Tapef tape;
  auto guard = tape.no_grad();
  const fusion::GaussianParams<float> g = constant_gaussians(tape, means, ls, q, op, sh, h);
  std::vector<ViewData> views(2);
  for (std::size_t v = 0; v < views.size(); ++v) {
    geom::Camera& c = views[v].camera;
    c.width = c.height = 64;
    c.fx = c.fy = 60;
    c.cx = c.cy = 32;
    if (v == 1) {  // at (0, 0, 8), looking back along −z: the disc at depth 5, the occluder at 3, the third behind
      c.R = Eigen::Vector3d(-1, 1, -1).asDiagonal();
      c.t = Eigen::Vector3d(0, 0, 8);
    }
    scene::InstanceMap m = scene::InstanceMap::Zero(64, 64);
    for (int i = 0; i < 64; ++i)
      for (int j = 0; j < 64; ++j)
        if ((i - 31.5) * (i - 31.5) + (j - 31.5) * (j - 31.5) < 36) m(i, j) = 1;
    views[v].instances = m;
  }
  InstanceMapOptions masks;
  masks.min_iou = 0.2;
  masks.depth_tolerance = 0;
  for (double scale : {1.0, 0.25}) {
    masks.render_scale = scale;
    splat::RasterizeStats full, cut;
    for (bool prune : {false, true}) {
      const std::vector<scene::InstanceMap> got =
          render_instance_maps(g, labels, views, masks, prune, prune ? &cut : &full);
      for (int i = 0; i < 64; ++i)
        for (int j = 0; j < 64; ++j) {
          if (views[0].instances(i, j) == 0) continue;
          ASSERT_EQ(got[0](i, j), 1) << "front view, scale " << scale << ", prune " << prune;
          ASSERT_EQ(got[1](i, j), 0) << "back view, scale " << scale << ", prune " << prune;
        }
    }
    // The counts summed over both views: in front all 3 are projected unpruned, only the labelled one pruned; from
    // the back the third lies behind the camera, and the other two are both kept.
    EXPECT_EQ(full.visible, 5) << "scale " << scale;
    EXPECT_EQ(cut.visible, 3) << "scale " << scale;
    EXPECT_LT(cut.pairs, full.pairs) << "scale " << scale;
    EXPECT_GT(cut.pairs, 0) << "scale " << scale;
  }
}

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
  const fusion::GaussianParams<float> g = constant_gaussians(tape, means, ls, q, op, sh, h);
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
  InstanceMapOptions rendered;
  rendered.source = "rendered";
  const std::vector<scene::InstanceMap> full = render_instance_maps(g, labels, views, rendered, false);
  const std::vector<scene::InstanceMap> pruned = render_instance_maps(g, labels, views, rendered, true);
  ASSERT_EQ(full.size(), pruned.size());
  for (std::size_t v = 0; v < full.size(); ++v) {
    EXPECT_GT((full[v].array() > 0).count(), 0) << "some person pixels in view " << v;
    EXPECT_TRUE(full[v] == pruned[v]) << "view " << v;
  }
  // The 2D masks: the rendered persons' pixels, one of them widened by a band at its left so that the region
  // reaches tiles no labelled Gaussian touches, and a region in the background far from both.
  for (std::size_t v = 0; v < views.size(); ++v) {
    scene::InstanceMap m = full[v];
    const int W = views[v].camera.width;
    for (int i = 0; i < m.rows(); ++i)
      for (int j = 0; j < m.cols(); ++j)
        if (full[v](i, j) == 1)
          for (int d = 1; d <= 24 && j - d >= 0; ++d)
            if (m(i, j - d) == 0) m(i, j - d) = 1;
    for (int i = 0; i < 8; ++i)
      for (int j = W - 8; j < W; ++j) m(i, j) = 3;
    views[v].instances = m;
  }
  InstanceMapOptions masks;
  masks.source = "masks";
  for (double scale : {1.0, 0.25})
    for (double tolerance : {0.0, 0.1}) {
      masks.depth_tolerance = tolerance;
      masks.render_scale = scale;
      const std::vector<scene::InstanceMap> a = render_instance_maps(g, labels, views, masks, false);
      const std::vector<scene::InstanceMap> b = render_instance_maps(g, labels, views, masks, true);
      for (std::size_t v = 0; v < a.size(); ++v) {
        EXPECT_GT((a[v].array() > 0).count(), 0) << "some labelled region in view " << v;
        EXPECT_TRUE(a[v] == b[v]) << "masks, view " << v << ", depth tolerance " << tolerance << ", scale " << scale;
      }
    }
  // render_scale: the weights rendered through the resized camera and read bilinearly at the image's pixel
  // centres, against that written out here (source rendered: the map is the thresholded arg-max of those reads).
  for (double scale : {0.5, 0.3}) {
    InstanceMapOptions io = rendered;
    io.render_scale = scale;
    const std::vector<scene::InstanceMap> got = render_instance_maps(g, labels, views, io, false);
    const ad::Index K = 3;  // the human mask and the two persons
    ad::Tensorf onehot(ad::Shape{N, K});
    for (ad::Index t = 0; t < N; ++t) {
      onehot[t * K] = h[t];
      if (labels[std::size_t(t)] > 0) onehot[t * K + labels[std::size_t(t)]] = 1.f;
    }
    splat::RasterizeOptions ro;
    ro.sh_degree = 0;
    for (std::size_t v = 0; v < views.size(); ++v) {
      const int W = views[v].camera.width, H = views[v].camera.height;
      const int Wr = int(std::lround(W * scale)), Hr = int(std::lround(H * scale));
      const geom::Camera small = views[v].camera.resized(Wr, Hr);
      ASSERT_EQ(small.width, Wr);
      ASSERT_NEAR(small.fx, views[v].camera.fx * Wr / W, 1e-9);
      ad::Tapef t2;
      auto g2 = t2.no_grad();
      const ad::Varf out = splat::rasterize<float>(
          {t2.constant(means), t2.constant(ls), t2.constant(q), t2.constant(op), t2.constant(sh), t2.constant(onehot)},
          small, ad::Varf(), ro);
      const ad::Index C = out.shape()[2];
      auto lo = [&](int y, int x, int k) { return out.value()[(ad::Index(y) * Wr + x) * C + 3 + k]; };
      auto read = [&](int i, int j, int k) {
        const double x = std::clamp((j + 0.5) * Wr / W - 0.5, 0.0, double(Wr - 1));
        const double y = std::clamp((i + 0.5) * Hr / H - 0.5, 0.0, double(Hr - 1));
        const int x0 = int(std::floor(x)), y0 = int(std::floor(y));
        const int x1 = std::min(x0 + 1, Wr - 1), y1 = std::min(y0 + 1, Hr - 1);
        const float ax = float(x - x0), ay = float(y - y0);
        return (1 - ay) * ((1 - ax) * lo(y0, x0, k) + ax * lo(y0, x1, k)) +
               ay * ((1 - ax) * lo(y1, x0, k) + ax * lo(y1, x1, k));
      };
      int persons = 0, agree = 0, full_persons = 0;
      for (int i = 0; i < H; ++i)
        for (int j = 0; j < W; ++j) {
          int want = 0;
          if (read(i, j, 0) > float(io.threshold)) {
            float best = 0;
            for (int k = 1; k < K; ++k)
              if (read(i, j, k) > best) best = read(i, j, k), want = k;
          }
          ASSERT_EQ(int(got[v](i, j)), want) << "scale " << scale << ", view " << v << ", pixel " << i << "," << j;
          persons += want > 0;
          agree += want > 0 && int(full[v](i, j)) == want;
          full_persons += full[v](i, j) > 0;
        }
      // source masks: the regions labelled by label_mask_regions from those reads (its soft IoUs need each
      // label's weight summed over the whole image, which render_instance_maps takes from the render directly)
      std::vector<fusion::RowMatrixXf> weights(2, fusion::RowMatrixXf(H, W));
      for (int k = 1; k < K; ++k)
        for (int i = 0; i < H; ++i)
          for (int j = 0; j < W; ++j) weights[std::size_t(k - 1)](i, j) = read(i, j, k);
      InstanceMapOptions mo;
      mo.source = "masks", mo.depth_tolerance = 0, mo.render_scale = scale;
      const scene::InstanceMap want_masks = label_mask_regions(views[v].instances, weights, 0.0);
      EXPECT_GT((want_masks.array() > 0).count(), 0);
      EXPECT_TRUE(render_instance_maps(g, labels, views, mo, true)[v] == want_masks) << "masks, scale " << scale;
      // and the upsampled map is near the one rendered at image resolution (these Gaussians are 1–2 pixels wide: at a
      // lower resolution the rendered boundaries move; masks takes its boundaries from the 2D masks instead)
      EXPECT_GT(persons, 0);
      EXPECT_GT(agree, 0.6 * std::max(persons, full_persons)) << "scale " << scale << ", view " << v;
    }
  }
}

// label_mask_regions against a slow reference: soft IoUs by explicit loops, every injective assignment of
// min(R, P) region–label pairs enumerated, the one with the largest total IoU kept, then pairs with IoU ≤ 0 or
// below min_iou dropped.
TEST(InstanceMaps, MaskRegionsTakeTheLabelsABruteForceAssignmentGives) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<float> U(0, 1);
  const int H = 9, W = 11;
  int checked = 0, labelled = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const int R = 1 + int(rng() % 3), P = 1 + int(rng() % 3);
    const double min_iou = trial % 2 ? 0.15 : 0.0;
    const int ids[3] = {7, 3, 12};  // arbitrary region ids
    scene::InstanceMap regions = scene::InstanceMap::Zero(H, W);
    for (int i = 0; i < H; ++i)
      for (int j = 0; j < W; ++j) {
        // Regions of very different sizes (a large person beside small ones); 0 = background.
        const float x = U(rng);
        const int r = x < 0.3f ? 0 : x < 0.8f ? 1 : x < 0.92f ? 2 : 3;
        regions(i, j) = std::uint16_t(r == 0 || r > R ? 0 : ids[r - 1]);
      }
    std::vector<fusion::RowMatrixXf> w(std::size_t(P), fusion::RowMatrixXf::Zero(H, W));
    for (int k = 0; k < P; ++k) {
      const int favourite = int(rng() % 3);  // each label leans towards one region
      for (int i = 0; i < H; ++i)
        for (int j = 0; j < W; ++j)
          if (U(rng) < 0.7f) w[std::size_t(k)](i, j) = U(rng) * (regions(i, j) == ids[favourite] ? 1.f : 0.3f);
    }
    if (trial % 5 == 0) w[0].setZero();  // a label with no weight at all labels nothing
    // Reference.
    std::vector<int> present;
    for (int r = 0; r < R; ++r)
      if ((regions.array() == ids[r]).any()) present.push_back(r);
    auto iou = [&](int r, int k) {
      double in = 0, area = 0, tot = 0;
      for (int i = 0; i < H; ++i)
        for (int j = 0; j < W; ++j) {
          tot += w[std::size_t(k)](i, j);
          if (regions(i, j) == ids[r]) area += 1, in += w[std::size_t(k)](i, j);
        }
      return in / (area + tot - in);
    };
    std::vector<int> labels(static_cast<std::size_t>(P));
    std::iota(labels.begin(), labels.end(), 0);
    std::vector<int> best_of(present.size(), -1);
    double best = -1;
    const std::size_t n = std::min(present.size(), labels.size());
    std::sort(labels.begin(), labels.end());
    std::vector<int> perm(present.size());
    std::iota(perm.begin(), perm.end(), 0);
    // Every injective pairing: permute the regions against the sorted labels, and the labels too.
    do {
      std::vector<int> lp = labels;
      do {
        double total = 0;
        for (std::size_t a = 0; a < n; ++a) total += iou(present[std::size_t(perm[a])], lp[a]);
        if (total > best + 1e-12) {
          best = total;
          std::fill(best_of.begin(), best_of.end(), -1);
          for (std::size_t a = 0; a < n; ++a) best_of[std::size_t(perm[a])] = lp[a];
        }
      } while (std::next_permutation(lp.begin(), lp.end()));
    } while (std::next_permutation(perm.begin(), perm.end()));
    scene::InstanceMap expected = scene::InstanceMap::Zero(H, W);
    for (std::size_t a = 0; a < present.size(); ++a) {
      const int k = best_of[a];
      if (k < 0) continue;
      const double o = iou(present[a], k);
      if (o <= 0 || o < min_iou) continue;
      ++labelled;
      for (int i = 0; i < H; ++i)
        for (int j = 0; j < W; ++j)
          if (regions(i, j) == ids[present[a]]) expected(i, j) = std::uint16_t(k + 1);
    }
    const scene::InstanceMap got = label_mask_regions(regions, w, min_iou);
    EXPECT_TRUE(got == expected) << "trial " << trial << " (R " << R << ", P " << P << ")";
    ++checked;
  }
  EXPECT_EQ(checked, 200);
  EXPECT_GT(labelled, 150) << "the trials must label regions";

  // Region ids carry nothing: renumbering them gives the same labels.
  scene::InstanceMap a = scene::InstanceMap::Zero(4, 6), b = a;
  a.block(0, 0, 4, 3).setConstant(2);
  a.block(0, 3, 4, 3).setConstant(9);
  b.block(0, 0, 4, 3).setConstant(40);
  b.block(0, 3, 4, 3).setConstant(1);
  std::vector<fusion::RowMatrixXf> w2(2, fusion::RowMatrixXf::Zero(4, 6));
  w2[0].block(0, 3, 4, 3).setConstant(0.8f);  // label 1 over the right half
  w2[1].block(0, 0, 4, 2).setConstant(0.5f);  // label 2 over part of the left half
  const scene::InstanceMap la = label_mask_regions(a, w2, 0), lb = label_mask_regions(b, w2, 0);
  EXPECT_TRUE(la == lb);
  EXPECT_EQ(la(0, 0), 2);
  EXPECT_EQ(la(0, 5), 1);
  EXPECT_THROW(label_mask_regions(a, {fusion::RowMatrixXf::Zero(3, 6)}, 0), std::invalid_argument);
}

// The depth check: the overlaps alone give the large near region the far person's cluster (its blur spreads over
// both regions); with the regions' and the clusters' depths each region takes the cluster at its depth. A region
// without a depth is not checked.
TEST(InstanceMaps, TheDepthCheckKeepsRegionsWithTheClusterAtTheirDepth) {
  scene::InstanceMap regions = scene::InstanceMap::Zero(10, 14);
  regions.block(0, 0, 10, 10).setConstant(4);  // A: 100 px, 3 units away
  regions.block(0, 10, 10, 4).setConstant(8);  // B: 40 px, 5 units away
  std::vector<fusion::RowMatrixXf> w(2, fusion::RowMatrixXf::Zero(10, 14));
  w[0].setConstant(0.5f);                     // label 1 (5 units away) blurred over both
  w[1].block(0, 5, 10, 5).setConstant(0.6f);  // label 2 (3 units away) over half of A
  w[1].block(0, 10, 10, 4).setConstant(0.3f);
  const scene::InstanceMap plain = label_mask_regions(regions, w, 0);
  EXPECT_EQ(plain(0, 0), 1);
  EXPECT_EQ(plain(0, 13), 2);
  MaskDepths d;
  d.region = {{4, 3.0}, {8, 5.0}};
  d.label = {5.0, 3.0};
  d.tolerance = 0.1;
  const scene::InstanceMap checked = label_mask_regions(regions, w, 0, d);
  EXPECT_EQ(checked(0, 0), 2);
  EXPECT_EQ(checked(0, 13), 1);
  d.region = {{4, std::numeric_limits<double>::quiet_NaN()}, {8, 5.0}};
  EXPECT_TRUE(label_mask_regions(regions, w, 0, d) == checked) << "B's check alone decides";
  d.region.clear();
  EXPECT_TRUE(label_mask_regions(regions, w, 0, d) == plain);
  d.label = {5.0};
  EXPECT_THROW(label_mask_regions(regions, w, 0, d), std::invalid_argument);
}

// A view whose image holds a "person" on grey and Gaussians that render it blurred and 2 px off: the rendered map
// spills over the region's edges; instance_maps.source "masks" labels exactly the 2D region.
TEST(InstanceMaps, MasksLabelTheRegionsTheBlurredRenderSpillsOver) {
  const int S = 64, r0 = 12, r1 = 52, c0 = 24, c1 = 40;  // person: rows [r0, r1), columns [c0, c1)
  ViewData v;
  geom::Camera& cam = v.camera;
  cam.name = "cam";
  cam.width = cam.height = S;
  cam.fx = cam.fy = S;
  cam.cx = cam.cy = S / 2.0;
  v.image = ad::Tensorf(ad::Shape{S * S, 3});
  scene::InstanceMap truth = scene::InstanceMap::Zero(S, S);
  for (int i = 0; i < S; ++i)
    for (int j = 0; j < S; ++j) {
      const bool person = i >= r0 && i < r1 && j >= c0 && j < c1;
      truth(i, j) = person ? 5 : 0;
      for (int c = 0; c < 3; ++c) v.image[(i * S + j) * 3 + c] = person ? (c == 0 ? 0.9f : 0.1f) : 0.5f;
    }
  v.instances = truth;
  v.instances.block(2, 2, 4, 6).setConstant(9);  // a region no labelled Gaussian renders over
  std::vector<float> means, ls, q, op, sh, h;
  std::vector<std::int32_t> labels;
  auto add = [&](double u, double w, double z, double sigma_px, bool person) {
    means.insert(means.end(), {float((u - cam.cx) * z / cam.fx), float((w - cam.cy) * z / cam.fy), float(z)});
    const float s = std::log(float(sigma_px * z / cam.fx));
    ls.insert(ls.end(), {s, s, s});
    q.insert(q.end(), {1, 0, 0, 0});
    op.push_back(4);
    sh.insert(sh.end(), {0.5f, 0.5f, 0.5f});
    h.push_back(person ? 1.f : 0.f);
    labels.push_back(person ? 1 : 0);
  };
  for (int i = 2; i < S; i += 4)
    for (int j = 2; j < S; j += 4) add(j, i, 4.0, 2.0, false);  // background wall
  for (int i = r0 + 2; i < r1; i += 4)
    for (int j = c0 + 2; j < c1; j += 4) add(j + 2.0, i, 3.0, 3.5, true);  // the person, blurred and shifted
  const ad::Index N = ad::Index(h.size());
  const ad::Tensorf tm(ad::Shape{N, 3}, means), tl(ad::Shape{N, 3}, ls), tq(ad::Shape{N, 4}, q),
      to(ad::Shape{N, 1}, op), ts(ad::Shape{N, 1, 3}, sh), th(ad::Shape{N, 1}, h);
  ad::Tapef tape;
  auto guard = tape.no_grad();
  const fusion::GaussianParams<float> g = constant_gaussians(tape, tm, tl, tq, to, ts, th);
  auto iou = [&](const scene::InstanceMap& m) {
    double in = 0, un = 0;
    for (int i = 0; i < S; ++i)
      for (int j = 0; j < S; ++j) {
        in += m(i, j) == 1 && truth(i, j) > 0;
        un += m(i, j) > 0 || truth(i, j) > 0;
      }
    return in / un;
  };
  InstanceMapOptions plain, low, masks;
  plain.source = low.source = "rendered";
  low.threshold = 0.2;
  const scene::InstanceMap rendered = render_instance_maps(g, labels, {v}, plain)[0];
  const double iou_plain = iou(rendered), iou_low = iou(render_instance_maps(g, labels, {v}, low)[0]);
  EXPECT_GT(iou_plain, 0.4);
  EXPECT_LT(iou_plain, 0.8) << "the blurred render spills over the region";
  EXPECT_LT(iou_low, iou_plain) << "a lower threshold widens the spill";
  EXPECT_TRUE(rendered == render_instance_maps(g, labels, {v}, plain, false)[0]) << "pruning keeps the map";
  EXPECT_TRUE(render_instance_maps(g, labels, {v}, low)[0] == render_instance_maps(g, labels, {v}, low, false)[0])
      << "pruning keeps the map at a threshold below 0.5 too";
  const scene::InstanceMap m = render_instance_maps(g, labels, {v}, masks)[0];
  EXPECT_TRUE(m == (truth.array() > 0).cast<std::uint16_t>().matrix())
      << "the person's region takes label 1 exactly, the other region nothing";
  // Without any labelled token the region stays unlabelled.
  std::vector<std::int32_t> none(labels.size(), 0);
  EXPECT_EQ((render_instance_maps(g, none, {v}, masks)[0].array() > 0).count(), 0);
  InstanceMapOptions bad;
  bad.source = "segmenter";
  EXPECT_THROW(render_instance_maps(g, labels, {v}, bad), std::invalid_argument);
}

// Stopped after 7 of 12 steps and resumed, stage 2 ends with the same parameters, optimiser state and log as an
// unbroken run (the tiny set and stage-1 checkpoint of the stage-3 tests).
TEST(Stage2, ResumedRunEndsWithTheSameParametersAsAnUnbrokenOne) {
  const Fixture& f = fixture();
  const std::string out = tmp("stage2_resume");
  fs::remove_all(out);
  auto options = [&](const std::string& name) {
    Stage2Options o = tiny_stage2_options(f.data, f.stage1_ckpt, out, name);
    o.loss.ramp_steps = 4;
    o.train.steps = 12;
    o.train.lr = 1e-2;
    o.train.log_every = 1;
    return o;
  };
  const Stage2Options a = options("unbroken"), b = options("broken");
  EXPECT_EQ(run_stage2(a, to_yaml(a), false).steps_done, 12);
  const Stage2Result b1 = run_stage2(b, to_yaml(b), false, 7);
  EXPECT_TRUE(b1.interrupted);
  EXPECT_EQ(b1.steps_done, 7);
  EXPECT_FALSE(run_stage2(b, to_yaml(b), true).interrupted);
  const ad::Checkpoint ca = ad::Checkpoint::load(out + "/unbroken/checkpoint.ckpt"),
                       cb = ad::Checkpoint::load(out + "/broken/checkpoint.ckpt");
  ASSERT_EQ(ca.tensors().size(), cb.tensors().size());
  double moved = 0;
  for (const auto& [name, t] : ca.tensors()) {
    ASSERT_TRUE(cb.has(name)) << name;
    const ad::CheckpointTensor& u = cb.tensors().at(name);
    EXPECT_EQ(t.shape, u.shape) << name;
    EXPECT_TRUE(t.data == u.data) << name << ": differs after the resume";
    if (name.rfind("optim/embed_mlp.", 0) == 0 && name.find("/exp_avg_sq") == std::string::npos) {
      const ad::Tensorf m = ca.get<float>(name);
      for (ad::Index i = 0; i < m.numel(); ++i) moved += std::abs(double(m[i]));
    }
  }
  EXPECT_GT(moved, 1e-6) << "the embedding network took gradient steps (its Adam first moments)";
  auto losses = [](const std::string& path) {
    std::vector<double> v;
    std::istringstream in(read_file(path));
    for (std::string line; std::getline(in, line);) {
      const nlohmann::json j = nlohmann::json::parse(line);
      if (j.contains("loss")) v.push_back(j["loss"].get<double>());
    }
    return v;
  };
  EXPECT_EQ(losses(out + "/unbroken/log.jsonl"), losses(out + "/broken/log.jsonl"));
  fs::remove_all(out);
}

}  // namespace
}  // namespace mvhr::train
