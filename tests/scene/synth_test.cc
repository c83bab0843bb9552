// The synthetic generator: determinism (same seed → same bytes, any thread count), ground truth consistent with
// the pictures (joints on masks, keypoints = projected joints, visibility against a depth buffer rendered here
// without the person), estimated cameras off by the configured amount, backbone depth on the true surfaces,
// splits, resume, poses within limits, people on the ground and apart.
#include "scene/synth.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <set>

#include "geom/rotation.h"
#include "scene/mesh_raster.h"
#include "smpl/lbs.h"
#include "smpl/test_body.h"

namespace mvhr::scene {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

const smpl::SmplModelData& body() {
  static const smpl::SmplModelData b = smpl::make_test_body();
  return b;
}

SynthOptions small_options() {
  SynthOptions o;
  o.scenes = 3;
  o.width = 96;
  o.height = 80;
  o.stride = 8;
  o.geo_channels = 4;
  o.pose_channels = 3;
  o.app_channels = 2;
  o.seed = 11;
  return o;
}

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("mvhr_synth_test_" + name);
  fs::remove_all(d);
  return d;
}

std::map<std::string, std::string> read_tree(const fs::path& root) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    if (!e.is_regular_file()) continue;
    std::ifstream in(e.path(), std::ios::binary);
    files[fs::relative(e.path(), root).string()] = std::string(std::istreambuf_iterator<char>(in), {});
  }
  return files;
}

// Posed vertices of a ground-truth person (the same model and parameters the generator used); `joints` [24, 3].
Eigen::MatrixX3d posed_vertices(const GtPerson& p, Eigen::MatrixX3d* joints = nullptr) {
  static const smpl::BodyModel<double> model(body());
  smpl::SmplParams sp;
  sp.pose = p.smpl->global_orient;
  sp.pose.insert(sp.pose.end(), p.smpl->body_pose.begin(), p.smpl->body_pose.end());
  sp.betas = p.smpl->betas;
  sp.transl = {p.smpl->transl[0], p.smpl->transl[1], p.smpl->transl[2]};
  const smpl::PosedBody b = smpl::pose_body(model, sp);
  Eigen::MatrixX3d v(b.vertices.shape()[0], 3);
  for (Eigen::Index i = 0; i < v.rows(); ++i)
    for (int k = 0; k < 3; ++k) v(i, k) = b.vertices[i * 3 + k];
  if (joints) {
    joints->resize(24, 3);
    for (int j = 0; j < 24; ++j)
      for (int k = 0; k < 3; ++k) (*joints)(j, k) = b.joints[j * 3 + k];
  }
  return v;
}

TEST(Synth, SameSeedSameBytesWhateverTheThreadCount) {
  SynthOptions o = small_options();
  const fs::path a = temp_dir("det_a"), b = temp_dir("det_b");
  o.threads = 2;
  generate_dataset(o, body(), a.string(), "cfg", "h1");
  o.threads = 1;
  generate_dataset(o, body(), b.string(), "cfg", "h1");
  const auto fa = read_tree(a), fb = read_tree(b);
  ASSERT_EQ(fa.size(), fb.size());
  EXPECT_GT(fa.size(), 3u * 8u);
  for (const auto& [name, bytes] : fa) EXPECT_TRUE(fb.count(name) && fb.at(name) == bytes) << name;
  // Another seed gives other scenes.
  o.seed = 12;
  const SceneBundle s0 = generate_scene(o, body(), 0);
  o.seed = 11;
  const SceneBundle s1 = generate_scene(o, body(), 0);
  EXPECT_NE(s0.persons[0].joints3d, s1.persons[0].joints3d);
  // Every bundle passes the validator.
  for (const std::string& bundle : find_bundles(a.string())) EXPECT_THAT(validate_bundle(bundle), ::testing::IsEmpty());
}

TEST(Synth, KeypointsAreTheProjectedJointsAndVisibleOnesLandOnTheMask) {
  SynthOptions o = small_options();
  o.width = o.height = 128;
  o.min_persons = 2;
  o.max_persons = 4;
  int visible = 0, on_mask = 0, hidden_in_image = 0, hidden_off_mask = 0;
  for (int k = 0; k < 4; ++k) {
    const SceneBundle b = generate_scene(o, body(), k);
    for (std::size_t v = 0; v < b.views.size(); ++v) {
      const geom::Camera& cam = b.gt_cameras[v];
      for (const GtPerson& p : b.persons) {
        const auto& kps = b.keypoints2d.at(cam.name).at(p.id);
        ASSERT_EQ(kps.size(), 24u);
        for (int j = 0; j < 24; ++j) {
          const auto uv = cam.project(p.joints3d.row(j).transpose());
          ASSERT_TRUE(uv.has_value());
          EXPECT_NEAR(kps[std::size_t(j)].u, uv->x(), 1e-9);
          EXPECT_NEAR(kps[std::size_t(j)].v, uv->y(), 1e-9);
          const int pj = int(std::floor(uv->x())), pi = int(std::floor(uv->y()));
          const bool inside = pj >= 0 && pi >= 0 && pj < cam.width && pi < cam.height;
          if (!inside) {
            EXPECT_EQ(kps[std::size_t(j)].visible, 0);
            continue;
          }
          const int id = b.views[v].instances(pi, pj);
          if (kps[std::size_t(j)].visible) {
            ++visible;
            on_mask += id == p.id;
          } else {
            ++hidden_in_image;
            hidden_off_mask += id != p.id;
          }
        }
      }
    }
  }
  ASSERT_GT(visible, 200);
  // A joint sits inside its own body, so a visible joint's pixel shows that body (a joint right at the silhouette
  // of a thin limb may fall on the pixel beside it: allow 2 %).
  EXPECT_GE(on_mask, 0.98 * visible) << on_mask << " of " << visible;
  // A hidden joint in the image has something else in front of it, which also hides the body surface there.
  EXPECT_EQ(hidden_off_mask, hidden_in_image);
}

TEST(Synth, VisibilityMatchesADepthBufferRenderedWithoutThePerson) {
  SynthOptions o = small_options();
  o.width = o.height = 128;
  o.min_persons = o.max_persons = 4;
  o.min_occluders = o.max_occluders = 0;  // people occlude each other only; the ground never hides a joint above it
  int compared = 0, hidden = 0;
  for (int k = 0; k < 3; ++k) {
    const SceneBundle b = generate_scene(o, body(), k);
    std::vector<Eigen::MatrixX3d> verts;
    for (const GtPerson& p : b.persons) verts.push_back(posed_vertices(p));
    for (const geom::Camera& cam : b.gt_cameras) {
      std::vector<RasterLayer> layers;
      for (const auto& v : verts) layers.push_back(rasterize_mesh(cam, v, body().faces));
      for (std::size_t q = 0; q < b.persons.size(); ++q) {
        const GtPerson& p = b.persons[q];
        for (int j = 0; j < 24; ++j) {
          const Eigen::Vector3d xc = cam.to_camera(p.joints3d.row(j).transpose());
          const double u = cam.fx * xc.x() / xc.z() + cam.cx, v = cam.fy * xc.y() / xc.z() + cam.cy;
          const int pj = int(std::floor(u)), pi = int(std::floor(v));
          if (pj < 0 || pi < 0 || pj >= cam.width || pi >= cam.height) continue;
          const std::size_t px = std::size_t(pi) * std::size_t(cam.width) + std::size_t(pj);
          double front = std::numeric_limits<double>::infinity();
          for (std::size_t r = 0; r < layers.size(); ++r)
            if (r != q) front = std::min(front, double(layers[r].depth[px]));
          const int expect = xc.z() < front ? 1 : 0;
          EXPECT_EQ(b.keypoints2d.at(cam.name).at(p.id)[std::size_t(j)].visible, expect) << cam.name << " " << j;
          ++compared;
          hidden += 1 - expect;
        }
      }
    }
  }
  EXPECT_GT(compared, 500);
  EXPECT_GT(hidden, 5) << "no mutual occlusion exercised";
}

// Rotation angle (deg) between two rotations.
double angle_deg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  const double c = std::clamp(((a * b.transpose()).trace() - 1) / 2, -1.0, 1.0);
  return std::acos(c) * 180 / std::numbers::pi;
}

TEST(Synth, EstimatedCamerasDifferFromTheTruthByTheConfiguredAmount) {
  SynthOptions o = small_options();
  o.min_views = o.max_views = 8;
  o.noise.preset = NoisePreset::kCustom;
  o.noise.rotation_deg = 2.0;
  o.noise.translation_frac = 0.05;
  double sum_rot2 = 0, sum_t2 = 0;
  int n = 0;
  for (int k = 0; k < 12; ++k) {
    const SceneBundle b = generate_scene(o, body(), k);
    ASSERT_TRUE(b.frame.has_value());
    const geom::Sim3& F = *b.frame;  // estimated → world
    const double size = b.extra.at("scene_size").get<double>();
    // The first estimated camera is the estimated frame itself.
    EXPECT_LT((b.cameras[0].R - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    EXPECT_LT(b.cameras[0].t.norm(), 1e-12);
    for (std::size_t v = 0; v < b.cameras.size(); ++v) {
      const geom::Camera& e = b.cameras[v];
      const geom::Camera& g = b.gt_cameras[v];
      EXPECT_EQ(e.fx, g.fx);
      const Eigen::Matrix3d R_world = e.R * F.R.transpose();  // the estimated camera's rotation in the true world
      const Eigen::Vector3d C_world = F.apply(e.center());
      sum_rot2 += std::pow(angle_deg(R_world, g.R), 2);
      sum_t2 += (C_world - g.center()).squaredNorm() / (size * size);
      ++n;
    }
  }
  const double rms_rot = std::sqrt(sum_rot2 / n), rms_t = std::sqrt(sum_t2 / n);
  // 96 cameras: the RMS of 3 normal components has a relative spread of about 1/sqrt(2·288) ≈ 4 %; allow 20 %.
  EXPECT_NEAR(rms_rot, 2.0, 0.4) << n << " cameras";
  EXPECT_NEAR(rms_t, 0.05, 0.01);
  // Without noise the estimated cameras are the true ones up to the frame, exactly.
  o.noise.rotation_deg = 0;
  o.noise.translation_frac = 0;
  const SceneBundle b = generate_scene(o, body(), 0);
  for (std::size_t v = 0; v < b.cameras.size(); ++v) {
    EXPECT_LT(angle_deg(b.cameras[v].R * b.frame->R.transpose(), b.gt_cameras[v].R), 1e-6);
    EXPECT_LT((b.frame->apply(b.cameras[v].center()) - b.gt_cameras[v].center()).norm(), 1e-9);
  }
}

TEST(Synth, BackboneDepthLiesOnTheTrueSurfacesAndTheFrameIsNormalised) {
  SynthOptions o = small_options();
  o.width = o.height = 128;
  o.noise.preset = NoisePreset::kCustom;
  o.noise.rotation_deg = o.noise.translation_frac = o.noise.depth_mul = o.noise.depth_add = 0;
  const SceneBundle b = generate_scene(o, body(), 1);
  std::vector<Eigen::MatrixX3d> verts;
  for (const GtPerson& p : b.persons) verts.push_back(posed_vertices(p));
  double dist_sum = 0;
  int n = 0, on_person = 0, near_body = 0;
  for (std::size_t v = 0; v < b.views.size(); ++v) {
    const FloatImage& bb = b.views[v].backbone;
    ASSERT_EQ(bb.width, 16);
    ASSERT_EQ(bb.height, 16);
    for (const char* c : {"Z", "conf", "geo.000", "geo.003", "pose.002", "app.001"}) EXPECT_TRUE(bb.has(c)) << c;
    EXPECT_FALSE(bb.has("geo.004"));
    const auto& Z = bb.channels.at("Z");
    const auto& conf = bb.channels.at("conf");
    const geom::Camera fcam = b.cameras[v].resized(bb.width, bb.height);
    for (int i = 0; i < bb.height; ++i)
      for (int j = 0; j < bb.width; ++j) {
        const std::size_t q = std::size_t(i * bb.width + j);
        EXPECT_GE(conf[q], 0.f);
        EXPECT_LE(conf[q], 1.f);
        if (conf[q] < 0.015f) continue;  // the sky (0.01; surfaces have ≥ 0.02)
        const Eigen::Vector3d xe = fcam.unproject(j + 0.5, i + 0.5, Z[q]);
        dist_sum += xe.norm();  // camera 0 sits at the estimated frame's origin
        ++n;
        // The feature pixel's image point (stride 8: pixel 8j + 4) shows person k → the point is on its body.
        const int id = b.views[v].instances(8 * i + 4, 8 * j + 4);
        if (id == 0) continue;
        ++on_person;
        const Eigen::Vector3d xw = b.frame->apply(xe);
        const auto& V = verts[std::size_t(id - 1)];
        const double d = (V.rowwise() - xw.transpose()).rowwise().norm().minCoeff();
        near_body += d < 0.05;
      }
  }
  ASSERT_GT(n, 100);
  // The generator normalises by the mean distance of the points it samples from camera 0 (sky excluded).
  EXPECT_NEAR(dist_sum / n, 1.0, 0.02);
  ASSERT_GT(on_person, 10);
  EXPECT_GE(near_body, 0.95 * on_person) << near_body << " of " << on_person;
}

// pose_maps romp: the pose maps are those of pose_maps heatmaps plus, on each person pixel, one code per person and
// view (P_body · x, x its body pose as that view's simulated regressor sees it); with noise.pose_rad = 0 a person's
// code is the same in every view and differs between people, with pose_rad > 0 it differs between views. The
// other channels do not change.
TEST(Synth, RompPoseMapsAddOneBodyPoseCodePerPersonAndView) {
  SynthOptions o = small_options();
  o.width = o.height = 128;
  o.min_persons = o.max_persons = 3;
  o.pose_channels = 5;
  const SceneBundle h = generate_scene(o, body(), 2);
  o.pose_maps = "romp";
  o.noise.pose_rad = 0;
  const SceneBundle exact = generate_scene(o, body(), 2);
  o.noise.pose_rad = 0.2;
  const SceneBundle noisy = generate_scene(o, body(), 2);
  using Code = Eigen::VectorXd;
  // (view, person id) → the code, checked to be the same at every pixel of that person in that view.
  auto codes = [&](const SceneBundle& r) {
    std::map<std::pair<std::size_t, int>, Code> out;
    for (std::size_t v = 0; v < r.views.size(); ++v) {
      const FloatImage &a = r.views[v].backbone, &b = h.views[v].backbone;
      for (const char* c : {"Z", "conf", "geo.000", "geo.003", "app.001"})
        EXPECT_EQ(a.channels.at(c), b.channels.at(c)) << c;
      for (int i = 0; i < a.height; ++i)
        for (int j = 0; j < a.width; ++j) {
          const std::size_t q = std::size_t(i * a.width + j);
          Code d(o.pose_channels);
          for (int c = 0; c < o.pose_channels; ++c) {
            const std::string name = "pose.00" + std::to_string(c);
            d[c] = double(a.channels.at(name)[q]) - double(b.channels.at(name)[q]);
          }
          const int id = r.views[v].instances(8 * i + 4, 8 * j + 4);
          if (id == 0) {
            EXPECT_LT(d.norm(), 1e-5) << "view " << v << " pixel " << i << "," << j;
            continue;
          }
          const auto [it, fresh] = out.emplace(std::make_pair(v, id), d);
          if (!fresh) {
            EXPECT_LT((it->second - d).norm(), 1e-5) << "view " << v << " person " << id;
          }
        }
    }
    return out;
  };
  const auto e = codes(exact), n = codes(noisy);
  ASSERT_GE(e.size(), 6u);
  int across_views = 0, across_people = 0, noisy_views = 0;
  for (const auto& [key, c] : e) {
    EXPECT_GT(c.norm(), 1e-3);
    for (const auto& [key2, c2] : e) {
      if (key2 <= key) continue;
      if (key2.second == key.second) {
        EXPECT_LT((c - c2).norm(), 1e-5) << "person " << key.second << ", views " << key.first << " and " << key2.first;
        ++across_views;
      } else {
        EXPECT_GT((c - c2).norm(), 1e-3) << "persons " << key.second << " and " << key2.second;
        ++across_people;
      }
    }
  }
  for (const auto& [key, c] : n)
    for (const auto& [key2, c2] : n)
      if (key2 > key && key2.second == key.second) {
        EXPECT_GT((c - c2).norm(), 1e-3) << "person " << key.second << ", views " << key.first << ", " << key2.first;
        ++noisy_views;
      }
  EXPECT_GT(across_views, 0);
  EXPECT_GT(across_people, 0);
  EXPECT_GT(noisy_views, 0);
}

// orient_maps: on each person pixel, orient.000..005 hold that person's root orientation in the view's (true)
// camera frame, R_v R_root, exactly with noise.pose_rad = 0 and about pose_rad · √3 off with it (per person and
// view, the same at every pixel); 0 off the persons; every other channel is what it is without them.
TEST(Synth, OrientMapsHoldTheRootOrientationInEachCameraFrame) {
  SynthOptions o = small_options();
  o.width = o.height = 128;
  o.min_persons = o.max_persons = 3;
  o.pose_channels = 5;
  o.pose_maps = "romp";
  const SceneBundle plain = generate_scene(o, body(), 3);
  o.orient_maps = true;
  const SceneBundle noisy = generate_scene(o, body(), 3);
  o.noise.pose_rad = 0;
  const SceneBundle exact = generate_scene(o, body(), 3);
  for (std::size_t v = 0; v < plain.views.size(); ++v) {
    const FloatImage& a = noisy.views[v].backbone;
    EXPECT_EQ(a.channels.size(), plain.views[v].backbone.channels.size() + 6);
    for (const auto& [name, values] : plain.views[v].backbone.channels) EXPECT_EQ(a.channels.at(name), values) << name;
  }
  std::vector<double> angles;
  int on_person = 0;
  for (const SceneBundle* r : {&exact, &noisy}) {
    std::map<std::pair<std::size_t, int>, Eigen::Matrix3d> seen;
    for (std::size_t v = 0; v < r->views.size(); ++v) {
      const FloatImage& a = r->views[v].backbone;
      for (int i = 0; i < a.height; ++i)
        for (int j = 0; j < a.width; ++j) {
          const std::size_t q = std::size_t(i * a.width + j);
          geom::Vector6d six;
          for (int c = 0; c < 6; ++c) six[c] = a.channels.at("orient.00" + std::to_string(c))[q];
          const int id = r->views[v].instances(8 * i + 4, 8 * j + 4);
          if (id == 0) {
            EXPECT_EQ(six.norm(), 0.0) << "view " << v << " pixel " << i << "," << j;
            continue;
          }
          const auto person =
              std::find_if(r->persons.begin(), r->persons.end(), [&](const scene::GtPerson& p) { return p.id == id; });
          ASSERT_NE(person, r->persons.end());
          const Eigen::Matrix3d root = geom::axis_angle_to_matrix(Eigen::Vector3d(
              person->smpl->global_orient[0], person->smpl->global_orient[1], person->smpl->global_orient[2]));
          const Eigen::Matrix3d want = r->gt_cameras[v].R * root, got = geom::rot6d_to_matrix(six);
          EXPECT_NEAR(six.head<3>().norm(), 1.0, 1e-5);
          const auto [it, fresh] = seen.emplace(std::make_pair(v, id), got);
          if (!fresh) {
            EXPECT_LT((it->second - got).norm(), 1e-5) << "view " << v << " person " << id;
          }
          if (r == &exact) {
            EXPECT_LT(geom::rotation_angle_between(want, got), 1e-5) << "view " << v << " person " << id;
            ++on_person;
          } else if (fresh) {
            angles.push_back(geom::rotation_angle_between(want, got));
          }
        }
    }
  }
  EXPECT_GT(on_person, 50);
  ASSERT_GE(angles.size(), 6u);
  double ms = 0;
  for (double x : angles) ms += x * x / double(angles.size());
  // The angle of exp(ε), ε ~ N(0, σ² I₃), has E θ² = 3σ²: within a factor 2 on a dozen draws.
  EXPECT_GT(std::sqrt(ms), 0.5 * std::sqrt(3.0) * 0.15);
  EXPECT_LT(std::sqrt(ms), 2.0 * std::sqrt(3.0) * 0.15);
}

// centre_maps: on each person pixel, centre.000..002 hold (u / W, v / H, 1) of that person's pelvis projected by the
// view's true camera, exactly with noise.centre_px = 0 and about centre_px off per axis with it (per person and view,
// the same at every pixel); 0 off the persons; every other channel is what it is without them.
TEST(Synth, CentreMapsHoldEachPersonsProjectedPelvis) {
  SynthOptions o = small_options();
  o.width = o.height = 128;
  o.min_persons = o.max_persons = 3;
  o.orient_maps = true;
  const SceneBundle plain = generate_scene(o, body(), 5);
  o.centre_maps = true;
  o.noise.centre_px = 4.0;
  const SceneBundle noisy = generate_scene(o, body(), 5);
  o.noise.centre_px = 0;
  const SceneBundle exact = generate_scene(o, body(), 5);
  for (std::size_t v = 0; v < plain.views.size(); ++v) {
    const FloatImage& a = noisy.views[v].backbone;
    EXPECT_EQ(a.channels.size(), plain.views[v].backbone.channels.size() + 3);
    for (const auto& [name, values] : plain.views[v].backbone.channels) EXPECT_EQ(a.channels.at(name), values) << name;
  }
  std::vector<double> err;  // per (person, view) and axis, pixels
  int on_person = 0;
  for (const SceneBundle* r : {&exact, &noisy}) {
    std::map<std::pair<std::size_t, int>, Eigen::Vector2d> seen;
    for (std::size_t v = 0; v < r->views.size(); ++v) {
      const FloatImage& a = r->views[v].backbone;
      const geom::Camera& cam = r->gt_cameras[v];
      for (int i = 0; i < a.height; ++i)
        for (int j = 0; j < a.width; ++j) {
          const std::size_t q = std::size_t(i * a.width + j);
          const Eigen::Vector3d c(a.channels.at("centre.000")[q], a.channels.at("centre.001")[q],
                                  a.channels.at("centre.002")[q]);
          const int id = r->views[v].instances(8 * i + 4, 8 * j + 4);
          if (id == 0) {
            EXPECT_EQ(c.norm(), 0.0) << "view " << v << " pixel " << i << "," << j;
            continue;
          }
          EXPECT_EQ(c.z(), 1.0f);
          const auto person =
              std::find_if(r->persons.begin(), r->persons.end(), [&](const scene::GtPerson& p) { return p.id == id; });
          ASSERT_NE(person, r->persons.end());
          const auto want = cam.project(person->joints3d.row(0).transpose());
          ASSERT_TRUE(want.has_value());
          const Eigen::Vector2d got(c.x() * cam.width, c.y() * cam.height);
          const auto [it, fresh] = seen.emplace(std::make_pair(v, id), got);
          if (!fresh) {
            EXPECT_LT((it->second - got).norm(), 1e-3) << "view " << v << " person " << id;
          }
          if (r == &exact) {
            EXPECT_LT((*want - got).norm(), 1e-3) << "view " << v << " person " << id;
            ++on_person;
          } else if (fresh) {
            err.push_back(got.x() - want->x());
            err.push_back(got.y() - want->y());
          }
        }
    }
  }
  EXPECT_GT(on_person, 50);
  ASSERT_GE(err.size(), 12u);
  double ms = 0;
  for (double x : err) ms += x * x / double(err.size());
  EXPECT_GT(std::sqrt(ms), 0.5 * 4.0);
  EXPECT_LT(std::sqrt(ms), 2.0 * 4.0);
}

// views/<v>/keypoints2d.json: the detector's joints are the ground-truth keypoints (exactly with keypoint_px 0,
// about keypoint_px off per axis with it), confidence 1 where visible and 0 where not, for the persons with a
// visible joint in the view; every other output is the same with or without them.
TEST(Synth, DetectionsAreTheKeypointsWithTheDetectorsError) {
  SynthOptions o = small_options();
  o.width = o.height = 128;
  o.min_persons = o.max_persons = 3;
  o.detections = false;
  const SceneBundle plain = generate_scene(o, body(), 4);
  o.detections = true;
  o.noise.keypoint_px = 0;
  const SceneBundle exact = generate_scene(o, body(), 4);
  o.noise.keypoint_px = 5.0;
  const SceneBundle noisy = generate_scene(o, body(), 4);
  std::vector<double> err;
  int detected = 0;
  for (std::size_t v = 0; v < plain.views.size(); ++v) {
    EXPECT_FALSE(plain.views[v].detections.has_value());
    EXPECT_EQ(noisy.views[v].backbone.channels, plain.views[v].backbone.channels);
    EXPECT_EQ(cv::norm(noisy.views[v].image, plain.views[v].image, cv::NORM_INF), 0);
    EXPECT_EQ(noisy.views[v].instances, plain.views[v].instances);
    EXPECT_EQ(noisy.cameras[v].t, plain.cameras[v].t);
    const std::string& name = plain.views[v].name;
    for (const SceneBundle* r : {&exact, &noisy}) {
      ASSERT_TRUE(r->views[v].detections.has_value());
      const ViewDetections& d = *r->views[v].detections;
      EXPECT_EQ(d.joint_set, "smpl24");
      for (const auto& [id, kps] : plain.keypoints2d.at(name)) {
        bool any = false;
        for (const Keypoint2d& k : kps) any = any || k.visible;
        ASSERT_EQ(d.persons.count(id), any ? 1u : 0u) << name << " person " << id;
        if (!any) continue;
        const std::vector<Detection2d>& det = d.persons.at(id);
        ASSERT_EQ(det.size(), kps.size());
        for (std::size_t j = 0; j < kps.size(); ++j) {
          EXPECT_EQ(det[j].confidence, double(kps[j].visible));
          if (r == &exact) {
            EXPECT_NEAR(det[j].u, kps[j].u, 1e-12);
            EXPECT_NEAR(det[j].v, kps[j].v, 1e-12);
            detected += kps[j].visible;
          } else if (kps[j].visible) {
            err.push_back(det[j].u - kps[j].u);
            err.push_back(det[j].v - kps[j].v);
          }
        }
      }
    }
  }
  EXPECT_GT(detected, 40);
  double ms = 0;
  for (double x : err) ms += x * x / double(err.size());
  EXPECT_GT(std::sqrt(ms), 0.8 * 5.0);
  EXPECT_LT(std::sqrt(ms), 1.2 * 5.0);
}

TEST(Synth, PosesWithinLimitsPeopleOnTheGroundAndApart) {
  SynthOptions o = small_options();
  o.min_persons = o.max_persons = 4;
  std::set<std::string> kinds;
  for (int k = 0; k < 8; ++k) {
    const SceneBundle b = generate_scene(o, body(), k);
    for (const auto& kind : b.extra.at("poses")) kinds.insert(kind.get<std::string>());
    std::vector<Eigen::MatrixX3d> verts;
    for (const GtPerson& p : b.persons) {
      ASSERT_TRUE(p.smpl.has_value());
      ASSERT_EQ(p.smpl->body_pose.size(), 69u);
      for (int j = 1; j < 24; ++j)
        for (int a = 0; a < 3; ++a) {
          const double x = p.smpl->body_pose[std::size_t(3 * (j - 1) + a)];
          EXPECT_GE(x, synth_joint_limit(j).lo[a]) << "joint " << j;
          EXPECT_LE(x, synth_joint_limit(j).hi[a]) << "joint " << j;
        }
      Eigen::MatrixX3d joints;
      verts.push_back(posed_vertices(p, &joints));
      EXPECT_NEAR(verts.back().col(1).minCoeff(), 0.0, 1e-9) << "the lowest point stands on the ground";
      EXPECT_LT((p.joints3d - joints).cwiseAbs().maxCoeff(), 1e-12) << "joints3d = the SMPL parameters posed";
    }
    for (std::size_t a = 0; a < verts.size(); ++a)
      for (std::size_t c = a + 1; c < verts.size(); ++c) {
        double dmin = 1e9;
        for (Eigen::Index i = 0; i < verts[a].rows(); i += 3)
          dmin = std::min(dmin, (verts[c].rowwise() - verts[a].row(i)).rowwise().norm().minCoeff());
        EXPECT_GT(dmin, 0.05) << "persons " << a << " and " << c << " touch";
      }
  }
  EXPECT_EQ(kinds.size(), 4u) << "standing, walking, reaching and crouching all appear";
}

TEST(Synth, OcclusionFileIsConsistent) {
  SynthOptions o = small_options();
  o.min_occluders = o.max_occluders = 4;
  for (int k = 0; k < 4; ++k) {
    const SceneBundle b = generate_scene(o, body(), k);
    ASSERT_TRUE(b.occlusion.has_value());
    const auto& views = b.occlusion->at("views");
    bool severe = false;
    for (const GtPerson& p : b.persons) {
      int occluded = 0;
      for (const BundleView& v : b.views) {
        const double h = views.at(v.name).at(std::to_string(p.id)).get<double>();
        EXPECT_GE(h, 0.0);
        EXPECT_LE(h, 1.0);
        occluded += h > 0.5;
        // Not entirely hidden: some of its mask is in the picture.
        if (h < 1.0) {
          EXPECT_GT((v.instances.array() == p.id).count(), 0);
        }
      }
      severe = severe || 2 * occluded > int(b.views.size());
    }
    EXPECT_EQ(b.occlusion->at("severe").get<bool>(), severe);
  }
}

TEST(Synth, SplitsResumeAndConfigMismatch) {
  SynthOptions o = small_options();
  o.scenes = 10;
  o.width = o.height = 32;
  const fs::path d = temp_dir("resume");
  const SynthReport first = generate_dataset(o, body(), d.string(), "cfg", "hash-a");
  EXPECT_EQ(first.generated, 10);
  const auto before = read_tree(d);
  std::ifstream in(d / "splits.json");
  const nlohmann::json splits = nlohmann::json::parse(in);
  std::set<std::string> all;
  for (const char* part : {"train", "val", "test"})
    for (const auto& s : splits.at(part)) EXPECT_TRUE(all.insert(s.get<std::string>()).second) << s;
  EXPECT_EQ(all.size(), 10u);
  EXPECT_EQ(splits.at("train").size(), 8u);
  EXPECT_EQ(splits.at("val").size(), 1u);
  // A killed run: one scene missing, a half-written one left behind.
  fs::remove_all(d / "scene_0004");
  fs::create_directories(d / ".partial-scene_0004" / "views");
  const SynthReport second = generate_dataset(o, body(), d.string(), "cfg", "hash-a");
  EXPECT_EQ(second.generated, 1);
  EXPECT_EQ(second.skipped, 9);
  EXPECT_FALSE(fs::exists(d / ".partial-scene_0004"));
  EXPECT_EQ(read_tree(d), before);
  // Another config into the same folder is refused.
  try {
    generate_dataset(o, body(), d.string(), "cfg", "hash-b");
    FAIL() << "no error for a config mismatch";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("synth.json"));
    EXPECT_THAT(e.what(), HasSubstr("different config"));
  }
}

TEST(Synth, OptionsValidation) {
  SynthOptions o = small_options();
  o.min_persons = 3;
  o.max_persons = 2;
  EXPECT_THAT(o.validate(), HasSubstr("min_persons <= max_persons"));
  o = small_options();
  o.width = 100;
  EXPECT_THAT(o.validate(), HasSubstr("divisible by stride"));
  o = small_options();
  o.split = {0.5, 0.2, 0.2};
  EXPECT_THAT(o.validate(), HasSubstr("split"));
  EXPECT_THROW(generate_scene(o, body(), 0), std::invalid_argument);
}

}  // namespace
}  // namespace mvhr::scene
