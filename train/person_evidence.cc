#include "train/person_evidence.h"

#include <omp.h>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <memory>
#include <random>
#include <set>
#include <sstream>

#include <yaml-cpp/yaml.h>
#include <opencv2/imgproc.hpp>
#include <optional>
#include "autodiff/checkpoint.h"
#include "autodiff/ops.h"
#include "autodiff/optim.h"
#include "eval/alignment.h"
#include "eval/evaluate.h"
#include "geom/camera_io.h"
#include "geom/plane.h"
#include "geom/projection.h"
#include "geom/rotation.h"
#include "geom/triangulate.h"
#include "scene/exr.h"
#include "smpl/mesh_io.h"
#include "smpl/model_io.h"
#include "splat/ply.h"
#include "splat/rasterize.h"
#include "train/config.h"
#include "train/run_dir.h"
#include "train/stage2_model.h"
#include "train/trainer.h"
#include "util/atomic_file.h"
#include "util/log.h"
#include "util/memory.h"
#include "util/text.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

// smpl_head.root maps_upright: the scene's up direction in the estimated frame, the unit normal of the ground plane
// fitted to the tokens with h < 1/2 (RANSAC over fixed-seed triples, inliers within 0.01 frame units ≈ 5 cm at the
// default viewing distances, then least squares on the inliers), turned towards the cameras' centres. nullopt when
// fewer than 20 tokens qualify or the best plane holds fewer than a fifth of them.
std::optional<Eigen::Vector3d> ground_up(const Stage3Scene& s) {
  geom::PlaneFitOptions po;
  po.tolerance = 0.01;
  po.min_points = 20;
  po.min_inlier_fraction = 0.2;
  po.iterations = 300;
  po.seed = 0x5eed;
  std::vector<Eigen::Vector3d> x;
  for (Index t = 0; t < s.h.numel(); ++t)
    if (s.h[t] < 0.5f) x.emplace_back(double(s.p[t * 3]), double(s.p[t * 3 + 1]), double(s.p[t * 3 + 2]));
  const std::optional<geom::Plane> g = geom::fit_plane_ransac(x, po);
  if (!g) return std::nullopt;
  double side = 0;
  for (const ViewData& v : s.views) side += g->normal.dot(v.camera.center() - g->centroid);
  return side < 0 ? Eigen::Vector3d(-g->normal) : g->normal;
}

// The smallest rotation taking R's column 1 (the body's up) to `up` (unit), applied on the left.
Eigen::Matrix3d upright(const Eigen::Matrix3d& R, const Eigen::Vector3d& up) {
  return Eigen::Quaterniond::FromTwoVectors(R.col(1), up).toRotationMatrix() * R;
}

// smpl_head.root maps: each listed person's measured orientation, the chordal mean of its tokens' orientations
// weighted as the pooling weights them (w = h^γ), [rows, 9] row-major; the identity for a person none of whose
// tokens has a measurement.
Tensorf measured_roots(const Stage3Scene& s, const std::vector<std::int32_t>& labels,
                       const std::vector<std::int32_t>& rows, double gamma, bool stand_upright) {
  if (s.orient.shape() != ad::Shape{Index(labels.size()), 9})
    throw std::logic_error("measured_roots: " + s.name + " has no token orientations for its " +
                           std::to_string(labels.size()) + " tokens");
  std::map<std::int32_t, Eigen::Matrix3d> sum;
  for (std::size_t t = 0; t < labels.size(); ++t) {
    if (labels[t] <= 0) continue;
    const double w = std::pow(double(s.h[Index(t)]), gamma);
    Eigen::Matrix3d& M = sum.try_emplace(labels[t], Eigen::Matrix3d::Zero()).first->second;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) M(a, b) += w * double(s.orient[Index(t) * 9 + 3 * a + b]);
  }
  const std::optional<Eigen::Vector3d> up = stand_upright ? s.up : std::nullopt;
  Tensorf out(ad::Shape{Index(rows.size()), 9});
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const auto it = sum.find(rows[k] + 1);
    Eigen::Matrix3d R = geom::nearest_rotation(it == sum.end() ? Eigen::Matrix3d::Zero() : it->second);
    if (up && it != sum.end()) R = upright(R, *up);
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) out[Index(k) * 9 + 3 * a + b] = float(R(a, b));
  }
  return out;
}

// smpl_head.pelvis maps: persons 1..P's body centres, rows p − 1 of [P, 3], triangulated (DLT over the estimated
// cameras) from one 2D centre per view: the h^γ-weighted median, per image axis, of the centres read at the
// person's tokens' samples in that view (tokens at a person's edge may read a neighbour's value; the median keeps
// the majority). has[p − 1] = 0 (the row 0) for a person with a centre in fewer than two views or whose DLT fails.
Tensorf measured_centres(const Stage3Scene& s, const std::vector<std::int32_t>& labels, int P, double gamma,
                         std::vector<std::uint8_t>& has) {
  const std::size_t V = s.views.size();
  // per (person, view): (value, weight) lists for u and v
  std::vector<std::vector<std::vector<std::pair<double, double>>>> us(
      static_cast<std::size_t>(P), std::vector<std::vector<std::pair<double, double>>>(V)),
      vs = us;
  for (const fusion::CentreSample& c : s.centres) {
    if (c.token < 0 || std::size_t(c.token) >= labels.size() || std::size_t(c.view) >= V)
      throw std::logic_error("measured_centres: " + s.name + ": a centre sample outside the tokens or views");
    const std::int32_t l = labels[std::size_t(c.token)];
    if (l <= 0 || l > P) continue;
    const double w = std::pow(double(s.h[Index(c.token)]), gamma);
    if (!(w > 0)) continue;
    us[std::size_t(l - 1)][std::size_t(c.view)].push_back({c.pixel.x(), w});
    vs[std::size_t(l - 1)][std::size_t(c.view)].push_back({c.pixel.y(), w});
  }
  auto weighted_median = [](std::vector<std::pair<double, double>>& xs) {
    std::sort(xs.begin(), xs.end());
    double total = 0, acc = 0;
    for (const auto& x : xs) total += x.second;
    for (const auto& x : xs)
      if ((acc += x.second) >= 0.5 * total) return x.first;
    return xs.back().first;
  };
  std::vector<geom::Camera> cams;
  for (const ViewData& v : s.views) cams.push_back(v.camera);
  Tensorf out(ad::Shape{Index(P), 3});
  has.assign(std::size_t(P), 0);
  for (int p = 0; p < P; ++p) {
    std::vector<Eigen::Vector2d> px(V, Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN()));
    for (std::size_t v = 0; v < V; ++v)
      if (!us[std::size_t(p)][v].empty())
        px[v] = {weighted_median(us[std::size_t(p)][v]), weighted_median(vs[std::size_t(p)][v])};
    const std::optional<geom::TriangulatedPoint> X = geom::triangulate_point(cams, px);
    if (!X) continue;
    has[std::size_t(p)] = 1;
    for (int a = 0; a < 3; ++a) out[Index(p) * 3 + a] = float(X->point[a]);
  }
  return out;
}

}  // namespace mvhr::train
