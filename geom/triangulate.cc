#include "geom/triangulate.h"

#include <Eigen/SVD>
#include <cmath>
#include <stdexcept>
#include <string>

namespace mvhr::geom {

namespace {

using Matrix34d = Eigen::Matrix<double, 3, 4>;

// One used observation in the normalised frames.
struct View {
  Matrix34d P;         // [s R | R m + t]: normalised world point (homogeneous) → camera coordinates (metres)
  Eigen::Vector2d xy;  // K⁻¹ (u, v, 1): normalised image coordinates
  double fx, fy, w;    // focal lengths (for the pixel reweighting) and the observation weight
};

std::string camera_label(std::size_t v, const Camera& c) {
  return "camera " + std::to_string(v) + (c.name.empty() ? "" : " (\"" + c.name + "\")");
}

}  // namespace

std::optional<TriangulatedPoint> triangulate_point(std::span<const Camera> cameras,
                                                   std::span<const Eigen::Vector2d> pixels,
                                                   std::span<const double> weights, const TriangulationOptions& o) {
  if (pixels.size() != cameras.size())
    throw std::invalid_argument("triangulate_point: " + std::to_string(pixels.size()) + " pixels for " +
                                std::to_string(cameras.size()) + " cameras");
  if (!weights.empty() && weights.size() != cameras.size())
    throw std::invalid_argument("triangulate_point: " + std::to_string(weights.size()) + " weights for " +
                                std::to_string(cameras.size()) + " cameras");
  std::vector<std::size_t> used;
  for (std::size_t v = 0; v < cameras.size(); ++v) {
    const double w = weights.empty() ? 1.0 : weights[v];
    if (!std::isfinite(w) || w < 0)
      throw std::invalid_argument("triangulate_point: weights[" + std::to_string(v) + "] = " + std::to_string(w) +
                                  ": must be finite and >= 0");
    if (w > 0 && pixels[v].allFinite()) used.push_back(v);
  }
  for (std::size_t v : used)
    if (const std::string msg = cameras[v].validate(); !msg.empty())
      throw std::invalid_argument("triangulate_point: " + camera_label(v, cameras[v]) + ": " + msg);
  if (used.size() < 2) return std::nullopt;

  // World normalisation: x = m + s·x̃ with m the mean camera centre and s the RMS distance of the centres to it.
  Eigen::Vector3d m = Eigen::Vector3d::Zero();
  for (std::size_t v : used) m += cameras[v].center();
  m /= double(used.size());
  double s2 = 0;
  for (std::size_t v : used) s2 += (cameras[v].center() - m).squaredNorm();
  const double s = std::sqrt(s2 / double(used.size()));
  if (!(s > 1e-12 * std::max(1.0, m.norm()))) return std::nullopt;  // one centre: the rays cannot meet in a point

  std::vector<View> views;
  for (std::size_t v : used) {
    const Camera& c = cameras[v];
    View view;
    view.P.leftCols<3>() = s * c.R;
    view.P.col(3) = c.R * m + c.t;
    view.xy = Eigen::Vector2d((pixels[v].x() - c.cx) / c.fx, (pixels[v].y() - c.cy) / c.fy);
    view.fx = c.fx;
    view.fy = c.fy;
    view.w = weights.empty() ? 1.0 : weights[v];
    views.push_back(view);
  }

  const int n = int(views.size());
  std::vector<double> sx(static_cast<std::size_t>(n), 1.0), sy = sx;  // row scales
  for (int k = 0; k < n; ++k) sx[std::size_t(k)] = sy[std::size_t(k)] = views[std::size_t(k)].w;
  Eigen::Vector4d X;
  Eigen::MatrixXd A(2 * n, 4);
  for (int it = 0; it <= o.reweight_iterations; ++it) {
    for (int k = 0; k < n; ++k) {
      const View& view = views[std::size_t(k)];
      A.row(2 * k) = sx[std::size_t(k)] * (view.xy.x() * view.P.row(2) - view.P.row(0));
      A.row(2 * k + 1) = sy[std::size_t(k)] * (view.xy.y() * view.P.row(2) - view.P.row(1));
    }
    const Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
    const Eigen::VectorXd& sigma = svd.singularValues();           // 4 values (2n ≥ 4), descending
    if (!(sigma[2] > o.rank_tol * sigma[0])) return std::nullopt;  // a null space of ≥ 2 dimensions
    X = svd.matrixV().col(3);
    if (!(std::abs(X[3]) > 1e-12 * X.norm())) return std::nullopt;  // at infinity: parallel rays
    if (it == o.reweight_iterations) break;
    // Reweight: the algebraic residual of row x is z·(x̂ − x_c/z); ·fx/z makes it the pixel error.
    for (int k = 0; k < n; ++k) {
      const View& view = views[std::size_t(k)];
      const double z = view.P.row(2).dot(X) / X[3];
      if (!(z > o.near)) return std::nullopt;  // behind this camera already: reweighting cannot fix it
      sx[std::size_t(k)] = view.w * view.fx / z;
      sy[std::size_t(k)] = view.w * view.fy / z;
    }
  }

  TriangulatedPoint r;
  r.point = m + s * X.head<3>() / X[3];
  r.views = n;
  double err2 = 0;
  for (std::size_t v : used) {
    const std::optional<Eigen::Vector2d> uv = cameras[v].project(r.point, o.near);
    if (!uv) return std::nullopt;  // behind (or at the near plane of) a used camera
    err2 += (*uv - pixels[v]).squaredNorm();
  }
  r.rms_px = std::sqrt(err2 / double(n));
  return r;
}

int TriangulatedJoints::num_ok() const {
  int k = 0;
  for (std::uint8_t f : ok) k += f ? 1 : 0;
  return k;
}

TriangulatedJoints triangulate_joints(std::span<const Camera> cameras, std::span<const Eigen::MatrixX2d> keypoints,
                                      std::span<const Eigen::VectorXd> visibility, const TriangulationOptions& o) {
  const std::size_t V = cameras.size();
  if (keypoints.size() != V)
    throw std::invalid_argument("triangulate_joints: " + std::to_string(keypoints.size()) + " keypoint sets for " +
                                std::to_string(V) + " cameras");
  if (!visibility.empty() && visibility.size() != V)
    throw std::invalid_argument("triangulate_joints: " + std::to_string(visibility.size()) +
                                " visibility vectors for " + std::to_string(V) + " cameras");
  const Eigen::Index J = V == 0 ? 0 : keypoints[0].rows();
  for (std::size_t v = 0; v < V; ++v) {
    if (keypoints[v].rows() != J)
      throw std::invalid_argument("triangulate_joints: keypoints of view " + std::to_string(v) + " must be [" +
                                  std::to_string(J) + ", 2], got [" + std::to_string(keypoints[v].rows()) + ", 2]");
    if (!visibility.empty() && visibility[v].size() != J)
      throw std::invalid_argument("triangulate_joints: visibility of view " + std::to_string(v) + " must be [" +
                                  std::to_string(J) + "], got [" + std::to_string(visibility[v].size()) + "]");
  }
  TriangulatedJoints out;
  out.points = Eigen::MatrixX3d::Zero(J, 3);
  out.ok.assign(std::size_t(J), 0);
  out.views.assign(std::size_t(J), 0);
  out.rms_px = Eigen::VectorXd::Zero(J);
  std::vector<Eigen::Vector2d> px(V);
  std::vector<double> w(V);
  for (Eigen::Index j = 0; j < J; ++j) {
    for (std::size_t v = 0; v < V; ++v) {
      px[v] = keypoints[v].row(j).transpose();
      w[v] = visibility.empty() ? 1.0 : visibility[v][j];
    }
    const std::optional<TriangulatedPoint> r = triangulate_point(cameras, px, w, o);
    if (!r) {
      int used = 0;
      for (std::size_t v = 0; v < V; ++v) used += w[v] > 0 && px[v].allFinite() ? 1 : 0;
      out.views[std::size_t(j)] = used;
      continue;
    }
    out.views[std::size_t(j)] = r->views;
    if (!(r->rms_px <= o.max_reprojection_px)) continue;
    out.points.row(j) = r->point.transpose();
    out.rms_px[j] = r->rms_px;
    out.ok[std::size_t(j)] = 1;
  }
  return out;
}

}  // namespace mvhr::geom
