// A slow, obviously correct 3DGS reference rasterizer for the tests: double precision, no tiles, no boxes; every
// pixel loops over all Gaussians in (depth, index) order. Written independently of the rasterizer in splat/ (Eigen
// quaternions, Eigen inverses, geom::perturb_camera, the 3DGS SH formula spelled out) and with its own constants,
// taken from their sources below, never from splat/'s headers.
#pragma once

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <random>
#include <vector>

#include "autodiff/tensor.h"
#include "geom/camera.h"
#include "geom/projection.h"
#include "splat/rasterize.h"  // RasterizeOptions only

namespace mvhr::splat::testing {

// The constants, from the literature and the reference implementations the rasterizer follows.
namespace ref {
// Real spherical harmonics up to degree 3 with the signs of the 3DGS code (Kerbl et al. 2023,
// utils/sh_utils.py; the normalisations of Sloan, "Stupid Spherical Harmonics (SH) Tricks", 2008, appendix A2):
// Y_0 = 1 / (2√π); Y_1 = √3 / (2√π); Y_2: √15 / (2√π), √5 / (4√π), √15 / (4√π); Y_3: √(35/2) / (4√π),
// √105 / (2√π), √(21/2) / (4√π), √7 / (4√π), √105 / (4√π).
inline const double kSqrtPi = std::sqrt(M_PI);
inline const double kC0 = 1 / (2 * kSqrtPi);
inline const double kC1 = std::sqrt(3.0) / (2 * kSqrtPi);
inline const double kC2[5] = {std::sqrt(15.0) / (2 * kSqrtPi), -std::sqrt(15.0) / (2 * kSqrtPi),
                              std::sqrt(5.0) / (4 * kSqrtPi), -std::sqrt(15.0) / (2 * kSqrtPi),
                              std::sqrt(15.0) / (4 * kSqrtPi)};
inline const double kC3[7] = {-std::sqrt(35.0 / 2) / (4 * kSqrtPi), std::sqrt(105.0) / (2 * kSqrtPi),
                              -std::sqrt(21.0 / 2) / (4 * kSqrtPi), std::sqrt(7.0) / (4 * kSqrtPi),
                              -std::sqrt(21.0 / 2) / (4 * kSqrtPi), std::sqrt(105.0) / (4 * kSqrtPi),
                              -std::sqrt(35.0 / 2) / (4 * kSqrtPi)};
// gsplat's defaults (nerfstudio-project/gsplat, rasterization(): near_plane = 0.01, eps2d = 0.3): Gaussians with
// camera depth ≤ near are culled; eps2d px² is added to the 2D covariance.
constexpr double kNear = 0.01;
constexpr double kDilation = 0.3;
// The EWA Jacobian's x/z, y/z clamped to the image's extent plus 0.3 × the half field of view on each side
// (3DGS computeCov2D's limx = 1.3 · tan_fovx; gsplat's (W − cx) / fx + 0.3 · W / (2 fx) for off-centre principal
// points).
constexpr double kFovMargin = 0.3;
// Blending (3DGS forward.cu renderCUDA): alpha = min(0.99, o · exp(−σ)), skipped below 1/255; a pixel stops before
// the Gaussian that would take its transmittance to 1e-4 or below (gsplat: next_T <= 1e-4).
constexpr double kAlphaMin = 1.0 / 255.0;
constexpr double kAlphaMax = 0.99;
constexpr double kTransmittanceMin = 1e-4;
}  // namespace ref

// The op's inputs as tensors, in the order the tests hand them to check_gradients.
struct SceneTensors {
  ad::Tensord means, log_scales, quats, opacity_logits, sh, features, delta;  // features/delta may be empty
};

inline Eigen::Vector3d ref_sh_colour(int degree, const double* sh, const Eigen::Vector3d& d) {
  const double x = d.x(), y = d.y(), z = d.z();
  Eigen::Vector3d r;
  for (int c = 0; c < 3; ++c) {
    auto s = [&](int k) { return sh[3 * k + c]; };
    double v = ref::kC0 * s(0);
    if (degree > 0) v += -ref::kC1 * y * s(1) + ref::kC1 * z * s(2) - ref::kC1 * x * s(3);
    if (degree > 1) {
      const double xx = x * x, yy = y * y, zz = z * z, xy = x * y, yz = y * z, xz = x * z;
      v += ref::kC2[0] * xy * s(4) + ref::kC2[1] * yz * s(5) + ref::kC2[2] * (2 * zz - xx - yy) * s(6) +
           ref::kC2[3] * xz * s(7) + ref::kC2[4] * (xx - yy) * s(8);
      if (degree > 2)
        v += ref::kC3[0] * y * (3 * xx - yy) * s(9) + ref::kC3[1] * xy * z * s(10) +
             ref::kC3[2] * y * (4 * zz - xx - yy) * s(11) + ref::kC3[3] * z * (2 * zz - 3 * xx - 3 * yy) * s(12) +
             ref::kC3[4] * x * (4 * zz - xx - yy) * s(13) + ref::kC3[5] * z * (xx - yy) * s(14) +
             ref::kC3[6] * x * (xx - 3 * yy) * s(15);
    }
    r[c] = std::max(0.0, v + 0.5);
  }
  return r;
}

// The reference image [H, W, 3 + F + 2] (RenderLayout order). With `pixels` (row-major indices r·W + c), only those
// pixels are rendered and the others stay 0: a production-size scene is then cheap to difference.
inline std::vector<double> reference_render(const SceneTensors& s, const geom::Camera& cam0,
                                            const RasterizeOptions& opt,
                                            const std::vector<std::int64_t>* pixels = nullptr) {
  geom::Camera cam = cam0;
  if (!s.delta.empty()) {
    geom::Vector6d d;
    for (int k = 0; k < 6; ++k) d[k] = s.delta[k];
    cam = geom::perturb_camera(cam0, d);
  }
  const int n = int(s.means.rows()), K = int(s.sh.shape()[1]);
  const int F = s.features.empty() ? 0 : int(s.features.cols());
  int degree = 0;
  while ((degree + 1) * (degree + 1) < K) ++degree;
  if (opt.sh_degree >= 0) degree = opt.sh_degree;
  struct G {
    Eigen::Vector2d mean;
    Eigen::Matrix2d conic;
    double o, z;
    std::vector<double> colour;
    int index;
  };
  std::vector<G> gs;
  const Eigen::Vector3d center = cam.center();
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d m(s.means[3 * i], s.means[3 * i + 1], s.means[3 * i + 2]);
    const Eigen::Vector3d p = cam.R * m + cam.t;
    if (p.z() <= ref::kNear) continue;
    const Eigen::Matrix3d Rq =
        Eigen::Quaterniond(s.quats[4 * i], s.quats[4 * i + 1], s.quats[4 * i + 2], s.quats[4 * i + 3])
            .normalized()
            .toRotationMatrix();
    Eigen::Vector3d sc;
    for (int k = 0; k < 3; ++k) sc[k] = std::exp(s.log_scales[3 * i + k]);
    const Eigen::Matrix3d Sigma = Rq * sc.array().square().matrix().asDiagonal() * Rq.transpose();
    const Eigen::Matrix3d Sc = cam.R * Sigma * cam.R.transpose();
    const double W = cam.width, H = cam.height;
    const double tx = 0.5 * W / cam.fx, ty = 0.5 * H / cam.fy;
    const double ux = std::clamp(p.x() / p.z(), -(cam.cx / cam.fx + ref::kFovMargin * tx),
                                 (W - cam.cx) / cam.fx + ref::kFovMargin * tx);
    const double uy = std::clamp(p.y() / p.z(), -(cam.cy / cam.fy + ref::kFovMargin * ty),
                                 (H - cam.cy) / cam.fy + ref::kFovMargin * ty);
    Eigen::Matrix<double, 2, 3> J;
    J << cam.fx / p.z(), 0, -cam.fx * ux / p.z(), 0, cam.fy / p.z(), -cam.fy * uy / p.z();
    const Eigen::Matrix2d S2raw = J * Sc * J.transpose();
    const Eigen::Matrix2d S2 = S2raw + ref::kDilation * Eigen::Matrix2d::Identity();
    const double comp = opt.antialiased ? std::sqrt(std::max(0.0, S2raw.determinant() / S2.determinant())) : 1.0;
    const double o = comp / (1 + std::exp(-s.opacity_logits[i]));
    if (o < ref::kAlphaMin) continue;
    G g;
    g.mean = Eigen::Vector2d(cam.fx * p.x() / p.z() + cam.cx, cam.fy * p.y() / p.z() + cam.cy);
    g.conic = S2.inverse();
    g.o = o;
    g.z = p.z();
    g.index = i;
    const Eigen::Vector3d rgb = ref_sh_colour(degree, s.sh.data() + 3 * K * i, (m - center).normalized());
    g.colour = {rgb[0], rgb[1], rgb[2]};
    for (int f = 0; f < F; ++f) g.colour.push_back(s.features[F * i + f]);
    g.colour.push_back(p.z());
    gs.push_back(g);
  }
  std::sort(gs.begin(), gs.end(),
            [](const G& a, const G& b) { return a.z < b.z || (a.z == b.z && a.index < b.index); });
  const int D = 3 + F + 1, C = D + 1;
  std::vector<double> img(std::size_t(cam.width) * cam.height * C, 0.0);
  std::vector<std::int64_t> all;
  if (!pixels) {
    all.resize(std::size_t(cam.width) * std::size_t(cam.height));
    for (std::size_t q = 0; q < all.size(); ++q) all[q] = std::int64_t(q);
    pixels = &all;
  }
  for (const std::int64_t q : *pixels) {
    const int r = int(q / cam.width), c = int(q % cam.width);
    double T = 1;
    double* o = &img[(std::size_t(r) * cam.width + c) * C];
    for (const G& g : gs) {
      const Eigen::Vector2d d = g.mean - Eigen::Vector2d(c + 0.5, r + 0.5);
      const double sigma = 0.5 * d.dot(g.conic * d);
      if (sigma < 0) continue;
      const double alpha = std::min(ref::kAlphaMax, g.o * std::exp(-sigma));
      if (alpha < ref::kAlphaMin) continue;
      if (T * (1 - alpha) <= ref::kTransmittanceMin) break;
      for (int k = 0; k < D; ++k) o[k] += alpha * T * g.colour[std::size_t(k)];
      T *= 1 - alpha;
    }
    for (int k = 0; k < 3; ++k) o[k] += T * opt.background[std::size_t(k)];
    o[D] = 1 - T;
  }
  return img;
}

// A seeded random scene in front of `cam`: some Gaussians behind the camera and some off-image.
inline SceneTensors random_scene(int n, int K, int F, std::uint64_t seed, bool with_delta, double scale = 0.08) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(0, 1);
  std::normal_distribution<double> N01(0, 1);
  SceneTensors s;
  s.means = ad::Tensord(ad::Shape{n, 3});
  s.log_scales = ad::Tensord(ad::Shape{n, 3});
  s.quats = ad::Tensord(ad::Shape{n, 4});
  s.opacity_logits = ad::Tensord(ad::Shape{n});
  s.sh = ad::Tensord(ad::Shape{n, K, 3});
  for (int i = 0; i < n; ++i) {
    const double z = 1.5 + 2.5 * U(rng);
    s.means[3 * i] = (U(rng) * 1.3 - 0.65) * z * 0.8;
    s.means[3 * i + 1] = (U(rng) * 1.3 - 0.65) * z * 0.8;
    s.means[3 * i + 2] = z;
    for (int k = 0; k < 3; ++k) s.log_scales[3 * i + k] = std::log(scale) + 0.4 * N01(rng);
    for (int k = 0; k < 4; ++k) s.quats[4 * i + k] = N01(rng);
    const double o = 0.15 + 0.75 * U(rng);
    s.opacity_logits[i] = std::log(o / (1 - o));
    for (int k = 0; k < K; ++k)
      for (int c = 0; c < 3; ++c) s.sh[(i * K + k) * 3 + c] = (k == 0 ? 1.0 : 0.3) * (U(rng) * 2 - 1);
  }
  if (n > 2) s.means[3 * 1 + 2] = -1.0;  // behind the camera
  if (F > 0) {
    s.features = ad::Tensord(ad::Shape{n, F});
    for (ad::Index k = 0; k < s.features.numel(); ++k) s.features[k] = U(rng) * 2 - 1;
  }
  if (with_delta) {
    s.delta = ad::Tensord(ad::Shape{6});
    for (int k = 0; k < 6; ++k) s.delta[k] = 0.02 * (U(rng) * 2 - 1);
  }
  return s;
}

// random_scene plus the Gaussians that reach the projection's limits in test_camera (x/z beyond about 0.70 is
// clamped): `clamped` large ones beside the image whose footprint reaches into it, `near` ones just in front of and
// behind the near plane (depth 0.005–0.03), and `opaque` ones whose alpha reaches the 0.99 cap at their centre.
inline SceneTensors edge_scene(int n, int K, int F, std::uint64_t seed, bool with_delta, int clamped = 6, int near = 4,
                               int opaque = 4) {
  SceneTensors base = random_scene(n, K, F, seed, with_delta);
  const int m = n + clamped + near + opaque;
  SceneTensors s = random_scene(m, K, F, seed + 1000, with_delta);
  std::mt19937_64 rng(seed * 7 + 3);
  std::uniform_real_distribution<double> U(0, 1);
  auto copy_rows = [&](ad::Tensord& dst, const ad::Tensord& src) {
    const ad::Index per = src.numel() / std::max<ad::Index>(1, src.shape()[0]);
    for (ad::Index k = 0; k < ad::Index(n) * per; ++k) dst[k] = src[k];
  };
  copy_rows(s.means, base.means);
  copy_rows(s.log_scales, base.log_scales);
  copy_rows(s.quats, base.quats);
  copy_rows(s.opacity_logits, base.opacity_logits);
  copy_rows(s.sh, base.sh);
  if (F > 0) copy_rows(s.features, base.features);
  if (with_delta) s.delta = base.delta;
  int i = n;
  for (int k = 0; k < clamped; ++k, ++i) {  // beside the image, x/z or y/z in ±[0.8, 1.1], large
    const double z = 2 + U(rng), side = k % 2 ? 1 : -1, r = 0.8 + 0.3 * U(rng);
    s.means[3 * i] = (k % 4 < 2 ? side * r : 0.3 * (U(rng) - 0.5)) * z;
    s.means[3 * i + 1] = (k % 4 < 2 ? 0.3 * (U(rng) - 0.5) : side * r) * z;
    s.means[3 * i + 2] = z;
    for (int a = 0; a < 3; ++a) s.log_scales[3 * i + a] = std::log(0.6 + 0.4 * U(rng));
  }
  for (int k = 0; k < near; ++k, ++i) {  // about the near plane (0.01; test_camera's t_z is 0.1): some culled
    s.means[3 * i] = -0.02 + 0.002 * (U(rng) - 0.5);
    s.means[3 * i + 1] = 0.03 + 0.002 * (U(rng) - 0.5);
    s.means[3 * i + 2] = -0.095 + 0.025 * U(rng);
    for (int a = 0; a < 3; ++a) s.log_scales[3 * i + a] = std::log(0.002 + 0.002 * U(rng));
    s.opacity_logits[i] = -1.0;
  }
  for (int k = 0; k < opaque; ++k, ++i) {  // in view, alpha capped at 0.99 near the centre
    const double z = 1.5 + U(rng);
    s.means[3 * i] = 0.4 * (U(rng) - 0.5) * z;
    s.means[3 * i + 1] = 0.4 * (U(rng) - 0.5) * z;
    s.means[3 * i + 2] = z;
    s.opacity_logits[i] = 8.0;
  }
  return s;
}

inline geom::Camera test_camera(int width = 40, int height = 36) {
  geom::Camera c;
  c.name = "test";
  c.width = width;
  c.height = height;
  c.fx = 0.9 * width;
  c.fy = 0.95 * width;
  c.cx = 0.5 * width + 0.7;
  c.cy = 0.5 * height - 0.4;
  c.R = Eigen::AngleAxisd(0.05, Eigen::Vector3d(0.3, 1, 0.1).normalized()).toRotationMatrix();
  c.t = Eigen::Vector3d(0.02, -0.03, 0.1);
  return c;
}

}  // namespace mvhr::splat::testing
