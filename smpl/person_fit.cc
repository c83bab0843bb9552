#include "smpl/person_fit.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <cmath>
#include <set>
#include <stdexcept>
#include <string>

namespace mvhr::smpl {

namespace {

constexpr double kPi = 3.14159265358979323846;

// (projection of centre + t + exp(log_s)·R(ω)·(x − centre) − uv) · √weight / σ.
struct JointResidual {
  Eigen::Vector3d offset;  // x − centre
  Eigen::Vector3d centre;
  Eigen::Vector2d uv;
  const geom::Camera* cam;
  double scale;  // √weight / σ
  template <class J>
  bool operator()(const J* w, const J* t, const J* log_s, J* r) const {
    const J p[3] = {J(offset.x()), J(offset.y()), J(offset.z())};
    J q[3];
    ceres::AngleAxisRotatePoint(w, p, q);
    const J s = ceres::exp(log_s[0]);
    J x[3];
    for (int k = 0; k < 3; ++k) x[k] = J(centre[k]) + t[k] + s * q[k];
    J c[3];
    for (int i = 0; i < 3; ++i) {
      c[i] = J(cam->t[i]);
      for (int k = 0; k < 3; ++k) c[i] += J(cam->R(i, k)) * x[k];
    }
    if (!(c[2] > J(geom::kNearPlane))) return false;  // behind the camera: not a valid step
    J a = c[0] / c[2], b = c[1] / c[2];
    if (cam->dist) {
      const std::array<double, 5>& d = *cam->dist;  // OpenCV k1, k2, p1, p2, k3
      const J r2 = a * a + b * b;
      const J radial = J(1) + J(d[0]) * r2 + J(d[1]) * r2 * r2 + J(d[4]) * r2 * r2 * r2;
      const J a2 = a * radial + J(2 * d[2]) * a * b + J(d[3]) * (r2 + J(2) * a * a);
      const J b2 = b * radial + J(d[2]) * (r2 + J(2) * b * b) + J(2 * d[3]) * a * b;
      a = a2, b = b2;
    }
    r[0] = (J(cam->fx) * a + J(cam->cx) - J(uv.x())) * J(scale);
    r[1] = (J(cam->fy) * b + J(cam->cy) - J(uv.y())) * J(scale);
    return true;
  }
};

template <int N>
struct PriorResidual {  // x / σ
  double inv_sigma;
  template <class J>
  bool operator()(const J* x, J* r) const {
    for (int k = 0; k < N; ++k) r[k] = x[k] * J(inv_sigma);
    return true;
  }
};

}  // namespace

Eigen::Vector3d BodyCorrection::apply(const Eigen::Vector3d& x) const {
  return centre + t + std::exp(log_scale) * (R * (x - centre));
}

Eigen::MatrixX3d BodyCorrection::apply(const Eigen::MatrixX3d& points) const {
  Eigen::MatrixX3d out(points.rows(), 3);
  for (Eigen::Index r = 0; r < points.rows(); ++r) out.row(r) = apply(Eigen::Vector3d(points.row(r))).transpose();
  return out;
}

BodyCorrection fit_person(const Eigen::MatrixX3d& joints, const Eigen::Vector3d& centre,
                          std::span<const geom::Camera> cameras, std::span<const JointObservation> observations,
                          const PersonFitOptions& o) {
  BodyCorrection res;
  res.centre = centre;
  std::vector<const JointObservation*> used;
  std::set<int> views;
  for (const JointObservation& ob : observations) {
    if (ob.camera < 0 || std::size_t(ob.camera) >= cameras.size())
      throw std::out_of_range("fit_person: observation of camera " + std::to_string(ob.camera) + " of " +
                              std::to_string(cameras.size()));
    if (ob.joint < 0 || ob.joint >= joints.rows())
      throw std::out_of_range("fit_person: observation of joint " + std::to_string(ob.joint) + " of " +
                              std::to_string(joints.rows()));
    if (!(ob.weight >= o.min_confidence) || !(ob.weight > 0) || !ob.uv.allFinite()) continue;
    if (!(cameras[std::size_t(ob.camera)].to_camera(joints.row(ob.joint).transpose()).z() > geom::kNearPlane)) continue;
    used.push_back(&ob);
    views.insert(ob.camera);
  }
  res.views = int(views.size());
  res.joints = int(used.size());
  if (!o.enabled || res.views < o.min_views || res.joints < o.min_joints || joints.rows() == 0) return res;
  const Eigen::RowVector3d mean = joints.colwise().mean();
  const double spread = std::sqrt((joints.rowwise() - mean).rowwise().squaredNorm().mean());
  if (!(spread > 0)) return res;

  double w[3] = {0, 0, 0}, t[3] = {0, 0, 0}, log_s = 0;
  ceres::Problem::Options po;
  po.loss_function_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  for (const JointObservation* ob : used) {
    auto* f = new JointResidual{joints.row(ob->joint).transpose() - centre, centre, ob->uv,
                                &cameras[std::size_t(ob->camera)], std::sqrt(ob->weight) / o.sigma_px};
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<JointResidual, 2, 3, 3, 1>(f),
                             new ceres::HuberLoss(o.huber), w, t, &log_s);
  }
  problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PriorResidual<3>, 3, 3>(
                               new PriorResidual<3>{1.0 / (o.rotation_prior_deg * kPi / 180.0)}),
                           nullptr, w);
  problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PriorResidual<3>, 3, 3>(
                               new PriorResidual<3>{1.0 / (o.translation_prior * spread)}),
                           nullptr, t);
  if (o.scale_prior > 0)
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<PriorResidual<1>, 1, 1>(new PriorResidual<1>{1.0 / o.scale_prior}), nullptr,
        &log_s);
  else
    problem.SetParameterBlockConstant(&log_s);
  ceres::Solver::Options opt;
  opt.linear_solver_type = ceres::DENSE_QR;
  opt.max_num_iterations = o.max_iterations;
  opt.num_threads = 1;
  opt.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(opt, &problem, &summary);
  if (!summary.IsSolutionUsable()) return res;
  double Rm[9];
  ceres::AngleAxisToRotationMatrix(w, ceres::RowMajorAdapter3x3(Rm));
  for (int i = 0; i < 9; ++i) res.R(i / 3, i % 3) = Rm[i];
  res.t = Eigen::Vector3d(t[0], t[1], t[2]);
  res.log_scale = log_s;
  res.fitted = true;
  res.cost_before = summary.initial_cost;
  res.cost_after = summary.final_cost;
  return res;
}

}  // namespace mvhr::smpl
