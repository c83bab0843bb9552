// The synthetic multi-view multi-person scene generator: people (the generated SMPL-compatible test body, posed),
// a textured ground plane and box occluders, cameras around them, rendered images, instance masks, ground truth
// (cameras, SMPL, joints, 2D keypoints with visibility, occlusion) and SIMULATED backbone outputs (noisy estimated
// cameras in a VGGT-like normalised frame, depth, confidence and geometry / pose / appearance feature maps).
// The simulator stands in for VGGT, ROMP and DINOv3, which are not available here; it is not a model of them.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "scene/bundle.h"
#include "smpl/model_io.h"
#include "util/options.h"

namespace mvhr::scene {

enum class NoisePreset { kDefault, kHard, kCustom, kCount };
constexpr std::array<EnumName<NoisePreset>, 3> enum_table(NoisePreset) {
  return {{{NoisePreset::kDefault, "default"}, {NoisePreset::kHard, "hard"}, {NoisePreset::kCustom, "custom"}}};
}

// Noise of the simulated backbone. The presets fix the four values (default: 1°, 2 %, 1 %, 0.5 %; hard: 3°, 5 %,
// 3 %, 1.5 %); `custom` uses the fields as given.
struct BackboneNoiseOptions {
  NoisePreset preset = NoisePreset::kDefault;
  double rotation_deg = 1.0;       // RMS rotation error of the estimated cameras (degrees)
  double translation_frac = 0.02;  // RMS camera-centre error / scene size (= 2·area_radius, the people area)
  double depth_mul = 0.01;         // multiplicative depth noise (std)
  double depth_add = 0.005;        // additive depth noise (std, as a fraction of the scene size)
  double feature_noise = 0.1;      // std of the noise added to every feature channel
  double pose_rad = 0.15;          // pose_maps romp, orient_maps: per-joint error of the simulated regressor (rad)
  double centre_px = 3.0;          // centre_maps: error of each person's 2D body centre, per axis (px)
  double keypoint_px = 3.0;        // detections: error of each detected 2D joint, per axis (px)
  template <class V>
  void visit(V& v) {
    v("preset", preset, "default | hard | custom (custom: the four values below)");
    v("rotation_deg", rotation_deg, "RMS camera rotation error (deg), custom only", InRange{0, 45});
    v("translation_frac", translation_frac, "RMS camera-centre error / scene size, custom only", InRange{0, 1});
    v("depth_mul", depth_mul, "multiplicative depth noise std, custom only", InRange{0, 1});
    v("depth_add", depth_add, "additive depth noise std / scene size, custom only", InRange{0, 1});
    v("feature_noise", feature_noise, "std of the noise on every feature channel", InRange{0, 10});
    v("pose_rad", pose_rad,
      "pose_maps romp and orient_maps: std (rad) of the per-joint axis-angle error of the simulated body-pose "
      "regressor (the root included), drawn per person and view",
      InRange{0, 3.2});
    v("centre_px", centre_px,
      "centre_maps: std (px, per image axis) of the error of each person's 2D body centre, drawn per person and view",
      InRange{0, 1000});
    v("keypoint_px", keypoint_px,
      "detections: std (px, per image axis) of the error of each detected 2D joint, drawn per joint, person and view "
      "(the triangulation baseline's simulated detections)",
      InRange{0, 1000});
  }
  // The values in force after the preset.
  BackboneNoiseOptions resolved() const;
};

struct SynthOptions {
  int scenes = 200;
  std::uint64_t seed = 0;
  int min_persons = 1, max_persons = 4;
  int min_views = 4, max_views = 4;
  int width = 256, height = 256;
  int min_occluders = 1, max_occluders = 4;
  double area_radius = 1.6;                                     // people stand within this disc (m)
  double camera_distance_min = 3.8, camera_distance_max = 6.0;  // from the scene centre (m)
  double camera_height_min = 0.6, camera_height_max = 2.6;      // camera centre above the ground (m)
  double focal_min = 0.9, focal_max = 1.4;                      // fx = fy = focal · width
  double pose_variation = 1.0;                                  // scales the random joint-angle jitter
  std::vector<double> split = {0.8, 0.1, 0.1};                  // train, val, test fractions
  // Simulated backbone.
  int stride = 8;         // feature map = image / stride
  int geo_channels = 16;  // geo.NNN
  int pose_channels = 8;  // pose.NNN (0: none written)
  // What the pose maps encode. heatmaps: the pixel's body part and every person's 2D joint heatmaps. romp: also,
  // on person pixels, that person's body pose (23 joints, 6D minus the identity's) with a per-view error of
  // noise.pose_rad, as a single-view regressor's parameter maps give it (ROMP predicts SMPL per pixel).
  std::string pose_maps = "heatmaps";
  // orient.000..005: on person pixels, that person's root orientation in the view's camera frame (6D: the first
  // two columns of the rotation, [R00 R10 R20 R01 R11 R21]) with a per-view error of noise.pose_rad, 0 elsewhere:
  // the global orientation a single-view regressor (ROMP) predicts, which only that view's camera relates to the
  // other views. Drawn from a stream of its own: every other channel is the same with or without them.
  bool orient_maps = false;
  // centre.000..002: on person pixels, that person's body centre (the pelvis joint) projected into the view, with
  // a per-view error of noise.centre_px: (u / W, v / H, 1), 0 elsewhere (the third channel marks the support). The
  // 2D centre a bottom-up single-view regressor finds each person by (ROMP's body-centre heatmap). A stream of its
  // own as well.
  bool centre_maps = false;
  // views/<v>/keypoints2d.json: a 2D keypoint detector's output per person region of instances.png, every joint at
  // its projection with a per-axis error of noise.keypoint_px (confidence 1 visible, 0 occluded). What the
  // triangulation baseline triangulates and the test-time person fit (refine.persons) fits the bodies to. A stream
  // of its own as well.
  bool detections = true;
  int app_channels = 8;            // app.NNN (0: none written)
  double semantic_strength = 0.3;  // weight of the class code (person / ground / occluder) in the geometry features
  std::uint64_t feature_seed = 7;  // the fixed random projections (shared by every scene of a dataset)
  BackboneNoiseOptions noise;
  int threads = 2;  // scenes generated in parallel (the output does not depend on it)

  template <class V>
  void visit(V& v) {
    v("scenes", scenes, "number of scenes", Positive{});
    v("seed", seed, "random seed (scene k uses (seed, k))");
    v("min_persons", min_persons, "fewest people per scene", InRange{1, 8});
    v("max_persons", max_persons, "most people per scene", InRange{1, 8});
    v("min_views", min_views, "fewest cameras per scene", InRange{1, 32});
    v("max_views", max_views, "most cameras per scene", InRange{1, 32});
    v("width", width, "image width (px)", InRange{16, 4096});
    v("height", height, "image height (px)", InRange{16, 4096});
    v("min_occluders", min_occluders, "fewest box occluders", InRange{0, 16});
    v("max_occluders", max_occluders, "most box occluders", InRange{0, 16});
    v("area_radius", area_radius, "people stand within this radius of the centre (m)", InRange{0.5, 10});
    v("camera_distance_min", camera_distance_min, "nearest camera distance from the centre (m)", InRange{1, 50});
    v("camera_distance_max", camera_distance_max, "farthest camera distance from the centre (m)", InRange{1, 50});
    v("camera_height_min", camera_height_min, "lowest camera height (m)", InRange{0.1, 20});
    v("camera_height_max", camera_height_max, "highest camera height (m)", InRange{0.1, 20});
    v("focal_min", focal_min, "smallest focal length / width", InRange{0.3, 5});
    v("focal_max", focal_max, "largest focal length / width", InRange{0.3, 5});
    v("pose_variation", pose_variation, "scale of the random joint-angle jitter", InRange{0, 3});
    v("split", split, "train, val, test fractions (sum 1)", InRange{0, 1});
    v("stride", stride, "image pixels per feature pixel", InRange{1, 64});
    v("geo_channels", geo_channels, "geometry feature channels", InRange{1, 512});
    v("pose_channels", pose_channels, "pose feature channels (0: none)", InRange{0, 512});
    v("pose_maps", pose_maps,
      "what the pose maps encode: heatmaps (body part + 2D joint heatmaps) | romp (also the person's body pose, "
      "per view with noise.pose_rad error, as a ROMP-like regressor's parameter maps)",
      OneOf{"heatmaps", "romp"});
    v("orient_maps", orient_maps,
      "also write orient.000..005: each person's root orientation in the view's camera frame (6D), with a per-view "
      "error of noise.pose_rad, as a single-view regressor's global orientation");
    v("centre_maps", centre_maps,
      "also write centre.000..002: each person's projected body centre (pelvis) in the view, (u/W, v/H, 1) on its "
      "pixels, with a per-view error of noise.centre_px, as a single-view regressor's body-centre map");
    v("detections", detections,
      "also write views/<v>/keypoints2d.json: a 2D keypoint detector's joints per person region, with a per-joint "
      "error of noise.keypoint_px (confidence 1 visible, 0 occluded)");
    v("app_channels", app_channels, "appearance feature channels (0: none)", InRange{0, 512});
    v("semantic_strength", semantic_strength, "class-code weight in the geometry features", InRange{0, 10});
    v("feature_seed", feature_seed, "seed of the fixed feature projections");
    v.section("noise", noise, "simulated backbone noise");
    v("threads", threads, "scenes generated at once", InRange{1, 256});
  }
  std::string validate() const;  // min ≤ max pairs, split sums to 1, size divisible by stride
};

// A synth config file's layout, as `mvhr synth --config` reads it: everything under "synth:", so the same
// section can sit in a training or sweep config.
struct SynthConfigFile {
  SynthOptions synth;
  template <class V>
  void visit(V& v) {
    v.section("synth", synth, "the synthetic dataset");
  }
};

// The generator's joint limits: bounds of each joint's axis-angle components (x, y, z) in SMPL's rest frame
// (x: the body's left, y: up, z: forward); joint 0 (the global orientation) is a yaw about y, not limited here.
struct JointLimit {
  double lo[3], hi[3];
};
const JointLimit& synth_joint_limit(int joint);

// One generated scene (index k of the dataset; deterministic in (options, k)).
SceneBundle generate_scene(const SynthOptions& options, const smpl::SmplModelData& body, int index);

// The scene folder name of index k: "scene_0007".
std::string synth_scene_name(int index);

struct SynthReport {
  int generated = 0, skipped = 0;  // skipped: already complete from an earlier run with the same config
  int severe = 0;                  // scenes marked severely occluded
  double seconds = 0;
};

// Writes options.scenes bundles under out_dir plus splits.json and synth.json (the resolved config and its hash).
// Each scene is written to a hidden temporary folder and renamed when complete, so an interrupted run leaves no
// half-written scene and a rerun with the same config continues; a folder made from a different config is an
// error (std::runtime_error naming synth.json). `config_yaml` / `config_hash` describe the options for synth.json.
// on_scene(done, total) reports progress.
SynthReport generate_dataset(const SynthOptions& options, const smpl::SmplModelData& body, const std::string& out_dir,
                             const std::string& config_yaml, const std::string& config_hash,
                             const std::function<void(int, int)>& on_scene = {});

}  // namespace mvhr::scene
