#include "geom/camera.h"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace mvhr::geom {

Eigen::Vector3d Camera::center() const { return -R.transpose() * t; }

Eigen::Matrix3d Camera::K() const {
  Eigen::Matrix3d k;
  k << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return k;
}

Eigen::Vector3d Camera::to_camera(const Eigen::Vector3d& x_world) const { return R * x_world + t; }

Eigen::Vector3d Camera::to_world(const Eigen::Vector3d& x_camera) const { return R.transpose() * (x_camera - t); }

std::optional<Eigen::Vector2d> Camera::project(const Eigen::Vector3d& x_world, double near) const {
  const Eigen::Vector3d x = to_camera(x_world);
  if (!(x.z() > near)) return std::nullopt;
  return Eigen::Vector2d(fx * x.x() / x.z() + cx, fy * x.y() / x.z() + cy);
}

Eigen::Vector2d distort_normalized(const Eigen::Vector2d& xy, const std::array<double, 5>& d) {
  const double x = xy.x(), y = xy.y();
  const double r2 = x * x + y * y;
  const double radial = 1 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]));
  const double xd = x * radial + 2 * d[2] * x * y + d[3] * (r2 + 2 * x * x);
  const double yd = y * radial + d[2] * (r2 + 2 * y * y) + 2 * d[3] * x * y;
  return {xd, yd};
}

std::optional<Eigen::Vector2d> Camera::project_distorted(const Eigen::Vector3d& x_world, double near) const {
  const Eigen::Vector3d x = to_camera(x_world);
  if (!(x.z() > near)) return std::nullopt;
  Eigen::Vector2d n(x.x() / x.z(), x.y() / x.z());
  if (dist) n = distort_normalized(n, *dist);
  return Eigen::Vector2d(fx * n.x() + cx, fy * n.y() + cy);
}

Eigen::Vector3d Camera::unproject(double u, double v, double z) const {
  const Eigen::Vector3d x_c((u - cx) / fx * z, (v - cy) / fy * z, z);
  return to_world(x_c);
}

Camera Camera::resized(int new_width, int new_height) const {
  Camera c = *this;
  const double sx = double(new_width) / width, sy = double(new_height) / height;
  c.width = new_width;
  c.height = new_height;
  c.fx *= sx;
  c.cx *= sx;
  c.fy *= sy;
  c.cy *= sy;
  return c;
}

Camera look_at(std::string name, int width, int height, double focal, const Eigen::Vector3d& eye,
               const Eigen::Vector3d& target, const Eigen::Vector3d& up) {
  const Eigen::Vector3d forward = target - eye;
  if (!(forward.norm() > 0)) throw std::invalid_argument("look_at: eye and target must differ");
  const Eigen::Vector3d z = forward.normalized();
  const Eigen::Vector3d right = z.cross(up);
  if (!(right.norm() > 1e-9 * up.norm()) || !(up.norm() > 0))
    throw std::invalid_argument("look_at: up must be non-zero and not parallel to the viewing direction");
  const Eigen::Vector3d x = right.normalized();
  const Eigen::Vector3d y = z.cross(x);  // image down
  Camera c;
  c.name = std::move(name);
  c.width = width;
  c.height = height;
  c.fx = c.fy = focal;
  c.cx = 0.5 * width;
  c.cy = 0.5 * height;
  c.R.row(0) = x.transpose();
  c.R.row(1) = y.transpose();
  c.R.row(2) = z.transpose();
  c.t = -(c.R * eye);
  if (const std::string msg = c.validate(); !msg.empty())
    throw std::invalid_argument("look_at: camera \"" + c.name + "\": " + msg);
  return c;
}

namespace {
std::string num(double v) {
  std::ostringstream ss;
  ss.precision(10);
  ss << v;
  return ss.str();
}
}  // namespace

std::string Camera::validate() const {
  if (width <= 0) return "width = " + std::to_string(width) + ": must be > 0";
  if (height <= 0) return "height = " + std::to_string(height) + ": must be > 0";
  const std::pair<const char*, double> positive[] = {{"fx", fx}, {"fy", fy}};
  for (const auto& [key, v] : positive)
    if (!(std::isfinite(v) && v > 0)) return std::string(key) + " = " + num(v) + ": must be finite and > 0";
  const std::pair<const char*, double> finite[] = {{"cx", cx}, {"cy", cy}};
  for (const auto& [key, v] : finite)
    if (!std::isfinite(v)) return std::string(key) + " = " + num(v) + ": must be finite";
  for (int i = 0; i < 9; ++i)
    if (!std::isfinite(R(i / 3, i % 3)))
      return "R[" + std::to_string(i) + "] = " + num(R(i / 3, i % 3)) + ": must be finite";
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(t[i])) return "t[" + std::to_string(i) + "] = " + num(t[i]) + ": must be finite";
  if (dist)
    for (int i = 0; i < 5; ++i)
      if (!std::isfinite((*dist)[i]))
        return "dist[" + std::to_string(i) + "] = " + num((*dist)[i]) + ": must be finite";
  const double ortho = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  const double det = R.determinant();
  if (!(ortho <= kRotationTolerance) || !(std::abs(det - 1) <= kRotationTolerance))
    return "R: must be a rotation (orthonormal with det +1, within " + num(kRotationTolerance) +
           "), got max |RᵀR − I| = " + num(ortho) + ", det = " + num(det);
  return {};
}

}  // namespace mvhr::geom
