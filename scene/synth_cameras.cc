#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "geom/rotation.h"
#include "geom/se3.h"
#include "scene/synth_internal.h"

namespace mvhr::scene::synth_internal {

namespace {

geom::Camera look_at(const std::string& name, const Vector3d& centre, const Vector3d& target, double focal, int W,
                     int H) {
  const Vector3d f = (target - centre).normalized();
  const Vector3d x = f.cross(Vector3d::UnitY()).normalized();  // OpenCV: x right, y down, z forward (world y up)
  const Vector3d y = f.cross(x);
  geom::Camera c;
  c.name = name;
  c.width = W, c.height = H;
  c.fx = c.fy = focal;
  c.cx = 0.5 * W, c.cy = 0.5 * H;
  c.R.row(0) = x.transpose();
  c.R.row(1) = y.transpose();
  c.R.row(2) = f.transpose();
  c.t = -c.R * centre;
  return c;
}

}  // namespace

std::vector<geom::Camera> place_cameras(const SynthOptions& o, Rng& rng) {
  const int W = o.width, H = o.height;
  const int V = rng.integer(o.min_views, o.max_views);
  std::vector<geom::Camera> gt_cams;
  const double az0 = rng.uniform(-kPi, kPi);
  for (int v = 0; v < V; ++v) {
    const double az = az0 + 2 * kPi * (v + rng.uniform(-0.25, 0.25)) / V;
    const double dist = rng.uniform(o.camera_distance_min, o.camera_distance_max);
    const double height = rng.uniform(o.camera_height_min, o.camera_height_max);
    const Vector3d target(rng.uniform(-0.3, 0.3), rng.uniform(0.7, 1.1), rng.uniform(-0.3, 0.3));
    const Vector3d centre(dist * std::cos(az), height, dist * std::sin(az));
    char name[16];
    std::snprintf(name, sizeof(name), "cam%02d", v);
    gt_cams.push_back(look_at(name, centre, target, rng.uniform(o.focal_min, o.focal_max) * W, W, H));
  }
  return gt_cams;
}

geom::Sim3 simulate_cameras(const SynthOptions& o, const SceneLayout& scene, const std::vector<ViewRender>& renders,
                            Rng& rng, SceneBundle& b) {
  const int W = o.width, H = o.height;
  const int V = int(scene.gt_cams.size());
  const std::vector<geom::Camera>& gt_cams = scene.gt_cams;
  const double scene_size = scene.scene_size;
  const BackboneNoiseOptions noise = o.noise.resolved();
  std::vector<Matrix3d> Rn(static_cast<std::size_t>(V));
  std::vector<Vector3d> tn(static_cast<std::size_t>(V));
  for (int v = 0; v < V; ++v) {
    const geom::Camera& c = gt_cams[std::size_t(v)];
    const Vector3d omega = rng.normal3() * (noise.rotation_deg * kPi / 180.0 / std::sqrt(3.0));
    const Vector3d dc = rng.normal3() * (noise.translation_frac * scene_size / std::sqrt(3.0));
    Rn[std::size_t(v)] = geom::so3_exp(omega) * c.R;
    tn[std::size_t(v)] = -Rn[std::size_t(v)] * (c.center() + dc);
  }
  const int fw = W / o.stride, fh = H / o.stride;
  // Scale: the mean distance of the surface points the feature maps see from the first (noisy) camera.
  double dist_sum = 0;
  std::int64_t dist_n = 0;
  auto sample_pixel = [&](int fi, int fj) { return feature_sample_pixel(W, H, fw, fh, fi, fj); };
  for (const ViewRender& r : renders)
    for (int fi = 0; fi < fh; ++fi)
      for (int fj = 0; fj < fw; ++fj) {
        const std::size_t p = sample_pixel(fi, fj);
        if (r.cls[p] == kSky) continue;
        dist_sum += (Rn[0] * r.position[p].cast<double>() + tn[0]).norm();
        ++dist_n;
      }
  const double s = dist_n > 0 ? dist_sum / double(dist_n) : 1.0;
  geom::Sim3 frame;  // estimated → world: x_w = s R0ᵀ x_est − R0ᵀ t0
  frame.s = s;
  frame.R = Rn[0].transpose();
  frame.t = -Rn[0].transpose() * tn[0];
  b.frame = frame;
  for (int v = 0; v < V; ++v) {
    geom::Camera e = gt_cams[std::size_t(v)];
    e.R = Rn[std::size_t(v)] * Rn[0].transpose();
    e.t = (tn[std::size_t(v)] - e.R * tn[0]) / s;
    b.cameras.push_back(e);
  }
  return frame;
}

}  // namespace mvhr::scene::synth_internal
