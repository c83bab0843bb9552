#include "scene/synth.h"

#include <omp.h>

#include <cmath>
#include <cstdio>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "scene/synth_internal.h"
#include "smpl/lbs.h"

// The generator is split by role: synth_people.cc (bodies, poses, clothing, occluders, placement), synth_cameras.cc
// (ground-truth cameras and the backbone's noisy estimated ones), synth_render.cc (rendering, images, ground truth
// per view, detections), synth_maps.cc (the backbone maps) and synth_dataset.cc (the dataset folder, resume,
// splits). This file holds the options and generate_scene, which runs the stages in their fixed order.

namespace mvhr::scene {

using synth_internal::body_info;
using synth_internal::BodyInfo;
using synth_internal::kPoseNames;
using synth_internal::mix;
using synth_internal::Person;
using synth_internal::place_cameras;
using synth_internal::place_occluders;
using synth_internal::place_people;
using synth_internal::random_look;
using synth_internal::render_views;
using synth_internal::Rng;
using synth_internal::SceneLayout;
using synth_internal::simulate_cameras;
using synth_internal::simulate_maps;
using synth_internal::ViewRender;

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

}  // namespace

SceneBundle generate_scene(const SynthOptions& o, const smpl::SmplModelData& body_data, int index) {
  if (const std::string m = o.validate(); !m.empty()) throw std::invalid_argument("synth options: " + m);
  const SingleThreaded single_threaded;
  const smpl::BodyModel<double> model(body_data);
  const BodyInfo info = body_info(body_data);
  const std::span<const std::int32_t> body_faces(body_data.faces);
  Rng rng(mix(o.seed, std::uint64_t(index)));

  // People, placed without overlapping footprints; box occluders around them, not touching them; cameras around
  // the scene, looking in; the look (light, ground, sky). The order of these draws is part of the dataset.
  SceneLayout scene;
  scene.persons = place_people(o, model, info, rng);
  scene.boxes = place_occluders(o, scene.persons, rng);
  scene.gt_cams = place_cameras(o, rng);
  // The scene size the noise is relative to: the diameter of the area the people stand in.
  scene.scene_size = 2 * o.area_radius;
  scene.look = random_look(rng);

  SceneBundle b;
  b.name = synth_scene_name(index);
  b.source = "synthetic";
  b.gt_cameras = scene.gt_cams;
  b.joint_set = "smpl24";
  nlohmann::json pose_kinds = nlohmann::json::array();
  for (const Person& p : scene.persons) {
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
             {"occluders", scene.boxes.size()},
             {"poses", pose_kinds},
             {"scene_size", scene.scene_size}};

  // Render every view; ground truth per view.
  const std::vector<ViewRender> renders = render_views(o, index, scene, info, body_faces, rng, b);
  // Simulated backbone: noisy cameras in the first estimated camera's frame, scale-normalised, then the maps.
  const geom::Sim3 frame = simulate_cameras(o, scene, renders, rng, b);
  simulate_maps(o, index, scene, renders, frame, rng, b);
  return b;
}

}  // namespace mvhr::scene
