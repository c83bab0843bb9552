#include "smpl/test_body.h"

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "geom/kinematics.h"

namespace mvhr::smpl {

namespace {

using ad::Index;
using Eigen::Vector3d;

// T-pose joint locations (y up, x to the body's left, z forward), approximately where SMPL's neutral body has them.
constexpr double kJoints[kNumJoints][3] = {
    {0.000, -0.223, 0.028},   {0.070, -0.314, 0.024},  {-0.070, -0.314, 0.024}, {0.000, -0.114, 0.002},
    {0.104, -0.690, 0.017},   {-0.104, -0.690, 0.017}, {0.000, 0.021, 0.003},   {0.090, -1.087, -0.027},
    {-0.090, -1.087, -0.027}, {0.000, 0.074, 0.028},   {0.119, -1.143, 0.085},  {-0.119, -1.143, 0.085},
    {0.000, 0.288, -0.014},   {0.078, 0.197, -0.002},  {-0.078, 0.197, -0.002}, {0.000, 0.353, 0.037},
    {0.173, 0.230, -0.015},   {-0.173, 0.230, -0.015}, {0.431, 0.212, -0.042},  {-0.431, 0.212, -0.042},
    {0.682, 0.222, -0.044},   {-0.682, 0.222, -0.044}, {0.766, 0.214, -0.058},  {-0.766, 0.214, -0.058}};
// Capsule radius of the bone ending at joint j (j = 1..23).
constexpr double kBoneRadius[kNumJoints] = {0,     0.085, 0.085, 0.11,  0.065, 0.065, 0.12, 0.05,
                                            0.05,  0.05,  0.04,  0.04,  0.09,  0.06,  0.06, 0.05,
                                            0.055, 0.055, 0.045, 0.045, 0.035, 0.035, 0.03, 0.03};
constexpr int kRings = 10, kSegments = 12;

enum Group { kTorso, kLeg, kArm, kHead };

Group group_of_joint(int j) {
  switch (j) {
    case 1:
    case 2:
    case 4:
    case 5:
    case 7:
    case 8:
    case 10:
    case 11:
      return kLeg;
    case 13:
    case 14:
    case 16:
    case 17:
    case 18:
    case 19:
    case 20:
    case 21:
    case 22:
    case 23:
      return kArm;
    case 12:
    case 15:
      return kHead;
    default:
      return kTorso;
  }
}

struct Primitive {
  Vector3d a, b;  // axis from a to b
  double radius;
  int driver;     // the joint that moves it (for weights)
  int ring_at_b;  // joint whose J_regressor row averages the ring centred at b (−1: none)
  int ring_at_a;  // same for the ring centred at a
  Group group;
};

Vector3d joint(int j) { return {kJoints[j][0], kJoints[j][1], kJoints[j][2]}; }

double segment_distance(const Vector3d& p, const Vector3d& a, const Vector3d& b, Vector3d* closest = nullptr) {
  const Vector3d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-12), 0.0, 1.0);
  const Vector3d c = a + t * ab;
  if (closest) *closest = c;
  return (p - c).norm();
}

}  // namespace

SmplModelData make_test_body() {
  const auto& parents = geom::kSmplParents;
  std::vector<Primitive> prims;
  for (int j = 1; j < kNumJoints; ++j) {
    const int p = parents[j];
    prims.push_back({joint(p), joint(j), kBoneRadius[j], p, j, j == 3 ? 0 : -1, group_of_joint(j)});
  }
  // End blobs, moved by the leaf joint: head (up), hands (outward in x), feet (forward in z).
  const int head_prim = int(prims.size());
  prims.push_back({joint(15), joint(15) + Vector3d(0, 0.16, 0), 0.09, 15, -1, -1, kHead});
  prims.push_back({joint(22), joint(22) + Vector3d(0.1, 0, 0), 0.035, 22, -1, -1, kArm});
  prims.push_back({joint(23), joint(23) + Vector3d(-0.1, 0, 0), 0.035, 23, -1, -1, kArm});
  prims.push_back({joint(10), joint(10) + Vector3d(0, -0.02, 0.1), 0.04, 10, -1, -1, kLeg});
  prims.push_back({joint(11), joint(11) + Vector3d(0, -0.02, 0.1), 0.04, 11, -1, -1, kLeg});

  const int per_prim = kRings * kSegments + 2;
  const int V = int(prims.size()) * per_prim;
  std::vector<Vector3d> verts;
  std::vector<int> owner;            // primitive of each vertex
  std::vector<Vector3d> axis_point;  // closest point on the primitive's axis (for radial directions)
  std::vector<std::int32_t> faces;
  std::vector<std::vector<int>> joint_rings(kNumJoints);
  const double pi = 3.14159265358979323846;
  for (int pi_idx = 0; pi_idx < int(prims.size()); ++pi_idx) {
    const Primitive& pr = prims[std::size_t(pi_idx)];
    const Vector3d u = (pr.b - pr.a).normalized();
    const double L = (pr.b - pr.a).norm(), r = pr.radius;
    const Vector3d ref = std::abs(u.y()) < 0.9 ? Vector3d::UnitY() : Vector3d::UnitX();
    const Vector3d e1 = u.cross(ref).normalized(), e2 = u.cross(e1);  // (e1, e2, u) right-handed
    // Rings: a cap ring, the ring at a, 6 interior rings, the ring at b, a cap ring; then the two poles.
    double z[kRings], rad[kRings];
    z[0] = -0.6 * r, rad[0] = 0.8 * r;
    for (int i = 0; i <= 7; ++i) z[i + 1] = L * i / 7.0, rad[i + 1] = r;
    z[9] = L + 0.6 * r, rad[9] = 0.8 * r;
    const int base = int(verts.size());
    for (int i = 0; i < kRings; ++i)
      for (int k = 0; k < kSegments; ++k) {
        const double th = 2 * pi * k / kSegments;
        const Vector3d c = pr.a + z[i] * u;
        verts.push_back(c + rad[i] * (std::cos(th) * e1 + std::sin(th) * e2));
        owner.push_back(pi_idx);
        axis_point.push_back(c);
        if (i == 1 && pr.ring_at_a >= 0) joint_rings[std::size_t(pr.ring_at_a)].push_back(int(verts.size()) - 1);
        if (i == 8 && pr.ring_at_b >= 0) joint_rings[std::size_t(pr.ring_at_b)].push_back(int(verts.size()) - 1);
      }
    const int bottom = int(verts.size()), top = bottom + 1;
    verts.push_back(pr.a - r * u), owner.push_back(pi_idx), axis_point.push_back(pr.a - r * u);
    verts.push_back(pr.b + r * u), owner.push_back(pi_idx), axis_point.push_back(pr.b + r * u);
    auto id = [&](int i, int k) { return std::int32_t(base + i * kSegments + (k % kSegments)); };
    for (int i = 0; i + 1 < kRings; ++i)
      for (int k = 0; k < kSegments; ++k) {
        faces.insert(faces.end(), {id(i, k), id(i, k + 1), id(i + 1, k + 1)});
        faces.insert(faces.end(), {id(i, k), id(i + 1, k + 1), id(i + 1, k)});
      }
    for (int k = 0; k < kSegments; ++k) {
      faces.insert(faces.end(), {std::int32_t(bottom), id(0, k + 1), id(0, k)});
      faces.insert(faces.end(), {std::int32_t(top), id(kRings - 1, k), id(kRings - 1, k + 1)});
    }
  }
  MVHR_ASSERT(int(verts.size()) == V);

  SmplModelData m;
  for (int j = 0; j < kNumJoints; ++j) m.parents[std::size_t(j)] = parents[j];
  m.faces = std::move(faces);
  m.v_template = ad::Tensord(ad::Shape{V, 3});
  for (int v = 0; v < V; ++v)
    for (int k = 0; k < 3; ++k) m.v_template[v * 3 + k] = verts[std::size_t(v)][k];

  // J_regressor: the mean of the ring of vertices centred on each joint.
  m.j_regressor = ad::Tensord(ad::Shape{kNumJoints, V});
  for (int j = 0; j < kNumJoints; ++j) {
    const auto& ring = joint_rings[std::size_t(j)];
    MVHR_ASSERT(int(ring.size()) == kSegments);
    for (int v : ring) m.j_regressor[Index(j) * V + v] = 1.0 / double(ring.size());
  }

  // Weights: Gaussian falloff with the distance to every primitive's axis, credited to the primitive's driver;
  // entries below 1e-3 dropped, rows normalised to 1.
  m.weights = ad::Tensord(ad::Shape{V, kNumJoints});
  const double sigma = 0.04;
  for (int v = 0; v < V; ++v) {
    double w[kNumJoints] = {};
    const Primitive& own = prims[std::size_t(owner[std::size_t(v)])];
    for (const Primitive& pr : prims) {
      // Distance from the vertex's own axis point: weights follow the skeleton, not the surface radius.
      const double d = segment_distance(axis_point[std::size_t(v)], pr.a, pr.b);
      w[pr.driver] += std::exp(-(d * d) / (sigma * sigma));
    }
    w[own.driver] += 1e-3;  // never an empty row
    double s = 0;
    for (double& x : w) s += x;
    double s2 = 0;
    for (double& x : w) {
      x /= s;
      if (x < 1e-3) x = 0;
      s2 += x;
    }
    for (int j = 0; j < kNumJoints; ++j) m.weights[Index(v) * kNumJoints + j] = w[j] / s2;
  }

  // Shape directions [V, 3, 10].
  constexpr int B = 10;
  m.shapedirs = ad::Tensord(ad::Shape{V, 3, B});
  const Vector3d pelvis = joint(0);
  for (int v = 0; v < V; ++v) {
    const Primitive& pr = prims[std::size_t(owner[std::size_t(v)])];
    const Vector3d x = verts[std::size_t(v)], q = x - pelvis;
    Vector3d radial = x - axis_point[std::size_t(v)];
    radial = radial.norm() > 1e-9 ? Vector3d(radial.normalized()) : Vector3d((pr.b - pr.a).normalized());
    Vector3d d[B];
    for (auto& e : d) e.setZero();
    d[0] = 0.06 * q;        // height: uniform scale about the pelvis
    d[1] = 0.015 * radial;  // girth
    if (pr.group == kLeg && x.y() < -0.3) d[2] = Vector3d(0, 0.08 * (x.y() + 0.3), 0);  // leg length
    if (pr.group == kArm && std::abs(x.x()) > 0.17)
      d[3] = Vector3d(0.08 * (x.x() - std::copysign(0.17, x.x())), 0, 0);     // arm length
    if (pr.group == kArm) d[4] = Vector3d(std::copysign(0.02, x.x()), 0, 0);  // shoulder width
    if (x.y() > -0.11) d[5] = Vector3d(0, 0.03, 0);                           // torso length
    if (pr.group == kTorso && x.z() > 0 && x.y() > -0.25 && x.y() < 0.1) d[6] = Vector3d(0, 0, 0.25 * x.z());  // belly
    if (pr.group == kLeg || (pr.group == kTorso && x.y() < -0.2)) d[7] = Vector3d(0.1 * x.x(), 0, 0);          // hips
    if (owner[std::size_t(v)] == head_prim) d[8] = 0.1 * (x - joint(15));                                      // head
    if (pr.group == kArm || pr.group == kLeg) d[9] = 0.01 * radial;                                            // limbs
    for (int k = 0; k < 3; ++k)
      for (int b = 0; b < B; ++b) m.shapedirs[(Index(v) * 3 + k) * B + b] = d[b][k];
  }

  // Pose correctives [V, 3, 207]: bending joint j (tr(R_j) − 3 = 2(cos θ − 1) < 0) pushes the vertices it drives
  // outwards by 5 mm per radian² (small): coefficient −0.005·w_vj·radial on (R_j − I)'s diagonal entries.
  m.posedirs = ad::Tensord(ad::Shape{V, 3, kNumPoseBasis});
  for (int v = 0; v < V; ++v) {
    Vector3d radial = verts[std::size_t(v)] - axis_point[std::size_t(v)];
    if (radial.norm() < 1e-9) continue;
    radial.normalize();
    for (int j = 1; j < kNumJoints; ++j) {
      const double w = m.weights[Index(v) * kNumJoints + j];
      if (w == 0) continue;
      for (int k = 0; k < 3; ++k)
        for (int diag : {0, 4, 8})
          m.posedirs[(Index(v) * 3 + k) * kNumPoseBasis + (j - 1) * 9 + diag] = -0.005 * w * radial[k];
    }
  }
  m.validate();
  return m;
}

}  // namespace mvhr::smpl

namespace mvhr::smpl {

SmplModelData make_random_model(int num_vertices, int num_betas, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01(0, 1);
  std::uniform_real_distribution<double> u01(0, 1);
  const ad::Index V = num_vertices, B = num_betas;
  SmplModelData m;
  for (int j = 0; j < kNumJoints; ++j) m.parents[std::size_t(j)] = geom::kSmplParents[j];
  m.v_template = ad::Tensord(ad::Shape{V, 3});
  for (auto& x : m.v_template.span()) x = 0.3 * n01(rng);
  m.shapedirs = ad::Tensord(ad::Shape{V, 3, B});
  for (auto& x : m.shapedirs.span()) x = 0.03 * n01(rng);
  m.posedirs = ad::Tensord(ad::Shape{V, 3, kNumPoseBasis});
  for (auto& x : m.posedirs.span()) x = 0.01 * n01(rng);
  auto normalised_rows = [&](ad::Index rows, ad::Index cols, double sparsity) {
    ad::Tensord t(ad::Shape{rows, cols});
    for (ad::Index r = 0; r < rows; ++r) {
      double s = 0;
      for (ad::Index c = 0; c < cols; ++c) {
        const double x = u01(rng) < sparsity ? 0.0 : u01(rng);
        t[r * cols + c] = x;
        s += x;
      }
      if (s == 0) t[r * cols + r % cols] = s = 1;
      for (ad::Index c = 0; c < cols; ++c) t[r * cols + c] /= s;
    }
    return t;
  };
  m.j_regressor = normalised_rows(kNumJoints, V, 0.8);
  m.weights = normalised_rows(V, kNumJoints, 0.8);
  m.faces.resize(std::size_t(6 * V));
  for (auto& f : m.faces) f = std::int32_t(rng() % std::uint64_t(V));
  m.validate();
  return m;
}

}  // namespace mvhr::smpl
