#include "scene/synth.h"

#include <omp.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <numbers>
#include <random>
#include <stdexcept>

#include "geom/rotation.h"
#include "geom/se3.h"
#include "scene/masks.h"
#include "scene/mesh_raster.h"
#include "smpl/lbs.h"
#include "util/atomic_file.h"

namespace mvhr::scene {

namespace fs = std::filesystem;
using Eigen::Matrix3d;
using Eigen::MatrixX3d;
using Eigen::Vector3d;
using Eigen::Vector3f;
using Eigen::VectorXd;

BackboneNoiseOptions BackboneNoiseOptions::resolved() const {
  BackboneNoiseOptions r = *this;
  if (preset == NoisePreset::kDefault) {
    r.rotation_deg = 1.0, r.translation_frac = 0.02, r.depth_mul = 0.01, r.depth_add = 0.005;
  } else if (preset == NoisePreset::kHard) {
    r.rotation_deg = 3.0, r.translation_frac = 0.05, r.depth_mul = 0.03, r.depth_add = 0.015;
  }
  return r;
}

std::string SynthOptions::validate() const {
  auto pair = [](const char* lo_key, double lo, const char* hi_key, double hi) -> std::string {
    if (lo <= hi) return "";
    return std::string(lo_key) + " = " + std::to_string(lo) + ". Violated constraint: " + lo_key + " <= " + hi_key +
           " (" + std::to_string(hi) + ")";
  };
  for (const std::string& m :
       {pair("min_persons", min_persons, "max_persons", max_persons),
        pair("min_views", min_views, "max_views", max_views),
        pair("min_occluders", min_occluders, "max_occluders", max_occluders),
        pair("camera_distance_min", camera_distance_min, "camera_distance_max", camera_distance_max),
        pair("camera_height_min", camera_height_min, "camera_height_max", camera_height_max),
        pair("focal_min", focal_min, "focal_max", focal_max)})
    if (!m.empty()) return m;
  if (split.size() != 3)
    return "split has " + std::to_string(split.size()) + " entries. Violated constraint: 3 entries";
  if (std::abs(split[0] + split[1] + split[2] - 1.0) > 1e-6) return "split does not sum to 1";
  if (width % stride != 0 || height % stride != 0)
    return "stride = " + std::to_string(stride) + ". Violated constraint: width (" + std::to_string(width) +
           ") and height (" + std::to_string(height) + ") divisible by stride";
  if (camera_distance_min < area_radius + 2.0)
    return "camera_distance_min = " + std::to_string(camera_distance_min) +
           ". Violated constraint: camera_distance_min >= area_radius + 2 (cameras outside the people and boxes)";
  return "";
}

std::string synth_scene_name(int index) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "scene_%04d", index);
  return buf;
}

namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kGroundRadius = 9.0;    // the textured ground disc (m)
constexpr float kSkyConfidence = 0.01f;  // below every surface's confidence (≥ 0.02)

// Makes the OpenMP code inside (the body model's ops) run on this thread alone while it lives, so a scene does not
// depend on how many threads generate the dataset.
class SingleThreaded {
 public:
  SingleThreaded() : saved_(omp_get_max_threads()) { omp_set_num_threads(1); }
  ~SingleThreaded() { omp_set_num_threads(saved_); }
  SingleThreaded(const SingleThreaded&) = delete;
  SingleThreaded& operator=(const SingleThreaded&) = delete;

 private:
  int saved_;
};

// Deterministic random numbers: mt19937_64 (fully specified by the standard) with our own uniform and normal
// transforms, so the same (seed, index) gives the same scene with any standard library.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : g_(seed) {}
  double uniform() { return double(g_() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  int integer(int lo, int hi) { return lo + int(uniform() * (hi - lo + 1) - 1e-12); }  // [lo, hi]
  double normal() {                                                                    // Box–Muller
    if (have_spare_) {
      have_spare_ = false;
      return spare_;
    }
    double u1 = uniform();
    while (u1 <= 1e-300) u1 = uniform();
    const double u2 = uniform(), r = std::sqrt(-2 * std::log(u1));
    spare_ = r * std::sin(2 * kPi * u2);
    have_spare_ = true;
    return r * std::cos(2 * kPi * u2);
  }
  Vector3d normal3() {
    const double a = normal(), b = normal(), c = normal();
    return {a, b, c};
  }

 private:
  std::mt19937_64 g_;
  bool have_spare_ = false;
  double spare_ = 0;
};

std::uint64_t mix(std::uint64_t a, std::uint64_t b) {  // splitmix64 of a combination
  std::uint64_t z = a * 0x9e3779b97f4a7c15ull + b + 0x632be59bd9b4e019ull;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

// ---- poses ----------------------------------------------------------------------------------------------------

enum class PoseKind { kStanding, kWalking, kReaching, kCrouching };
constexpr const char* kPoseNames[] = {"standing", "walking", "reaching", "crouching"};

// Limits of each joint's axis-angle components (x, y, z) in SMPL's rest frame (x: body's left, y: up, z: forward).
constexpr JointLimit kLimits[smpl::kNumJoints] = {
    {{0, 0, 0}, {0, 0, 0}},                  // 0 pelvis (global orientation, set separately)
    {{-2.0, -0.6, -0.3}, {0.5, 0.6, 0.8}},   // 1 left hip
    {{-2.0, -0.6, -0.8}, {0.5, 0.6, 0.3}},   // 2 right hip
    {{-0.3, -0.4, -0.3}, {0.6, 0.4, 0.3}},   // 3 spine1
    {{0.0, -0.1, -0.1}, {2.4, 0.1, 0.1}},    // 4 left knee
    {{0.0, -0.1, -0.1}, {2.4, 0.1, 0.1}},    // 5 right knee
    {{-0.3, -0.4, -0.3}, {0.6, 0.4, 0.3}},   // 6 spine2
    {{-0.6, -0.3, -0.3}, {0.5, 0.3, 0.3}},   // 7 left ankle
    {{-0.6, -0.3, -0.3}, {0.5, 0.3, 0.3}},   // 8 right ankle
    {{-0.3, -0.4, -0.3}, {0.6, 0.4, 0.3}},   // 9 spine3
    {{-0.2, -0.2, -0.2}, {0.2, 0.2, 0.2}},   // 10 left foot
    {{-0.2, -0.2, -0.2}, {0.2, 0.2, 0.2}},   // 11 right foot
    {{-0.5, -0.6, -0.4}, {0.6, 0.6, 0.4}},   // 12 neck
    {{-0.3, -0.3, -0.3}, {0.3, 0.3, 0.3}},   // 13 left collar
    {{-0.3, -0.3, -0.3}, {0.3, 0.3, 0.3}},   // 14 right collar
    {{-0.4, -0.5, -0.3}, {0.4, 0.5, 0.3}},   // 15 head
    {{-1.0, -1.6, -1.5}, {1.0, 0.6, 0.8}},   // 16 left shoulder (z −1.3: arm down; y < 0: forward)
    {{-1.0, -0.6, -0.8}, {1.0, 1.6, 1.5}},   // 17 right shoulder (mirrored)
    {{-0.2, -2.4, -0.2}, {0.2, 0.0, 0.2}},   // 18 left elbow
    {{-0.2, 0.0, -0.2}, {0.2, 2.4, 0.2}},    // 19 right elbow
    {{-0.4, -0.4, -0.4}, {0.4, 0.4, 0.4}},   // 20 left wrist
    {{-0.4, -0.4, -0.4}, {0.4, 0.4, 0.4}},   // 21 right wrist
    {{-0.4, -0.4, -0.4}, {0.4, 0.4, 0.4}},   // 22 left hand
    {{-0.4, -0.4, -0.4}, {0.4, 0.4, 0.4}}};  // 23 right hand

// 72 axis-angle values (joint 0 = 0: the caller sets the global orientation).
std::vector<double> make_pose(PoseKind kind, Rng& rng, double variation) {
  std::vector<double> p(72, 0.0);
  auto set = [&](int j, double x, double y, double z) {
    p[std::size_t(3 * j)] = x, p[std::size_t(3 * j + 1)] = y, p[std::size_t(3 * j + 2)] = z;
  };
  auto U = [&](double a, double b) { return rng.uniform(a, b); };
  // Arms down by default, elbows slightly bent.
  set(16, 0, 0, -U(1.15, 1.4));
  set(17, 0, 0, U(1.15, 1.4));
  set(18, 0, -U(0.1, 0.4), 0);
  set(19, 0, U(0.1, 0.4), 0);
  switch (kind) {
    case PoseKind::kStanding:
      set(1, -U(0.0, 0.15), 0, U(0.0, 0.15));
      set(2, -U(0.0, 0.15), 0, -U(0.0, 0.15));
      set(4, U(0.0, 0.15), 0, 0);
      set(5, U(0.0, 0.15), 0, 0);
      break;
    case PoseKind::kWalking: {
      const double a = U(0.3, 0.6), phase = U(-1, 1);
      set(1, -a * phase, 0, 0.05);
      set(2, a * phase, 0, -0.05);
      set(4, phase > 0 ? U(0.05, 0.3) : U(0.2, 0.7), 0, 0);  // the leg behind bends more
      set(5, phase > 0 ? U(0.2, 0.7) : U(0.05, 0.3), 0, 0);
      p[3 * 16] = 0.6 * a * phase;  // arms swing against the legs
      p[3 * 17] = -0.6 * a * phase;
      break;
    }
    case PoseKind::kReaching: {
      const bool left = rng.uniform() < 0.5;
      const double fwd = U(0.8, 1.5), up = U(-0.5, 0.6);
      if (left)
        set(16, 0, -fwd, -1.3 + 1.3 * std::clamp(up + 0.5, 0.0, 1.0)), set(18, 0, -U(0.0, 0.5), 0);
      else
        set(17, 0, fwd, 1.3 - 1.3 * std::clamp(up + 0.5, 0.0, 1.0)), set(19, 0, U(0.0, 0.5), 0);
      set(3, U(0.0, 0.3), 0, 0);
      set(6, U(0.0, 0.2), 0, 0);
      break;
    }
    case PoseKind::kCrouching: {
      const double hip = U(1.0, 1.8), knee = std::min(2.3, hip + U(0.3, 0.6));
      set(1, -hip, 0, U(0.05, 0.3));
      set(2, -hip, 0, -U(0.05, 0.3));
      set(4, knee, 0, 0);
      set(5, knee, 0, 0);
      set(7, -U(0.1, 0.4), 0, 0);
      set(8, -U(0.1, 0.4), 0, 0);
      set(3, U(0.2, 0.5), 0, 0);
      set(16, 0, -U(0.3, 0.9), -U(0.6, 1.1));
      set(17, 0, U(0.3, 0.9), U(0.6, 1.1));
      break;
    }
  }
  for (int j = 1; j < smpl::kNumJoints; ++j)
    for (int a = 0; a < 3; ++a) {
      double& v = p[std::size_t(3 * j + a)];
      v += 0.05 * variation * rng.normal();
      v = std::clamp(v, kLimits[j].lo[a], kLimits[j].hi[a]);
    }
  return p;
}

// ---- bodies and appearance --------------------------------------------------------------------------------------

// Body parts for the pose features: torso, head, left arm, right arm, left leg, right leg.
constexpr int kNumParts = 6;
constexpr int kPartOfJoint[smpl::kNumJoints] = {0, 4, 5, 0, 4, 5, 0, 4, 5, 0, 4, 5, 1, 0, 0, 1, 2, 3, 2, 3, 2, 3, 2, 3};
// Clothing region per joint: 0 shirt, 1 trousers, 2 shoes, 3 skin.
constexpr int kRegionOfJoint[smpl::kNumJoints] = {1, 1, 1, 0, 1, 1, 0, 2, 2, 0, 2, 2,
                                                  3, 0, 0, 3, 0, 0, 0, 0, 3, 3, 3, 3};

struct BodyInfo {           // per-vertex data of the model shared by every person
  std::vector<int> driver;  // [V] the joint with the largest skinning weight
  MatrixX3d rest;           // [V, 3] template vertices
};

BodyInfo body_info(const smpl::SmplModelData& m) {
  BodyInfo b;
  const ad::Index V = m.v_template.shape()[0];
  b.driver.resize(std::size_t(V));
  b.rest.resize(V, 3);
  for (ad::Index v = 0; v < V; ++v) {
    int best = 0;
    for (int j = 1; j < smpl::kNumJoints; ++j)
      if (m.weights[v * smpl::kNumJoints + j] > m.weights[v * smpl::kNumJoints + best]) best = j;
    b.driver[std::size_t(v)] = best;
    for (int k = 0; k < 3; ++k) b.rest(v, k) = m.v_template[v * 3 + k];
  }
  return b;
}

Vector3f random_colour(Rng& rng, double lo = 0.1, double hi = 0.9) {
  return Vector3f(float(rng.uniform(lo, hi)), float(rng.uniform(lo, hi)), float(rng.uniform(lo, hi)));
}

struct Person {
  int id = 0;
  PoseKind kind = PoseKind::kStanding;
  SmplParams smpl;          // as written to gt/persons.json
  MatrixX3d vertices;       // [V, 3] world
  MatrixX3d joints;         // [24, 3] world
  Eigen::MatrixX3f albedo;  // [V, 3]
  Eigen::VectorXf code;     // appearance code [8]
  Vector3d foot_centre;     // footprint centre (x, 0, z)
  double foot_radius = 0;
};

struct Box {
  MatrixX3d vertices;  // [8, 3]
  std::vector<std::int32_t> faces;
  Eigen::MatrixX3f albedo;  // [8, 3]
  Vector3d centre;
  double radius = 0;  // footprint circle
};

Person make_person(int id, const smpl::BodyModel<double>& model, const BodyInfo& info, Rng& rng,
                   const SynthOptions& o) {
  Person p;
  p.id = id;
  p.kind = PoseKind(rng.integer(0, 3));
  std::vector<double> pose = make_pose(p.kind, rng, o.pose_variation);
  const double yaw = rng.uniform(-kPi, kPi);
  pose[0] = 0, pose[1] = yaw, pose[2] = 0;
  std::vector<double> betas(std::size_t(std::min(10, model.num_betas)));
  for (double& b : betas) b = std::clamp(rng.normal(), -2.5, 2.5);
  smpl::SmplParams sp;
  sp.pose = pose;
  sp.betas = betas;
  const smpl::PosedBody at_origin = smpl::pose_body(model, sp);
  const ad::Index V = at_origin.vertices.shape()[0];
  double min_y = 1e30, cx = 0, cz = 0;
  for (ad::Index v = 0; v < V; ++v) {
    min_y = std::min(min_y, at_origin.vertices[v * 3 + 1]);
    cx += at_origin.vertices[v * 3], cz += at_origin.vertices[v * 3 + 2];
  }
  cx /= double(V), cz /= double(V);
  double r = 0;
  for (ad::Index v = 0; v < V; ++v)
    r = std::max(r, std::hypot(at_origin.vertices[v * 3] - cx, at_origin.vertices[v * 3 + 2] - cz));
  p.foot_radius = r;
  p.smpl.global_orient = {pose[0], pose[1], pose[2]};
  p.smpl.body_pose.assign(pose.begin() + 3, pose.end());
  p.smpl.betas = betas;
  p.smpl.transl = {-cx, -min_y, -cz};  // footprint centred at the origin, lowest point on the ground; moved later
  // Appearance: shirt (with a pattern), trousers, shoes, skin.
  const Vector3f shirt = random_colour(rng), shirt2 = random_colour(rng), trousers = random_colour(rng, 0.05, 0.7);
  const Vector3f shoes = random_colour(rng, 0.02, 0.3);
  const float tone = float(rng.uniform(0.35, 0.95));
  const Vector3f skin(tone, 0.78f * tone, 0.62f * tone);
  const int pattern = rng.integer(0, 2);  // plain, stripes, checks
  const double period = rng.uniform(0.06, 0.14);
  p.albedo.resize(V, 3);
  for (ad::Index v = 0; v < V; ++v) {
    const int region = kRegionOfJoint[info.driver[std::size_t(v)]];
    Vector3f c = region == 0 ? shirt : region == 1 ? trousers : region == 2 ? shoes : skin;
    if (region == 0 && pattern > 0) {
      const double sy = std::sin(2 * kPi * info.rest(v, 1) / period);
      const double sx = std::sin(2 * kPi * (info.rest(v, 0) + info.rest(v, 2)) / period);
      if ((pattern == 1 && sy > 0) || (pattern == 2 && sy * sx > 0)) c = shirt2;
    }
    p.albedo.row(v) = c.transpose();
  }
  p.code = Eigen::VectorXf(8);
  for (int k = 0; k < 8; ++k) p.code[k] = float(rng.normal());
  p.code.normalize();
  return p;
}

// Poses the person at its final transl (set in p.smpl.transl), as `mvhr masks` poses ground-truth persons.
void pose_person(Person& p, const smpl::BodyModel<double>& model) {
  PosedPerson posed = pose_gt_person(model, p.id, p.smpl, "synth");
  p.vertices = std::move(posed.vertices);
  p.joints = std::move(posed.joints);
}

Box make_box(const Vector3d& centre, double w, double d, double h, double yaw, const Vector3f& colour) {
  Box b;
  b.centre = centre;
  b.radius = 0.5 * std::hypot(w, d);
  b.vertices.resize(8, 3);
  const double c = std::cos(yaw), s = std::sin(yaw);
  for (int k = 0; k < 8; ++k) {
    const double x = (k & 1 ? 0.5 : -0.5) * w, z = (k & 2 ? 0.5 : -0.5) * d, y = k & 4 ? h : 0.0;
    b.vertices.row(k) << centre.x() + c * x + s * z, y, centre.z() - s * x + c * z;
  }
  b.faces = {0, 1, 3, 0, 3, 2, 4, 7, 5, 4, 6, 7, 0, 4, 5, 0, 5, 1,
             2, 3, 7, 2, 7, 6, 0, 2, 6, 0, 6, 4, 1, 5, 7, 1, 7, 3};
  b.albedo = colour.transpose().replicate(8, 1);
  return b;
}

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

// ---- rendering ------------------------------------------------------------------------------------------------

enum ObjectClass : std::uint8_t { kSky = 0, kPersonClass = 1, kGroundClass = 2, kOccluderClass = 3 };

// The composed view at image resolution.
struct ViewRender {
  int W = 0, H = 0;
  std::vector<float> depth;          // camera z; +inf: sky
  std::vector<std::uint8_t> cls;     // ObjectClass
  std::vector<std::int16_t> object;  // person index (0-based) for persons, box index for occluders, −1 else
  std::vector<Vector3f> colour;      // shaded colour (linear 0..1)
  std::vector<Vector3f> normal;      // world normal (towards the camera), 0 for sky
  std::vector<Vector3f> position;    // world position
  std::vector<std::uint8_t> part;    // body part of person pixels
  std::vector<float> depth_without;  // per person k: [P·H·W] depth of everything but person k
  std::vector<std::int64_t> alone;   // per person: pixels covered when rendered alone
};

Vector3f face_normal(const MatrixX3d& v, std::span<const std::int32_t> faces, std::int32_t f) {
  const Vector3d a = v.row(faces[std::size_t(3 * f)]), b = v.row(faces[std::size_t(3 * f + 1)]),
                 c = v.row(faces[std::size_t(3 * f + 2)]);
  const Vector3d n = (b - a).cross(c - a);
  const double len = n.norm();
  return len > 0 ? Vector3f((n / len).cast<float>()) : Vector3f::UnitY();
}

struct SceneLook {
  Vector3d light;
  Vector3f ground_a, ground_b, sky_top, sky_bottom;
  double checker = 0.5;
};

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

// ---- the simulated backbone -------------------------------------------------------------------------------------

// A fixed random projection [out, in] with N(0, 1/in) entries, from the dataset's feature seed.
Eigen::MatrixXf projection(std::uint64_t seed, std::uint64_t which, int out, int in) {
  Rng rng(mix(seed, which));
  Eigen::MatrixXf m(out, in);
  for (int r = 0; r < out; ++r)
    for (int c = 0; c < in; ++c) m(r, c) = float(rng.normal() / std::sqrt(double(in)));
  return m;
}

std::string channel_name(const char* group, int k) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%s.%03d", group, k);
  return buf;
}

}  // namespace

const JointLimit& synth_joint_limit(int joint) {
  if (joint < 0 || joint >= smpl::kNumJoints) throw std::out_of_range("synth_joint_limit: joint out of range");
  return kLimits[joint];
}

SceneBundle generate_scene(const SynthOptions& o, const smpl::SmplModelData& body_data, int index) {
  if (const std::string m = o.validate(); !m.empty()) throw std::invalid_argument("synth options: " + m);
  const SingleThreaded single_threaded;
  const smpl::BodyModel<double> model(body_data);
  const BodyInfo info = body_info(body_data);
  const std::span<const std::int32_t> body_faces(body_data.faces);
  Rng rng(mix(o.seed, std::uint64_t(index)));
  const int W = o.width, H = o.height;

  // People, placed without overlapping footprints.
  const int want = rng.integer(o.min_persons, o.max_persons);
  std::vector<Person> persons;
  for (int k = 0; k < want; ++k) {
    Person p = make_person(k + 1, model, info, rng, o);
    bool placed = false;
    for (int attempt = 0; attempt < 200 && !placed; ++attempt) {
      const double rad = o.area_radius * std::sqrt(rng.uniform()), ang = rng.uniform(-kPi, kPi);
      const Vector3d c(rad * std::cos(ang), 0, rad * std::sin(ang));
      bool ok = true;
      for (const Person& q : persons) ok = ok && (c - q.foot_centre).norm() >= p.foot_radius + q.foot_radius + 0.1;
      if (!ok) continue;
      p.foot_centre = c;
      p.smpl.transl[0] += c.x();
      p.smpl.transl[2] += c.z();
      placed = true;
    }
    if (!placed) break;  // the area is full: fewer people (rare with the default sizes)
    pose_person(p, model);
    persons.push_back(std::move(p));
  }
  // Box occluders around the people, not touching them.
  std::vector<Box> boxes;
  const int nbox = rng.integer(o.min_occluders, o.max_occluders);
  for (int b = 0; b < nbox; ++b)
    for (int attempt = 0; attempt < 100; ++attempt) {
      const double w = rng.uniform(0.5, 1.2), d = rng.uniform(0.3, 0.8), h = rng.uniform(0.9, 1.8);
      const double rad = rng.uniform(0.6 * o.area_radius, o.area_radius + 0.9), ang = rng.uniform(-kPi, kPi);
      const double yaw = rng.uniform(-kPi, kPi);
      const Vector3d c(rad * std::cos(ang), 0, rad * std::sin(ang));
      const double radius = 0.5 * std::hypot(w, d);
      bool ok = true;
      for (const Person& q : persons) ok = ok && (c - q.foot_centre).norm() >= radius + q.foot_radius + 0.05;
      for (const Box& q : boxes) ok = ok && (c - q.centre).norm() >= radius + q.radius + 0.05;
      if (!ok) continue;
      boxes.push_back(make_box(c, w, d, h, yaw, random_colour(rng, 0.2, 0.8)));
      break;
    }
  // Cameras around the scene, looking in.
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
  // The scene size the noise is relative to: the diameter of the area the people stand in.
  const double scene_size = 2 * o.area_radius;
  SceneLook look;
  look.light = Vector3d(rng.uniform(-0.6, 0.6), 1.0, rng.uniform(-0.6, 0.6)).normalized();
  look.ground_a = random_colour(rng, 0.3, 0.7);
  look.ground_b = look.ground_a * float(rng.uniform(0.55, 0.8));
  look.sky_top = Vector3f(0.55f, 0.7f, 0.9f) * float(rng.uniform(0.8, 1.0));
  look.sky_bottom = Vector3f(0.85f, 0.88f, 0.9f) * float(rng.uniform(0.8, 1.0));
  look.checker = rng.uniform(0.4, 0.8);

  SceneBundle b;
  b.name = synth_scene_name(index);
  b.source = "synthetic";
  b.gt_cameras = gt_cams;
  b.joint_set = "smpl24";
  nlohmann::json pose_kinds = nlohmann::json::array();
  for (const Person& p : persons) {
    GtPerson g;
    g.id = p.id;
    g.joints3d = p.joints;
    g.smpl = p.smpl;
    b.persons.push_back(g);
    pose_kinds.push_back(kPoseNames[int(p.kind)]);
  }
  b.extra = {{"generator", "mvhr synth (simulated backbone: not VGGT/ROMP/DINOv3)"},
             {"seed", o.seed},
             {"index", index},
             {"occluders", boxes.size()},
             {"poses", pose_kinds},
             {"scene_size", scene_size}};

  // Render every view; ground truth per view.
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

  // Simulated backbone: noisy cameras in the first estimated camera's frame, scale-normalised.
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
  auto sample_pixel = [&](int fi, int fj) {
    const int pi = std::min(H - 1, int(std::floor((fi + 0.5) * H / fh))),
              pj = std::min(W - 1, int(std::floor((fj + 0.5) * W / fw)));
    return std::size_t(pi) * std::size_t(W) + std::size_t(pj);
  };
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
  const geom::Sim3 to_est = frame.inverse();
  // Feature maps.
  constexpr int kGeoIn = 14, kPoseIn = kNumParts + smpl::kNumJoints, kAppIn = 11;
  constexpr int kBodyPoseIn = 6 * (smpl::kNumJoints - 1);  // romp: the body pose, 6D minus the identity's
  const bool romp = o.pose_maps == "romp";
  const Eigen::MatrixXf Pgeo = projection(o.feature_seed, 1, o.geo_channels, kGeoIn);
  const Eigen::MatrixXf Ppose = projection(o.feature_seed, 2, std::max(1, o.pose_channels), kPoseIn);
  // romp: the body-pose code is added through a projection of its own, so the maps are those of pose_maps
  // heatmaps plus P_body · x on person pixels.
  const Eigen::MatrixXf Pbody =
      romp ? projection(o.feature_seed, 4, std::max(1, o.pose_channels), kBodyPoseIn) : Eigen::MatrixXf();
  // romp: each person's body pose as view v's regressor sees it, [V][person] → kBodyPoseIn values (drawn from a
  // stream of its own, so the other noise of the scene is that of pose_maps heatmaps).
  std::vector<std::vector<Eigen::VectorXf>> body_pose_seen(static_cast<std::size_t>(V));
  if (romp && o.pose_channels > 0) {
    Rng prng(mix(mix(o.seed, std::uint64_t(index)), 0x9e3779b9ull));
    for (int v = 0; v < V; ++v)
      for (const Person& person : persons) {
        Eigen::VectorXf x(kBodyPoseIn);
        for (int j = 1; j < smpl::kNumJoints; ++j) {
          Vector3d aa;
          for (int a = 0; a < 3; ++a) aa[a] = person.smpl.body_pose[std::size_t(3 * (j - 1) + a)];
          const Matrix3d R = geom::axis_angle_to_matrix(aa) * geom::so3_exp(prng.normal3() * noise.pose_rad);
          for (int c = 0; c < 2; ++c)
            for (int a = 0; a < 3; ++a) x[6 * (j - 1) + 3 * c + a] = float(R(a, c) - (a == c ? 1.0 : 0.0));
        }
        body_pose_seen[std::size_t(v)].push_back(std::move(x));
      }
  }
  // orient_maps: each person's root orientation as view v's regressor sees it, in that camera's frame, [V][person]
  // → 6D (from a stream of its own as well).
  std::vector<std::vector<Eigen::Matrix<float, 6, 1>>> root_seen(static_cast<std::size_t>(V));
  if (o.orient_maps) {
    Rng orng(mix(mix(o.seed, std::uint64_t(index)), 0x85ebca6bull));
    for (int v = 0; v < V; ++v)
      for (const Person& person : persons) {
        Vector3d aa;
        for (int a = 0; a < 3; ++a) aa[a] = person.smpl.global_orient[std::size_t(a)];
        const Matrix3d R =
            gt_cams[std::size_t(v)].R * geom::axis_angle_to_matrix(aa) * geom::so3_exp(orng.normal3() * noise.pose_rad);
        root_seen[std::size_t(v)].push_back(geom::matrix_to_rot6d(R).cast<float>());
      }
  }
  // centre_maps: each person's pelvis projected into view v with the regressor's error, (u / W, v / H), [V][person];
  // NaN where it lies behind the camera (no value written).
  std::vector<std::vector<Eigen::Vector2f>> centre_seen(static_cast<std::size_t>(V));
  if (o.centre_maps) {
    Rng crng(mix(mix(o.seed, std::uint64_t(index)), 0xc2b2ae35ull));
    for (int v = 0; v < V; ++v)
      for (const Person& person : persons) {
        const Vector3d e = crng.normal3() * noise.centre_px;  // the third component is not used
        const auto uv = gt_cams[std::size_t(v)].project(person.joints.row(0).transpose());
        centre_seen[std::size_t(v)].push_back(
            uv ? Eigen::Vector2f(float((uv->x() + e.x()) / W), float((uv->y() + e.y()) / H))
               : Eigen::Vector2f::Constant(std::numeric_limits<float>::quiet_NaN()));
      }
  }
  const Eigen::MatrixXf Papp = projection(o.feature_seed, 3, std::max(1, o.app_channels), kAppIn);
  const float ss = float(o.semantic_strength);
  for (int v = 0; v < V; ++v) {
    const ViewRender& r = renders[std::size_t(v)];
    const geom::Camera& cam = gt_cams[std::size_t(v)];
    const std::size_t nf = std::size_t(fw) * std::size_t(fh);
    FloatImage& bb = b.views[std::size_t(v)].backbone;
    bb.width = fw, bb.height = fh;
    std::vector<float> Z(nf), conf(nf);
    std::vector<std::vector<float>> geo(std::size_t(o.geo_channels), std::vector<float>(nf));
    std::vector<std::vector<float>> pose(std::size_t(o.pose_channels), std::vector<float>(nf));
    std::vector<std::vector<float>> app(std::size_t(o.app_channels), std::vector<float>(nf));
    std::vector<std::vector<float>> orient(o.orient_maps ? 6u : 0u, std::vector<float>(nf, 0.f));
    std::vector<std::vector<float>> centre(o.centre_maps ? 3u : 0u, std::vector<float>(nf, 0.f));
    // Projected joints of everyone (heatmaps), in image coordinates.
    std::vector<std::vector<Eigen::Vector2d>> joints2d(persons.size());
    for (std::size_t k = 0; k < persons.size(); ++k)
      for (int jn = 0; jn < smpl::kNumJoints; ++jn) {
        const auto uv = cam.project(persons[k].joints.row(jn).transpose());
        joints2d[k].push_back(uv ? *uv : Eigen::Vector2d(-1e6, -1e6));
      }
    const double sigma_hm = double(o.stride);
    double far = 0;
    for (float d : r.depth)
      if (std::isfinite(d)) far = std::max(far, double(d));
    far = far > 0 ? 1.5 * far : 3 * scene_size;
    std::vector<float> ztrue(nf);
    for (int fi = 0; fi < fh; ++fi)
      for (int fj = 0; fj < fw; ++fj) {
        const std::size_t p = sample_pixel(fi, fj);
        ztrue[std::size_t(fi * fw + fj)] = r.cls[p] == kSky ? float(far) : r.depth[p];
      }
    for (int fi = 0; fi < fh; ++fi)
      for (int fj = 0; fj < fw; ++fj) {
        const std::size_t q = std::size_t(fi * fw + fj);
        const std::size_t p = sample_pixel(fi, fj);
        const bool sky = r.cls[p] == kSky;
        const double z = ztrue[q];
        Z[q] = float(z / s * (1 + noise.depth_mul * rng.normal()) + noise.depth_add * scene_size / s * rng.normal());
        Z[q] = std::max(Z[q], float(2 * geom::kNearPlane));
        // Confidence: lower at depth edges (relative jump to a 4-neighbour) and on the sky.
        double edge = 0;
        const int di[4] = {-1, 1, 0, 0}, dj[4] = {0, 0, -1, 1};
        for (int n = 0; n < 4; ++n) {
          const int ni = fi + di[n], nj = fj + dj[n];
          if (ni < 0 || nj < 0 || ni >= fh || nj >= fw) continue;
          edge = std::max(edge, std::abs(double(ztrue[std::size_t(ni * fw + nj)]) - z) / z);
        }
        conf[q] =
            sky ? kSkyConfidence : float(std::clamp(0.95 * std::exp(-edge / 0.1) + 0.03 * rng.normal(), 0.02, 1.0));
        // Geometry descriptor: position, normal and depth in the estimated frame, colour, weak class code, bias.
        Eigen::Matrix<float, kGeoIn, 1> g = Eigen::Matrix<float, kGeoIn, 1>::Zero();
        const Vector3d xw =
            sky ? cam.unproject((fj + 0.5) * W / fw, (fi + 0.5) * H / fh, z) : r.position[p].cast<double>();
        const Vector3d xe = to_est.apply(xw);
        const Vector3d ne = to_est.R * r.normal[p].cast<double>();
        g << float(xe.x()), float(xe.y()), float(xe.z()), float(ne.x()), float(ne.y()), float(ne.z()), Z[q],
            r.colour[p].x(), r.colour[p].y(), r.colour[p].z(), r.cls[p] == kPersonClass ? ss : 0.f,
            r.cls[p] == kGroundClass ? ss : 0.f, r.cls[p] == kOccluderClass ? ss : 0.f, 1.f;
        const Eigen::VectorXf gf = Pgeo * g;
        for (int c = 0; c < o.geo_channels; ++c)
          geo[std::size_t(c)][q] = gf[c] + float(noise.feature_noise * rng.normal());
        if (o.pose_channels > 0) {
          Eigen::Matrix<float, kPoseIn, 1> pd = Eigen::Matrix<float, kPoseIn, 1>::Zero();
          if (r.cls[p] == kPersonClass) pd[r.part[p]] = 1.f;
          const Eigen::Vector2d uv((fj + 0.5) * W / fw, (fi + 0.5) * H / fh);
          for (std::size_t k = 0; k < persons.size(); ++k)
            for (int jn = 0; jn < smpl::kNumJoints; ++jn) {
              const double d2 = (joints2d[k][std::size_t(jn)] - uv).squaredNorm();
              pd[kNumParts + jn] = std::max(pd[kNumParts + jn], float(std::exp(-d2 / (2 * sigma_hm * sigma_hm))));
            }
          Eigen::VectorXf pf = Ppose * pd;
          if (romp && r.cls[p] == kPersonClass) pf += Pbody * body_pose_seen[std::size_t(v)][std::size_t(r.object[p])];
          for (int c = 0; c < o.pose_channels; ++c)
            pose[std::size_t(c)][q] = pf[c] + float(noise.feature_noise * rng.normal());
        }
        if (o.orient_maps && r.cls[p] == kPersonClass)
          for (int c = 0; c < 6; ++c)
            orient[std::size_t(c)][q] = root_seen[std::size_t(v)][std::size_t(r.object[p])][c];
        if (o.centre_maps && r.cls[p] == kPersonClass) {
          const Eigen::Vector2f& cu = centre_seen[std::size_t(v)][std::size_t(r.object[p])];
          if (std::isfinite(cu.x())) centre[0][q] = cu.x(), centre[1][q] = cu.y(), centre[2][q] = 1.f;
        }
        if (o.app_channels > 0) {
          Eigen::Matrix<float, kAppIn, 1> ad_ = Eigen::Matrix<float, kAppIn, 1>::Zero();
          if (r.cls[p] == kPersonClass) ad_.head<8>() = persons[std::size_t(r.object[p])].code;
          ad_.tail<3>() = r.colour[p];
          const Eigen::VectorXf af = Papp * ad_;
          for (int c = 0; c < o.app_channels; ++c)
            app[std::size_t(c)][q] = af[c] + float(noise.feature_noise * rng.normal());
        }
      }
    bb.channels["Z"] = std::move(Z);
    bb.channels["conf"] = std::move(conf);
    for (int c = 0; c < o.geo_channels; ++c) bb.channels[channel_name("geo", c)] = std::move(geo[std::size_t(c)]);
    for (int c = 0; c < o.pose_channels; ++c) bb.channels[channel_name("pose", c)] = std::move(pose[std::size_t(c)]);
    for (int c = 0; c < o.app_channels; ++c) bb.channels[channel_name("app", c)] = std::move(app[std::size_t(c)]);
    for (std::size_t c = 0; c < orient.size(); ++c) bb.channels[channel_name("orient", int(c))] = std::move(orient[c]);
    for (std::size_t c = 0; c < centre.size(); ++c) bb.channels[channel_name("centre", int(c))] = std::move(centre[c]);
  }
  return b;
}

SynthReport generate_dataset(const SynthOptions& o, const smpl::SmplModelData& body, const std::string& out_dir,
                             const std::string& config_yaml, const std::string& config_hash,
                             const std::function<void(int, int)>& on_scene) {
  if (const std::string m = o.validate(); !m.empty()) throw std::invalid_argument("synth options: " + m);
  const auto t0 = std::chrono::steady_clock::now();
  fs::create_directories(out_dir);
  const std::string meta_path = out_dir + "/synth.json";
  if (fs::exists(meta_path)) {
    nlohmann::json meta;
    try {
      std::ifstream in(meta_path);
      meta = nlohmann::json::parse(in);
    } catch (const std::exception& e) {
      throw std::runtime_error(meta_path + ": not valid JSON (" + e.what() + ")");
    }
    if (!meta.contains("config_hash") || !meta["config_hash"].is_string())
      throw std::runtime_error(meta_path + ": \"config_hash\": missing or not a string");
    if (meta["config_hash"].get<std::string>() != config_hash)
      throw std::runtime_error(meta_path + ": this folder was generated from a different config (hash " +
                               meta["config_hash"].get<std::string>() + ", now " + config_hash +
                               "); choose another --out or delete the folder");
  } else {
    const nlohmann::json meta = {{"config_hash", config_hash}, {"config", config_yaml}, {"scenes", o.scenes}};
    write_file_atomic(meta_path, meta.dump(2) + "\n");
  }
  SynthReport rep;
  std::mutex mu;
  std::atomic<int> done{0};
  std::exception_ptr error;
  int generated = 0, skipped = 0, severe = 0;
  const int threads = std::max(1, o.threads);
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads) reduction(+ : generated, skipped, severe)
  for (int k = 0; k < o.scenes; ++k) {
    {
      std::lock_guard<std::mutex> lock(mu);
      if (error) continue;
    }
    try {
      const std::string name = synth_scene_name(k);
      const std::string final_dir = out_dir + "/" + name;
      if (fs::exists(final_dir + "/scene.json")) {
        ++skipped;
      } else {
        const SceneBundle bundle = generate_scene(o, body, k);
        const std::string tmp = out_dir + "/.partial-" + name;
        fs::remove_all(tmp);
        write_bundle(tmp, bundle);
        fs::remove_all(final_dir);
        fs::rename(tmp, final_dir);
        ++generated;
        if (bundle.occlusion && (*bundle.occlusion)["severe"].get<bool>()) ++severe;
      }
      const int d = ++done;
      if (on_scene) {
        std::lock_guard<std::mutex> lock(mu);
        on_scene(d, o.scenes);
      }
    } catch (...) {
      std::lock_guard<std::mutex> lock(mu);
      if (!error) error = std::current_exception();
    }
  }
  if (error) std::rethrow_exception(error);
  // Seeded split of the scene names.
  std::vector<std::string> names;
  for (int k = 0; k < o.scenes; ++k) names.push_back(synth_scene_name(k));
  Rng rng(mix(o.seed, 0x5b117ull));
  for (std::size_t i = names.size(); i > 1; --i) std::swap(names[i - 1], names[std::size_t(rng.uniform() * double(i))]);
  const std::size_t n = names.size();
  const std::size_t ntrain = std::size_t(std::llround(o.split[0] * double(n)));
  const std::size_t nval = std::min(n - ntrain, std::size_t(std::llround(o.split[1] * double(n))));
  auto sorted = [](std::vector<std::string> v) {
    std::sort(v.begin(), v.end());
    return v;
  };
  const nlohmann::json splits = {
      {"train", sorted({names.begin(), names.begin() + std::ptrdiff_t(ntrain)})},
      {"val", sorted({names.begin() + std::ptrdiff_t(ntrain), names.begin() + std::ptrdiff_t(ntrain + nval)})},
      {"test", sorted({names.begin() + std::ptrdiff_t(ntrain + nval), names.end()})}};
  write_file_atomic(out_dir + "/splits.json", splits.dump(2) + "\n");
  rep.generated = generated;
  rep.skipped = skipped;
  rep.severe = severe;
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return rep;
}

}  // namespace mvhr::scene
