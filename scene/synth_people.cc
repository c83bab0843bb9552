#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

#include "scene/masks.h"
#include "scene/synth.h"
#include "scene/synth_internal.h"
#include "smpl/lbs.h"

namespace mvhr::scene::synth_internal {

namespace {

// Clothing region per joint: 0 shirt, 1 trousers, 2 shoes, 3 skin.
constexpr int kRegionOfJoint[smpl::kNumJoints] = {1, 1, 1, 0, 1, 1, 0, 2, 2, 0, 2, 2,
                                                  3, 0, 0, 3, 0, 0, 0, 0, 3, 3, 3, 3};

// ---- poses ----------------------------------------------------------------------------------------------------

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

}  // namespace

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

std::vector<Person> place_people(const SynthOptions& o, const smpl::BodyModel<double>& model, const BodyInfo& info,
                                 Rng& rng) {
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
  return persons;
}

std::vector<Box> place_occluders(const SynthOptions& o, const std::vector<Person>& persons, Rng& rng) {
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
  return boxes;
}

}  // namespace mvhr::scene::synth_internal

namespace mvhr::scene {

const JointLimit& synth_joint_limit(int joint) {
  if (joint < 0 || joint >= smpl::kNumJoints) throw std::out_of_range("synth_joint_limit: joint out of range");
  return synth_internal::kLimits[joint];
}

}  // namespace mvhr::scene
