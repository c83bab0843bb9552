// Internal to the synthetic scene generator (scene/synth*.cc only): its random numbers, the scene's objects, the
// rendered views and the stages generate_scene runs, in the order it runs them.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <numbers>
#include <random>
#include <span>
#include <vector>

#include "geom/camera.h"
#include "geom/se3.h"
#include "scene/bundle.h"
#include "scene/synth.h"
#include "smpl/lbs.h"
#include "smpl/model_io.h"

namespace mvhr::scene::synth_internal {

using Eigen::Matrix3d;
using Eigen::MatrixX3d;
using Eigen::Vector3d;
using Eigen::Vector3f;

inline constexpr double kPi = std::numbers::pi;

// Deterministic random numbers: mt19937_64 (fully specified by the standard) with our own uniform and normal
// transforms, so the same (seed, index) gives the same scene with any standard library. Every draw of a scene comes
// from one Rng (and a few streams of their own, seeded with mix) in a fixed order: the stages below must run in the
// order generate_scene runs them. Defined inline here, Box–Muller's loop included, as the generator always had it.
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

inline std::uint64_t mix(std::uint64_t a, std::uint64_t b) {  // splitmix64 of a combination
  std::uint64_t z = a * 0x9e3779b97f4a7c15ull + b + 0x632be59bd9b4e019ull;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

// ---- people and occluders (synth_people.cc) -----------------------------------------------------------------------

enum class PoseKind { kStanding, kWalking, kReaching, kCrouching };
inline constexpr const char* kPoseNames[] = {"standing", "walking", "reaching", "crouching"};

// Body parts for the pose features: torso, head, left arm, right arm, left leg, right leg.
inline constexpr int kNumParts = 6;
inline constexpr int kPartOfJoint[smpl::kNumJoints] = {0, 4, 5, 0, 4, 5, 0, 4, 5, 0, 4, 5,
                                                       1, 0, 0, 1, 2, 3, 2, 3, 2, 3, 2, 3};

struct BodyInfo {           // per-vertex data of the model shared by every person
  std::vector<int> driver;  // [V] the joint with the largest skinning weight
  MatrixX3d rest;           // [V, 3] template vertices
};

BodyInfo body_info(const smpl::SmplModelData& m);

inline Vector3f random_colour(Rng& rng, double lo = 0.1, double hi = 0.9) {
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

// People with random poses, shapes and clothing, placed within o.area_radius without overlapping footprints and
// posed; fewer than drawn when the area is full.
std::vector<Person> place_people(const SynthOptions& o, const smpl::BodyModel<double>& model, const BodyInfo& info,
                                 Rng& rng);
// Box occluders around the people, touching neither them nor each other.
std::vector<Box> place_occluders(const SynthOptions& o, const std::vector<Person>& persons, Rng& rng);

// ---- ground-truth cameras (synth_cameras.cc) ----------------------------------------------------------------------

// The cameras around the scene, looking in (names cam00, cam01, ...).
std::vector<geom::Camera> place_cameras(const SynthOptions& o, Rng& rng);

// ---- rendering, ground truth per view and detections (synth_render.cc) --------------------------------------------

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

struct SceneLook {
  Vector3d light;
  Vector3f ground_a, ground_b, sky_top, sky_bottom;
  double checker = 0.5;
};

SceneLook random_look(Rng& rng);

// What the stages after the layout share: the people, occluders, cameras and look of one scene.
struct SceneLayout {
  std::vector<Person> persons;
  std::vector<Box> boxes;
  std::vector<geom::Camera> gt_cams;
  double scene_size = 0;  // what the noise is relative to: the diameter of the area the people stand in
  SceneLook look;
};

// Renders every view and writes b.views (image, instances, detections), b.keypoints2d and b.occlusion; returns the
// renders, [V].
std::vector<ViewRender> render_views(const SynthOptions& o, int index, const SceneLayout& scene, const BodyInfo& info,
                                     std::span<const std::int32_t> body_faces, Rng& rng, SceneBundle& b);

// ---- the simulated backbone (synth_cameras.cc, synth_maps.cc) -----------------------------------------------------

// The image pixel a feature-map pixel (fi, fj) of an fw × fh map samples.
inline std::size_t feature_sample_pixel(int W, int H, int fw, int fh, int fi, int fj) {
  const int pi = std::min(H - 1, int(std::floor((fi + 0.5) * H / fh))),
            pj = std::min(W - 1, int(std::floor((fj + 0.5) * W / fw)));
  return std::size_t(pi) * std::size_t(W) + std::size_t(pj);
}

// The estimated cameras: noisy, in the first estimated camera's frame, scale-normalised. Writes b.frame and
// b.cameras and returns the frame (estimated → world).
geom::Sim3 simulate_cameras(const SynthOptions& o, const SceneLayout& scene, const std::vector<ViewRender>& renders,
                            Rng& rng, SceneBundle& b);
// The backbone maps of every view (b.views[v].backbone): depth, confidence and the geometry, pose, appearance,
// orientation and centre channels, in the estimated `frame`.
void simulate_maps(const SynthOptions& o, int index, const SceneLayout& scene, const std::vector<ViewRender>& renders,
                   const geom::Sim3& frame, Rng& rng, SceneBundle& b);

}  // namespace mvhr::scene::synth_internal
