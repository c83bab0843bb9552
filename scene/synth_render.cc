#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "scene/mesh_raster.h"
#include "scene/synth_internal.h"

namespace mvhr::scene::synth_internal {

namespace {

constexpr double kGroundRadius = 9.0;  // the textured ground disc (m)

Vector3f face_normal(const MatrixX3d& v, std::span<const std::int32_t> faces, std::int32_t f) {
  const Vector3d a = v.row(faces[std::size_t(3 * f)]), b = v.row(faces[std::size_t(3 * f + 1)]),
                 c = v.row(faces[std::size_t(3 * f + 2)]);
  const Vector3d n = (b - a).cross(c - a);
  const double len = n.norm();
  return len > 0 ? Vector3f((n / len).cast<float>()) : Vector3f::UnitY();
}

ViewRender render_view(const geom::Camera& cam, const std::vector<Person>& persons, const std::vector<Box>& boxes,
                       std::span<const std::int32_t> body_faces, const BodyInfo& info, const SceneLook& look) {
  ViewRender r;
  r.W = cam.width, r.H = cam.height;
  const std::size_t np = std::size_t(r.W) * std::size_t(r.H);
  const std::size_t P = persons.size();
  r.depth.assign(np, std::numeric_limits<float>::infinity());
  r.cls.assign(np, kSky);
  r.object.assign(np, -1);
  r.colour.assign(np, Vector3f::Zero());
  r.normal.assign(np, Vector3f::Zero());
  r.position.assign(np, Vector3f::Zero());
  r.part.assign(np, 0);
  const Vector3d C = cam.center();
  // Ground: ray–plane intersection per pixel (camera-space z of the hit = the ray parameter for K⁻¹[u, v, 1]).
  std::vector<float> ground_depth(np, std::numeric_limits<float>::infinity());
  for (int i = 0; i < r.H; ++i)
    for (int j = 0; j < r.W; ++j) {
      const std::size_t p = std::size_t(i) * std::size_t(r.W) + std::size_t(j);
      const Vector3d dc((j + 0.5 - cam.cx) / cam.fx, (i + 0.5 - cam.cy) / cam.fy, 1.0);
      const Vector3d dw = cam.R.transpose() * dc;
      const double sky_t = double(i) / double(r.H);
      r.colour[p] = (1 - float(sky_t)) * look.sky_top + float(sky_t) * look.sky_bottom;
      if (dw.y() >= -1e-9) continue;
      const double lambda = -C.y() / dw.y();
      const Vector3d x = C + lambda * dw;
      if (lambda <= geom::kNearPlane || std::hypot(x.x(), x.z()) > kGroundRadius) continue;
      ground_depth[p] = float(lambda);
      r.depth[p] = float(lambda);
      r.cls[p] = kGroundClass;
      const int cell = int(std::floor(x.x() / look.checker)) + int(std::floor(x.z() / look.checker));
      const Vector3f base = (cell & 1) ? look.ground_a : look.ground_b;
      const float shade = float(0.45 + 0.55 * std::max(0.0, look.light.y()));
      r.colour[p] = base * shade;
      r.normal[p] = Vector3f::UnitY();
      r.position[p] = x.cast<float>();
    }
  // Boxes.
  std::vector<float> others_min(np, std::numeric_limits<float>::infinity());  // ground + boxes
  for (std::size_t p = 0; p < np; ++p) others_min[p] = ground_depth[p];
  auto shade_pixel = [&](std::size_t p, const Vector3f& n_face, const Vector3f& albedo) {
    Vector3f n = n_face;
    const Vector3f to_cam = (C.cast<float>() - r.position[p]);
    if (n.dot(to_cam) < 0) n = -n;
    r.normal[p] = n;
    const float lambert = std::max(0.0f, n.dot(look.light.cast<float>()));
    r.colour[p] = albedo * (0.4f + 0.6f * lambert);
  };
  for (std::size_t b = 0; b < boxes.size(); ++b) {
    const RasterLayer L = rasterize_mesh(cam, boxes[b].vertices, boxes[b].faces);
    for (std::size_t p = 0; p < np; ++p) {
      if (!L.covered(p)) continue;
      others_min[p] = std::min(others_min[p], L.depth[p]);
      if (L.depth[p] >= r.depth[p]) continue;
      r.depth[p] = L.depth[p];
      r.cls[p] = kOccluderClass;
      r.object[p] = std::int16_t(b);
      r.position[p] = cam.unproject(double(p % std::size_t(r.W)) + 0.5, double(p / std::size_t(r.W)) + 0.5, L.depth[p])
                          .cast<float>();
      shade_pixel(p, face_normal(boxes[b].vertices, boxes[b].faces, L.face[p]),
                  interpolate<3>(L, p, boxes[b].faces, boxes[b].albedo));
    }
  }
  // Persons: one layer each (kept for the depth without person k and the alone coverage).
  std::vector<RasterLayer> layers;
  layers.reserve(P);
  for (const Person& person : persons) layers.push_back(rasterize_mesh(cam, person.vertices, body_faces));
  r.alone.resize(P);
  r.depth_without.assign(P * np, std::numeric_limits<float>::infinity());
  for (std::size_t k = 0; k < P; ++k) {
    r.alone[k] = layers[k].coverage();
    float* dw = r.depth_without.data() + k * np;
    for (std::size_t p = 0; p < np; ++p) {
      float d = others_min[p];
      for (std::size_t q = 0; q < P; ++q)
        if (q != k) d = std::min(d, layers[q].depth[p]);
      dw[p] = d;
    }
  }
  for (std::size_t k = 0; k < P; ++k) {
    const RasterLayer& L = layers[k];
    for (std::size_t p = 0; p < np; ++p) {
      if (!L.covered(p) || L.depth[p] >= r.depth[p]) continue;
      r.depth[p] = L.depth[p];
      r.cls[p] = kPersonClass;
      r.object[p] = std::int16_t(k);
      r.position[p] = cam.unproject(double(p % std::size_t(r.W)) + 0.5, double(p / std::size_t(r.W)) + 0.5, L.depth[p])
                          .cast<float>();
      const std::int32_t f = L.face[p];
      const Vector3f& bc = L.bary[p];
      int best = 0;
      for (int c = 1; c < 3; ++c)
        if (bc[c] > bc[best]) best = c;
      r.part[p] = std::uint8_t(kPartOfJoint[info.driver[std::size_t(body_faces[std::size_t(3 * f + best)])]]);
      shade_pixel(p, face_normal(persons[k].vertices, body_faces, f),
                  interpolate<3>(L, p, body_faces, persons[k].albedo));
    }
  }
  return r;
}

}  // namespace

SceneLook random_look(Rng& rng) {
  SceneLook look;
  look.light = Vector3d(rng.uniform(-0.6, 0.6), 1.0, rng.uniform(-0.6, 0.6)).normalized();
  look.ground_a = random_colour(rng, 0.3, 0.7);
  look.ground_b = look.ground_a * float(rng.uniform(0.55, 0.8));
  look.sky_top = Vector3f(0.55f, 0.7f, 0.9f) * float(rng.uniform(0.8, 1.0));
  look.sky_bottom = Vector3f(0.85f, 0.88f, 0.9f) * float(rng.uniform(0.8, 1.0));
  look.checker = rng.uniform(0.4, 0.8);
  return look;
}

std::vector<ViewRender> render_views(const SynthOptions& o, int index, const SceneLayout& scene, const BodyInfo& info,
                                     std::span<const std::int32_t> body_faces, Rng& rng, SceneBundle& b) {
  const int W = o.width, H = o.height;
  const int V = int(scene.gt_cams.size());
  const std::vector<Person>& persons = scene.persons;
  const std::vector<Box>& boxes = scene.boxes;
  const std::vector<geom::Camera>& gt_cams = scene.gt_cams;
  const SceneLook& look = scene.look;
  std::vector<ViewRender> renders;
  nlohmann::json occ_views = nlohmann::json::object();
  std::vector<int> occluded_views(persons.size(), 0);
  // detections: the 2D keypoint detector's error, from a stream of its own (every other output is the same with or
  // without them).
  Rng krng(mix(mix(o.seed, std::uint64_t(index)), 0x27d4eb2full));
  const double keypoint_px = o.noise.keypoint_px;
  for (int v = 0; v < V; ++v) {
    const geom::Camera& cam = gt_cams[std::size_t(v)];
    renders.push_back(render_view(cam, persons, boxes, body_faces, info, look));
    const ViewRender& r = renders.back();
    const std::size_t np = std::size_t(W) * std::size_t(H);
    BundleView view;
    view.name = cam.name;
    view.image = cv::Mat(H, W, CV_8UC3);
    view.instances = InstanceMap::Zero(H, W);
    std::vector<std::int64_t> visible(persons.size(), 0);
    for (std::size_t p = 0; p < np; ++p) {
      const int i = int(p / std::size_t(W)), j = int(p % std::size_t(W));
      cv::Vec3b& px = view.image.at<cv::Vec3b>(i, j);
      for (int c = 0; c < 3; ++c)
        px[c] = cv::saturate_cast<std::uint8_t>(
            std::lround(255.0 * std::clamp(r.colour[p][c] + 0.01 * rng.normal(), 0.0, 1.0)));
      if (r.cls[p] == kPersonClass) {
        view.instances(i, j) = std::uint16_t(persons[std::size_t(r.object[p])].id);
        ++visible[std::size_t(r.object[p])];
      }
    }
    nlohmann::json occ = nlohmann::json::object();
    for (std::size_t k = 0; k < persons.size(); ++k) {
      const double hidden = r.alone[k] > 0 ? 1.0 - double(visible[k]) / double(r.alone[k]) : 1.0;
      occ[std::to_string(persons[k].id)] = hidden;
      if (hidden > 0.5) ++occluded_views[k];
      // 2D keypoints: visible when inside the image and nothing but the person's own body is in front.
      std::vector<Keypoint2d> kps;
      std::vector<bool> in_front;
      for (int jn = 0; jn < smpl::kNumJoints; ++jn) {
        const Vector3d X = persons[k].joints.row(jn).transpose();
        const Vector3d xc = cam.to_camera(X);
        Keypoint2d kp;
        in_front.push_back(xc.z() > geom::kNearPlane);
        if (in_front.back()) {
          kp.u = cam.fx * xc.x() / xc.z() + cam.cx;
          kp.v = cam.fy * xc.y() / xc.z() + cam.cy;
          const int pj = int(std::floor(kp.u)), pi = int(std::floor(kp.v));
          if (pj >= 0 && pj < W && pi >= 0 && pi < H) {
            const float front = r.depth_without[k * np + std::size_t(pi) * std::size_t(W) + std::size_t(pj)];
            kp.visible = xc.z() < double(front) ? 1 : 0;
          }
        }
        kps.push_back(kp);
      }
      b.keypoints2d[cam.name][persons[k].id] = kps;
      // The detector's output: every joint in front of the camera at its projection with a per-axis error of
      // noise.keypoint_px, confidence 1 where the joint is visible and 0 where it is not; a person without a
      // visible joint in this view is not detected.
      if (o.detections) {
        std::vector<Detection2d> det;
        bool any = false;
        for (std::size_t jn = 0; jn < kps.size(); ++jn) {
          const Keypoint2d& kp = kps[jn];
          const double eu = krng.normal() * keypoint_px, ev = krng.normal() * keypoint_px;
          det.push_back(in_front[jn] ? Detection2d{kp.u + eu, kp.v + ev, double(kp.visible)} : Detection2d{});
          any = any || kp.visible;
        }
        if (any) {
          if (!view.detections) view.detections = ViewDetections{};
          view.detections->persons[persons[k].id] = std::move(det);
        }
      }
    }
    if (o.detections && !view.detections) view.detections = ViewDetections{};
    occ_views[cam.name] = occ;
    b.views.push_back(std::move(view));
  }
  bool severe = false;
  for (int n : occluded_views) severe = severe || 2 * n > V;
  b.occlusion = nlohmann::json{{"views", occ_views}, {"severe", severe}};
  return renders;
}

}  // namespace mvhr::scene::synth_internal
