#include "train/stage2_model.h"

#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <numeric>
#include <random>
#include <set>

#include "autodiff/checkpoint.h"
#include "autodiff/ops.h"
#include "contrastive/association.h"
#include "contrastive/prototype_loss.h"
#include "eval/metrics.h"
#include "fusion/reproject.h"
#include "smpl/model_io.h"
#include "splat/rasterize.h"
#include "train/run_dir.h"
#include "train/run_record.h"
#include "train/trainer.h"
#include "util/atomic_file.h"
#include "util/hungarian.h"
#include "util/log.h"
#include "util/text.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

// For the instance maps, tokens just below τ_h (silhouette borders) take the label of the nearest clustered token
// within the link radius; the rendered human mask decides where a person is.
static std::vector<std::int32_t> spread_labels(const Stage2Scene& c, const Stage2Forward& F,
                                               const std::vector<std::int32_t>& labels,
                                               const std::vector<std::int32_t>& cl, double link_radius, double tau_h) {
  std::vector<std::int32_t> out = labels;
  const Index T = c.s1.f.rows();
  const float r2 = float(link_radius * link_radius);
  for (Index t = 0; t < T; ++t) {
    if (out[std::size_t(t)] > 0 || F.g.human.value()[t] < 0.5f * float(tau_h)) continue;
    float best = r2;
    for (std::size_t k = 0; k < F.human.size(); ++k) {
      if (cl[k] <= 0) continue;
      const Index u = F.human[k];
      float d2 = 0;
      for (int a = 0; a < 3; ++a)
        d2 += (c.s1.p[t * 3 + a] - c.s1.p[u * 3 + a]) * (c.s1.p[t * 3 + a] - c.s1.p[u * 3 + a]);
      if (d2 < best) best = d2, out[std::size_t(t)] = cl[k];
    }
  }
  return out;
}

// The soft IoU Σ_region L_k / (area + Σ_all L_k − Σ_region L_k) rather than the mean of L_k over the region: a
// small region beside a large person would otherwise take that person's cluster from the blur around it.
// weight(i, j, k) is label k + 1's weight at pixel (i, j), read at the regions' pixels only; total[k] its sum over
// the whole image.
template <class Weight>
scene::InstanceMap label_regions(const scene::InstanceMap& regions, int P, const Weight& weight,
                                 const Eigen::VectorXd& total, double min_iou, const MaskDepths& depths) {
  const Index H = regions.rows(), W = regions.cols();
  // mask id → row of the regions present, in increasing id order (a table over the ids: one lookup per pixel)
  std::vector<int> region(std::size_t(regions.size() > 0 ? regions.maxCoeff() : 0) + 1, -1);
  for (Index k = 0; k < regions.size(); ++k)
    if (regions.data()[k] > 0) region[regions.data()[k]] = -2;  // present
  std::vector<int> ids;
  for (std::size_t id = 1; id < region.size(); ++id)
    if (region[id] == -2) region[id] = int(ids.size()), ids.push_back(int(id));
  scene::InstanceMap map = scene::InstanceMap::Zero(H, W);
  if (ids.empty() || P == 0) return map;
  const int R = int(ids.size());
  Eigen::MatrixXd inside = Eigen::MatrixXd::Zero(R, P);
  Eigen::VectorXd area = Eigen::VectorXd::Zero(R);
  for (Index i = 0; i < H; ++i)
    for (Index j = 0; j < W; ++j) {
      const int id = regions(i, j);
      if (id == 0) continue;
      const int r = region[std::size_t(id)];
      area[r] += 1;
      for (int k = 0; k < P; ++k) inside(r, k) += weight(int(i), int(j), k);
    }
  if (depths.tolerance > 0 && depths.label.size() != std::size_t(P))
    throw std::invalid_argument("label_mask_regions: " + std::to_string(depths.label.size()) + " label depths for " +
                                std::to_string(P) + " labels");
  Eigen::MatrixXd iou(R, P);
  for (int r = 0; r < R; ++r)
    for (int k = 0; k < P; ++k) {
      iou(r, k) = inside(r, k) / (area[r] + total[k] - inside(r, k));
      if (depths.tolerance <= 0) continue;
      const auto it = depths.region.find(ids[std::size_t(r)]);
      const double zk = depths.label[std::size_t(k)];
      if (it == depths.region.end() || !std::isfinite(it->second) || !std::isfinite(zk)) continue;
      const double d = (it->second - zk) / (depths.tolerance * it->second);
      iou(r, k) *= std::exp(-0.5 * d * d);
    }
  const std::vector<int> match = hungarian(-iou);
  std::vector<std::uint16_t> label(region.size(), 0);  // mask id → cluster (0: none)
  for (int r = 0; r < R; ++r) {
    const int k = match[std::size_t(r)];
    if (k >= 0 && iou(r, k) > 0 && iou(r, k) >= min_iou) label[std::size_t(ids[std::size_t(r)])] = std::uint16_t(k + 1);
  }
  for (Index k = 0; k < regions.size(); ++k) map.data()[k] = label[regions.data()[k]];
  return map;
}

scene::InstanceMap label_mask_regions(const scene::InstanceMap& regions,
                                      const std::vector<fusion::RowMatrixXf>& weights, double min_iou,
                                      const MaskDepths& depths) {
  const Index H = regions.rows(), W = regions.cols();
  const int P = int(weights.size());
  for (int k = 0; k < P; ++k)
    if (weights[std::size_t(k)].rows() != H || weights[std::size_t(k)].cols() != W)
      throw std::invalid_argument("label_mask_regions: label " + std::to_string(k + 1) + "'s weights are " +
                                  std::to_string(weights[std::size_t(k)].cols()) + "x" +
                                  std::to_string(weights[std::size_t(k)].rows()) + ", the instance mask " +
                                  std::to_string(W) + "x" + std::to_string(H));
  Eigen::VectorXd total(P);
  for (int k = 0; k < P; ++k) total[k] = weights[std::size_t(k)].cast<double>().sum();
  return label_regions(
      regions, P, [&](int i, int j, int k) { return weights[std::size_t(k)](i, j); }, total, min_iou, depths);
}

// The depths label_mask_regions compares, in view v's estimated camera: per region the median backbone depth Z
// over the feature pixels whose image point lies in it, per label the median camera depth of its Gaussians' means.
static MaskDepths mask_depths(const fusion::GaussianParams<float>& g, const std::vector<std::int32_t>& labels, int P,
                              const ViewData& v, double tolerance) {
  MaskDepths d;
  d.tolerance = tolerance;
  auto median = [](std::vector<double>& x) {
    if (x.empty()) return std::numeric_limits<double>::quiet_NaN();
    std::nth_element(x.begin(), x.begin() + std::ptrdiff_t(x.size() / 2), x.end());
    return x[x.size() / 2];
  };
  const int w = v.feature_width, h = v.feature_height;
  if (w > 0 && h > 0 && v.depth.size() == std::size_t(w) * std::size_t(h)) {
    std::map<int, std::vector<double>> z;
    for (int i = 0; i < h; ++i)
      for (int j = 0; j < w; ++j) {
        const int y = std::min(v.camera.height - 1, int((i + 0.5) * v.camera.height / h));
        const int x = std::min(v.camera.width - 1, int((j + 0.5) * v.camera.width / w));
        const int id = v.instances(y, x);
        if (id > 0) z[id].push_back(double(v.depth[std::size_t(i) * std::size_t(w) + std::size_t(j)]));
      }
    for (auto& [id, zs] : z) d.region[id] = median(zs);
  }
  std::vector<std::vector<double>> zl(static_cast<std::size_t>(P));
  const float* m = g.means.value().data();
  for (std::size_t t = 0; t < labels.size(); ++t) {
    if (labels[t] <= 0) continue;
    const Eigen::Vector3d p(m[3 * t], m[3 * t + 1], m[3 * t + 2]);
    zl[std::size_t(labels[t] - 1)].push_back((v.camera.R * p + v.camera.t).z());
  }
  for (auto& zs : zl) d.label.push_back(median(zs));
  return d;
}

// Renders the one-hot of the token labels (0 = none) with the colour pass's weights; per pixel the arg-max where the
// rendered human mask exceeds the threshold t (source "rendered"), or labels the regions of the view's 2D instance
// mask (source "masks", label_mask_regions). With `prune` only the tiles that can matter are rendered, and the maps
// are the same: "masks": a label's weight is exactly 0 in a tile no Gaussian with a label touches, so only the
// tiles labelled Gaussians touch are rendered, each only up to its last labelled Gaussian front to back (every
// Gaussian in front composited, occluders included; those behind cannot change a label's weight); "rendered", at
// image resolution only: the mask at a pixel is Σ w_i h_i with Σ w_i ≤ 1, so it cannot pass t in a tile whose
// Gaussians all have h ≤ t, and only tiles some Gaussian with h > t − 1e-4 touches are rendered (the margin covers
// float rounding). (Below image resolution a pixel's bilinear read mixes render pixels of neighbouring tiles, so
// "rendered" renders every tile there.)
std::vector<scene::InstanceMap> render_instance_maps(const fusion::GaussianParams<float>& g,
                                                     const std::vector<std::int32_t>& labels,
                                                     const std::vector<ViewData>& views, const InstanceMapOptions& io,
                                                     bool prune, splat::RasterizeStats* stats) {
  const Index T = g.human.shape()[0];
  if (labels.size() != std::size_t(T))
    throw std::invalid_argument("render_instance_maps: " + std::to_string(labels.size()) + " labels for " +
                                std::to_string(T) + " tokens");
  const int P = labels.empty() ? 0 : std::max(0, int(*std::max_element(labels.begin(), labels.end())));
  const bool from_masks = io.source == "masks";
  if (!from_masks && io.source != "rendered")
    throw std::invalid_argument("render_instance_maps: instance_maps.source is '" + io.source +
                                "', expected rendered or masks");
  const float threshold = float(io.threshold);
  Tensorf onehot(ad::Shape{T, P + 1});
  for (Index t = 0; t < T; ++t) {
    onehot[t * onehot.cols()] = g.human.value()[t];  // channel 0: the human mask
    if (labels[std::size_t(t)] > 0) onehot[t * onehot.cols() + labels[std::size_t(t)]] = 1.f;
  }
  std::vector<std::uint8_t> active;
  splat::RasterizeOptions ro;
  ro.sh_degree = 0;  // the colour is not read: the weights do not depend on it
  if (prune && (from_masks || io.render_scale >= 1)) {
    active.resize(std::size_t(T));
    for (Index t = 0; t < T; ++t)
      active[std::size_t(t)] = from_masks ? labels[std::size_t(t)] > 0 : g.human.value()[t] > threshold - 1e-4f;
    ro.active = active;
    // "masks" reads only the label channels, which only labelled Gaussians carry: each tile stops at its last
    // labelled Gaussian (what lies behind it cannot change a label's weight).
    ro.stop_after_active = from_masks;
  }
  // "masks" with prune: per view, the Gaussians whose depth lies beyond every labelled one's come after all of them
  // in every tile's front-to-back list, so each tile stops before them; they are left out before the projection.
  // The margin keeps those the rasterizer's float depth could still order before a labelled Gaussian.
  const bool cut_behind = from_masks && !active.empty();
  std::vector<Index> keep;
  Tensorf sub[6];
  std::vector<std::uint8_t> sub_active;
  auto gather = [&](ad::TensorRef<float> x, Tensorf& out) {
    const Index row = T > 0 ? x.numel() / T : 0;
    std::vector<Index> dims;
    for (int a = 0; a < x.shape().rank(); ++a) dims.push_back(a == 0 ? Index(keep.size()) : x.shape()[a]);
    const ad::Shape shape(dims);
    if (out.shape() != shape) out = Tensorf(shape);
    for (std::size_t k = 0; k < keep.size(); ++k)
      std::copy_n(x.data() + keep[k] * row, row, out.data() + Index(k) * row);
  };
  std::vector<scene::InstanceMap> maps;
  // Each view on a tape of its own, reset between views, so the renders reuse one arena.
  ad::Tapef local;
  for (const ViewData& v : views) {
    local.reset();
    auto guard = local.no_grad();
    splat::RasterizeOptions rv = ro;
    ad::TensorRef<float> in[6] = {g.means.value(),          g.log_scales.value(), g.quats.value(),
                                  g.opacity_logits.value(), g.sh.value(),         onehot.ref()};
    if (cut_behind) {
      const Eigen::Matrix3d& R = v.camera.R;
      const Eigen::Vector3d& tc = v.camera.t;
      const float* m = g.means.value().data();
      auto depth = [&](Index t) {
        return R(2, 0) * m[3 * t] + R(2, 1) * m[3 * t + 1] + R(2, 2) * m[3 * t + 2] + tc.z();
      };
      double zmax = -std::numeric_limits<double>::infinity();
      for (Index t = 0; t < T; ++t)
        if (active[std::size_t(t)]) zmax = std::max(zmax, depth(t));
      const double limit = zmax + 1e-4 * std::abs(zmax) + 1e-6;
      keep.clear();
      for (Index t = 0; t < T; ++t)
        if (depth(t) <= limit) keep.push_back(t);
      if (!keep.empty()) {
        for (int a = 0; a < 6; ++a) gather(in[a], sub[a]), in[a] = sub[a].ref();
        sub_active.resize(keep.size());
        for (std::size_t k = 0; k < keep.size(); ++k) sub_active[k] = active[std::size_t(keep[k])];
        rv.active = sub_active;
      }
    }
    const int H = v.camera.height, W = v.camera.width;
    // Rendered at Wr × Hr (render_scale), read at image resolution through bilinear weights (pixel centres: the
    // image's pixel j sits at (j + ½)·Wr/W − ½ in the render; at scale 1 that is pixel j itself).
    const int Wr = std::max(1, int(std::lround(W * io.render_scale)));
    const int Hr = std::max(1, int(std::lround(H * io.render_scale)));
    const bool same = Wr == W && Hr == H;
    splat::RasterizeStats vs;
    const Varf out = splat::rasterize<float>({local.constant(in[0]), local.constant(in[1]), local.constant(in[2]),
                                              local.constant(in[3]), local.constant(in[4]), local.constant(in[5])},
                                             same ? v.camera : v.camera.resized(Wr, Hr), Varf(), rv, &vs);
    if (stats) {
      stats->visible += vs.visible;
      stats->intersections += vs.intersections;
      stats->pairs += vs.pairs;
    }
    const Index C = out.shape()[2];
    struct Tap {
      int a, b;
      float t;  // (1 − t)·[a] + t·[b]
    };
    auto taps = [](int n, int nr) {
      std::vector<Tap> r(static_cast<std::size_t>(n));
      for (int j = 0; j < n; ++j) {
        if (n == nr) {
          r[std::size_t(j)] = {j, j, 0.f};
          continue;
        }
        const double x = std::clamp((j + 0.5) * nr / n - 0.5, 0.0, double(nr - 1));
        const int a = std::min(int(x), nr - 1);
        r[std::size_t(j)] = {a, std::min(a + 1, nr - 1), float(x - a)};
      }
      return r;
    };
    const std::vector<Tap> tx = taps(W, Wr), ty = taps(H, Hr);
    const float* o = out.value().data();
    // Pixel (i, j) of the image: channel 3 of the render is the human mask, 3 + k label k's rendered weight.
    auto at = [&](int i, int j, int k) {
      auto px = [&](int y, int x) { return o[(Index(y) * Wr + x) * C + 3 + k]; };
      if (same) return px(i, j);
      const Tap& X = tx[std::size_t(j)];
      const Tap& Y = ty[std::size_t(i)];
      return (1 - Y.t) * ((1 - X.t) * px(Y.a, X.a) + X.t * px(Y.a, X.b)) +
             Y.t * ((1 - X.t) * px(Y.b, X.a) + X.t * px(Y.b, X.b));
    };
    scene::InstanceMap map = scene::InstanceMap::Zero(H, W);
    if (from_masks) {
      if (v.instances.rows() != H || v.instances.cols() != W)
        throw std::invalid_argument("render_instance_maps: view " + v.camera.name + "'s instance mask is " +
                                    std::to_string(v.instances.cols()) + "x" + std::to_string(v.instances.rows()) +
                                    ", the camera " + std::to_string(W) + "x" + std::to_string(H));
      // Each label's total weight over the image as the bilinear reads add it up: Σ_y Σ_x L(y, x) · cy[y] · cx[x],
      // cx[x] the sum of the coefficients pixel columns give render column x (1 each at scale 1).
      std::vector<double> cx(std::size_t(Wr), 0.0), cy(std::size_t(Hr), 0.0);
      for (const Tap& t : tx) cx[std::size_t(t.a)] += 1 - t.t, cx[std::size_t(t.b)] += t.t;
      for (const Tap& t : ty) cy[std::size_t(t.a)] += 1 - t.t, cy[std::size_t(t.b)] += t.t;
      Eigen::VectorXd total = Eigen::VectorXd::Zero(P);
      for (int y = 0; y < Hr; ++y)
        for (int x = 0; x < Wr; ++x)
          for (int k = 1; k <= P; ++k)
            total[k - 1] += double(o[(Index(y) * Wr + x) * C + 3 + k]) * cy[std::size_t(y)] * cx[std::size_t(x)];
      MaskDepths depths;
      if (io.depth_tolerance > 0) depths = mask_depths(g, labels, P, v, io.depth_tolerance);
      map = label_regions(
          v.instances, P, [&](int i, int j, int k) { return at(i, j, k + 1); }, total, io.min_iou, depths);
    } else if (P > 0) {
      for (int i = 0; i < H; ++i)
        for (int j = 0; j < W; ++j) {
          if (at(i, j, 0) <= threshold) continue;
          int best = 0;
          float bv = 0;
          for (int k = 1; k <= P; ++k)
            if (at(i, j, k) > bv) bv = at(i, j, k), best = k;
          map(i, j) = std::uint16_t(best);
        }
    }
    maps.push_back(std::move(map));
  }
  return maps;
}

SceneInstances scene_instances(ad::Tapef& tape, const Stage2Model& m, const Stage2Scene& c, const InstanceOptions& o,
                               Stage2Forward* forward_out, const std::vector<std::int32_t>* given) {
  tape.reset();
  auto guard = tape.no_grad();
  const Stage2Forward F = stage2_forward(tape, m, c);
  if (forward_out) *forward_out = F;
  const Index T = c.s1.f.rows(), D = F.e.shape()[1];
  SceneInstances r;
  if (given) {
    if (given->size() != std::size_t(T))
      throw std::invalid_argument("scene_instances: " + std::to_string(given->size()) + " given labels for " +
                                  std::to_string(T) + " tokens");
    r.labels = *given;
    r.view_maps = render_instance_maps(F.g, r.labels, c.s1.sample.views, o.instance_maps, true, &r.map_stats);
    return r;
  }
  r.labels.assign(std::size_t(T), 0);
  Eigen::MatrixXf e(Index(F.human.size()), D);
  Eigen::MatrixX3f x(Index(F.human.size()), 3);
  Eigen::VectorXf w(Index(F.human.size()));
  for (std::size_t k = 0; k < F.human.size(); ++k) {
    const Index t = F.human[k];
    for (Index d = 0; d < D; ++d) e(Index(k), d) = F.e.value()[t * D + d];
    for (int a = 0; a < 3; ++a) x(Index(k), a) = c.s1.p[t * 3 + a];
    w[Index(k)] = F.g.human.value()[t];
  }
  std::vector<std::int32_t> cl = contrastive::cluster_embeddings(e, x, w, o.cluster);
  if (o.cluster.merge_radius > 0) {
    std::vector<Eigen::Matrix3d> rotations;
    for (const ViewData& v : c.s1.sample.views) rotations.push_back(v.camera.R);
    Eigen::Vector3d up;
    try {
      up = contrastive::up_from_cameras(rotations);
    } catch (const std::invalid_argument& e) {
      throw std::runtime_error(c.s1.sample.dir + ": cluster.merge_radius needs the cameras' up direction: " + e.what() +
                               "; set cluster.merge_radius: 0 for this capture");
    }
    cl = contrastive::merge_stacked_clusters(cl, x, w, up, o.cluster.merge_radius);
  }
  int P = 0;
  for (std::size_t k = 0; k < F.human.size(); ++k) {
    r.labels[std::size_t(F.human[k])] = cl[k];
    P = std::max(P, int(cl[k]));
  }
  r.view_maps =
      render_instance_maps(F.g, spread_labels(c, F, r.labels, cl, o.cluster.link_radius, m.spec.sampling.tau_h),
                           c.s1.sample.views, o.instance_maps, true, &r.map_stats);
  return r;
}

}  // namespace mvhr::train
