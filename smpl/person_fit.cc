#include "smpl/person_fit.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>
#include <string>

namespace mvhr::smpl {

namespace {

constexpr double kPi = 3.14159265358979323846;

// (projection of the camera-space point c − uv) · scale through the camera's intrinsics; false behind it.
template <class J>
bool project_camera_point(const geom::Camera& cam, const J* c, const Eigen::Vector2d& uv, double scale, J* r) {
  if (!(c[2] > J(geom::kNearPlane))) return false;  // behind the camera: not a valid step
  J a = c[0] / c[2], b = c[1] / c[2];
  if (cam.dist) {
    const std::array<double, 5>& d = *cam.dist;  // OpenCV k1, k2, p1, p2, k3
    const J r2 = a * a + b * b;
    const J radial = J(1) + J(d[0]) * r2 + J(d[1]) * r2 * r2 + J(d[4]) * r2 * r2 * r2;
    const J a2 = a * radial + J(2 * d[2]) * a * b + J(d[3]) * (r2 + J(2) * a * a);
    const J b2 = b * radial + J(d[2]) * (r2 + J(2) * b * b) + J(2 * d[3]) * a * b;
    a = a2, b = b2;
  }
  r[0] = (J(cam.fx) * a + J(cam.cx) - J(uv.x())) * J(scale);
  r[1] = (J(cam.fy) * b + J(cam.cy) - J(uv.y())) * J(scale);
  return true;
}

// (projection of the point x (estimated frame) − uv) · scale through the camera; false behind it.
template <class J>
bool project_residual(const geom::Camera& cam, const J* x, const Eigen::Vector2d& uv, double scale, J* r) {
  J c[3];
  for (int i = 0; i < 3; ++i) {
    c[i] = J(cam.t[i]);
    for (int k = 0; k < 3; ++k) c[i] += J(cam.R(i, k)) * x[k];
  }
  return project_camera_point(cam, c, uv, scale, r);
}

// centre + t + exp(log_s)·R(ω)·p for a point p relative to the centre.
template <class J>
void similarity(const J* w, const J* t, const J* log_s, const J* p, const Eigen::Vector3d& centre, J* x) {
  J q[3];
  ceres::AngleAxisRotatePoint(w, p, q);
  const J s = ceres::exp(log_s[0]);
  for (int k = 0; k < 3; ++k) x[k] = J(centre[k]) + t[k] + s * q[k];
}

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
    J x[3];
    similarity(w, t, log_s, p, centre, x);
    return project_residual(*cam, x, uv, scale, r);
  }
};

// The same through a corrected camera: x_c = exp(ω_v)·(R·x + t) + τ_v, the correction (ω_v, τ_v) as the first two
// parameter blocks (the view registration's convention, fusion/register.h).
struct CameraJointResidual {
  Eigen::Vector3d offset;
  Eigen::Vector3d centre;
  Eigen::Vector2d uv;
  const geom::Camera* cam;
  double scale;
  template <class J>
  bool operator()(const J* cw, const J* ct, const J* w, const J* t, const J* log_s, J* r) const {
    const J p[3] = {J(offset.x()), J(offset.y()), J(offset.z())};
    J x[3], c[3], c2[3];
    similarity(w, t, log_s, p, centre, x);
    for (int i = 0; i < 3; ++i) {
      c[i] = J(cam->t[i]);
      for (int k = 0; k < 3; ++k) c[i] += J(cam->R(i, k)) * x[k];
    }
    ceres::AngleAxisRotatePoint(cw, c, c2);
    for (int i = 0; i < 3; ++i) c2[i] += ct[i];
    return project_camera_point(*cam, c2, uv, scale, r);
  }
};

// The same for an articulated joint k: its position down the chain root = n_0, n_1, ..., n_m = k, the local
// corrections δ of n_1 .. n_{m−1} as parameter blocks 3 .. m+1 (after ω, t, log s):
// x' = x_0 + Σ_i G'_{n_i} b_i with G'_{n_0} = G_0, G'_{n_i} = G'_{n_{i−1}}·L_i·Exp(δ_{n_i}).
struct ChainResidual {
  Eigen::Vector3d root_offset;         // x_0 − centre
  Eigen::Matrix3d root;                // G_0
  std::vector<Eigen::Matrix3d> local;  // L_i = G_{n_{i−1}}ᵀ G_{n_i}, i = 1 .. m−1
  std::vector<Eigen::Vector3d> bones;  // b_i = G_{n_i}ᵀ (x_{n_{i+1}} − x_{n_i}), i = 0 .. m−1
  Eigen::Vector3d centre;
  Eigen::Vector2d uv;
  const geom::Camera* cam;
  double scale;
  template <class J>
  bool operator()(J const* const* params, J* r) const {
    using M3 = Eigen::Matrix<J, 3, 3>;
    using V3 = Eigen::Matrix<J, 3, 1>;
    M3 G = root.cast<J>();
    V3 p = root_offset.cast<J>();
    for (std::size_t i = 0; i < bones.size(); ++i) {
      if (i > 0) {
        M3 E;
        ceres::AngleAxisToRotationMatrix(params[2 + i], E.data());  // column-major, as Eigen's
        G = (G * local[i - 1].cast<J>() * E).eval();
      }
      p += G * bones[i].cast<J>();
    }
    J x[3];
    similarity(params[0], params[1], params[2], p.data(), centre, x);
    return project_residual(*cam, x, uv, scale, r);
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

void check_articulation(const Eigen::MatrixX3d& joints, const Articulation& a) {
  if (joints.rows() != kNumJoints)
    throw std::invalid_argument("person fit: an articulation needs " + std::to_string(kNumJoints) + " joints, got " +
                                std::to_string(joints.rows()));
  if (a.parents[0] != -1) throw std::invalid_argument("person fit: the articulation's root has a parent");
  for (int k = 1; k < kNumJoints; ++k)
    if (a.parents[std::size_t(k)] < 0 || a.parents[std::size_t(k)] >= k)
      throw std::invalid_argument("person fit: joint " + std::to_string(k) + "'s parent " +
                                  std::to_string(a.parents[std::size_t(k)]) + " does not precede it");
}

Eigen::Matrix3d exp_so3(const Eigen::Vector3d& w) {
  Eigen::Matrix3d E;
  ceres::AngleAxisToRotationMatrix(w.data(), E.data());
  return E;
}

// The observations a fit uses (confident, finite, in front of their camera at the start), and the number of views
// they come from; out-of-range ones are an error naming `who`.
std::vector<const JointObservation*> usable_observations(const char* who, const Eigen::MatrixX3d& joints,
                                                         std::span<const geom::Camera> cameras,
                                                         std::span<const JointObservation> observations,
                                                         const PersonFitOptions& o, int& num_views) {
  std::vector<const JointObservation*> used;
  std::set<int> views;
  for (const JointObservation& ob : observations) {
    if (ob.camera < 0 || std::size_t(ob.camera) >= cameras.size())
      throw std::out_of_range(std::string(who) + ": observation of camera " + std::to_string(ob.camera) + " of " +
                              std::to_string(cameras.size()));
    if (ob.joint < 0 || ob.joint >= joints.rows())
      throw std::out_of_range(std::string(who) + ": observation of joint " + std::to_string(ob.joint) + " of " +
                              std::to_string(joints.rows()));
    if (!(ob.weight >= o.min_confidence) || !(ob.weight > 0) || !ob.uv.allFinite()) continue;
    if (!(cameras[std::size_t(ob.camera)].to_camera(joints.row(ob.joint).transpose()).z() > geom::kNearPlane)) continue;
    used.push_back(&ob);
    views.insert(ob.camera);
  }
  num_views = int(views.size());
  return used;
}

// The RMS distance of the joints from their mean.
double joint_spread(const Eigen::MatrixX3d& joints) {
  const Eigen::RowVector3d mean = joints.colwise().mean();
  return std::sqrt((joints.rowwise() - mean).rowwise().squaredNorm().mean());
}

// The person fit's priors on a body's similarity (ω, t, log s); with scale_prior 0 the scale is held.
void add_similarity_priors(ceres::Problem& problem, const PersonFitOptions& o, double spread, double* w, double* t,
                           double* log_s) {
  problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PriorResidual<3>, 3, 3>(
                               new PriorResidual<3>{1.0 / (o.rotation_prior_deg * kPi / 180.0)}),
                           nullptr, w);
  problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PriorResidual<3>, 3, 3>(
                               new PriorResidual<3>{1.0 / (o.translation_prior * spread)}),
                           nullptr, t);
  if (o.scale_prior > 0)
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<PriorResidual<1>, 1, 1>(new PriorResidual<1>{1.0 / o.scale_prior}), nullptr,
        log_s);
  else
    problem.SetParameterBlockConstant(log_s);
}

// Levenberg–Marquardt, dense, one thread, silent, at most options.max_iterations.
ceres::Solver::Summary solve(ceres::Problem& problem, const PersonFitOptions& o) {
  ceres::Solver::Options opt;
  opt.linear_solver_type = ceres::DENSE_QR;
  opt.max_num_iterations = o.max_iterations;
  opt.num_threads = 1;
  opt.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(opt, &problem, &summary);
  return summary;
}

}  // namespace

Eigen::MatrixX3d articulate(const Eigen::MatrixX3d& joints, const Articulation& a,
                            std::span<const Eigen::Vector3d> pose) {
  if (pose.empty()) return joints;
  check_articulation(joints, a);
  if (pose.size() != std::size_t(kNumJoints))
    throw std::invalid_argument("articulate: " + std::to_string(pose.size()) + " joint corrections for " +
                                std::to_string(kNumJoints) + " joints");
  Eigen::MatrixX3d out(joints.rows(), 3);
  std::array<Eigen::Matrix3d, kNumJoints> G2;
  out.row(0) = joints.row(0);
  G2[0] = a.global[0];
  for (int k = 1; k < kNumJoints; ++k) {
    const std::size_t p = std::size_t(a.parents[std::size_t(k)]), kk = std::size_t(k);
    const Eigen::Matrix3d to_p = G2[p] * a.global[p].transpose();
    out.row(k) =
        out.row(Eigen::Index(p)) + (to_p * (joints.row(k) - joints.row(Eigen::Index(p))).transpose()).transpose();
    G2[kk] = to_p * a.global[kk] * exp_so3(pose[kk]);
  }
  return out;
}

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
                          const PersonFitOptions& o, const Articulation* articulation) {
  BodyCorrection res;
  res.centre = centre;
  const std::vector<const JointObservation*> used =
      usable_observations("fit_person", joints, cameras, observations, o, res.views);
  res.joints = int(used.size());
  if (!o.enabled || res.views < o.min_views || res.joints < o.min_joints || joints.rows() == 0) return res;
  const double spread = joint_spread(joints);
  if (!(spread > 0)) return res;

  double w[3] = {0, 0, 0}, t[3] = {0, 0, 0}, log_s = 0;
  const bool posed = articulation && o.pose_prior_deg > 0;
  if (posed) check_articulation(joints, *articulation);
  std::array<Eigen::Vector3d, kNumJoints> delta;
  delta.fill(Eigen::Vector3d::Zero());
  std::array<bool, kNumJoints> moved{};  // a correction some observation depends on
  ceres::Problem::Options po;
  po.loss_function_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  for (const JointObservation* ob : used) {
    const double scale = std::sqrt(ob->weight) / o.sigma_px;
    const geom::Camera* cam = &cameras[std::size_t(ob->camera)];
    if (!posed) {
      auto* f = new JointResidual{joints.row(ob->joint).transpose() - centre, centre, ob->uv, cam, scale};
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<JointResidual, 2, 3, 3, 1>(f),
                               new ceres::HuberLoss(o.huber), w, t, &log_s);
      continue;
    }
    const Articulation& a = *articulation;
    std::vector<int> chain{ob->joint};  // k, its parent, ..., the root; then reversed
    while (chain.back() != 0) chain.push_back(a.parents[std::size_t(chain.back())]);
    std::reverse(chain.begin(), chain.end());
    auto* f = new ChainResidual;
    f->root_offset = joints.row(0).transpose() - centre;
    f->root = a.global[0];
    f->centre = centre, f->uv = ob->uv, f->cam = cam, f->scale = scale;
    auto* cost = new ceres::DynamicAutoDiffCostFunction<ChainResidual, 4>(f);
    std::vector<double*> blocks{w, t, &log_s};
    cost->AddParameterBlock(3), cost->AddParameterBlock(3), cost->AddParameterBlock(1);
    for (std::size_t i = 0; i + 1 < chain.size(); ++i) {
      const std::size_t n = std::size_t(chain[i]), c = std::size_t(chain[i + 1]);
      f->bones.push_back(a.global[n].transpose() *
                         (joints.row(Eigen::Index(c)) - joints.row(Eigen::Index(n))).transpose());
      if (i > 0) {
        f->local.push_back(a.global[std::size_t(chain[i - 1])].transpose() * a.global[n]);
        cost->AddParameterBlock(3);
        blocks.push_back(delta[n].data());
        moved[n] = true;
      }
    }
    cost->SetNumResiduals(2);
    problem.AddResidualBlock(cost, new ceres::HuberLoss(o.huber), blocks);
  }
  if (posed) {
    const double inv = 1.0 / (o.pose_prior_deg * kPi / 180.0);
    for (int k = 1; k < kNumJoints; ++k)
      if (moved[std::size_t(k)])
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PriorResidual<3>, 3, 3>(new PriorResidual<3>{inv}),
                                 nullptr, delta[std::size_t(k)].data());
  }
  add_similarity_priors(problem, o, spread, w, t, &log_s);
  const ceres::Solver::Summary summary = solve(problem, o);
  if (!summary.IsSolutionUsable()) return res;
  double Rm[9];
  ceres::AngleAxisToRotationMatrix(w, ceres::RowMajorAdapter3x3(Rm));
  for (int i = 0; i < 9; ++i) res.R(i / 3, i % 3) = Rm[i];
  res.t = Eigen::Vector3d(t[0], t[1], t[2]);
  res.log_scale = log_s;
  if (posed) res.pose.assign(delta.begin(), delta.end());
  res.fitted = true;
  res.cost_before = summary.initial_cost;
  res.cost_after = summary.final_cost;
  return res;
}

CameraFit fit_cameras(std::span<const geom::Camera> cameras, std::span<const BodyObservations> bodies,
                      const PersonFitOptions& o) {
  CameraFit res;
  res.cameras.assign(cameras.begin(), cameras.end());
  res.bodies.resize(bodies.size());
  res.moved.assign(cameras.size(), false);
  const std::size_t V = cameras.size();
  // The bodies with enough evidence, their used observations, and each view's joints and their depths.
  std::vector<std::vector<const JointObservation*>> used(bodies.size());
  std::vector<int> per_view(V, 0);
  std::vector<double> depth(V, 0.0);
  for (std::size_t b = 0; b < bodies.size(); ++b) {
    const BodyObservations& body = bodies[b];
    res.bodies[b].centre = body.centre;
    used[b] = usable_observations("fit_cameras", body.joints, cameras, body.observations, o, res.bodies[b].views);
    res.bodies[b].joints = int(used[b].size());
    if (res.bodies[b].views < o.min_views || res.bodies[b].joints < o.min_joints) {
      used[b].clear();
      continue;
    }
    for (const JointObservation* ob : used[b]) {
      ++per_view[std::size_t(ob->camera)];
      depth[std::size_t(ob->camera)] +=
          cameras[std::size_t(ob->camera)].to_camera(body.joints.row(ob->joint).transpose()).z();
    }
  }
  if (!o.enabled || V < 2) return res;
  std::vector<std::array<double, 6>> delta(V);  // per view [ω, τ]
  for (auto& d : delta) d.fill(0.0);
  std::vector<bool> free(V, false);
  int free_views = 0;
  for (std::size_t v = 1; v < V; ++v)
    if (per_view[v] >= o.camera_min_joints) free[v] = true, ++free_views;
  if (free_views == 0) return res;
  struct Similarity {
    double w[3] = {0, 0, 0}, t[3] = {0, 0, 0}, log_s = 0;
  };
  std::vector<Similarity> sim(bodies.size());
  ceres::Problem::Options po;
  po.loss_function_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  for (std::size_t b = 0; b < bodies.size(); ++b) {
    if (used[b].empty()) continue;
    const BodyObservations& body = bodies[b];
    Similarity& q = sim[b];
    for (const JointObservation* ob : used[b]) {
      const std::size_t v = std::size_t(ob->camera);
      auto* f = new CameraJointResidual{body.joints.row(ob->joint).transpose() - body.centre, body.centre, ob->uv,
                                        &cameras[v], std::sqrt(ob->weight) / o.sigma_px};
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<CameraJointResidual, 2, 3, 3, 3, 3, 1>(f),
                               new ceres::HuberLoss(o.huber), delta[v].data(), delta[v].data() + 3, q.w, q.t, &q.log_s);
    }
    add_similarity_priors(problem, o, std::max(joint_spread(body.joints), 1e-9), q.w, q.t, &q.log_s);
  }
  for (std::size_t v = 0; v < V; ++v) {
    if (!problem.HasParameterBlock(delta[v].data())) continue;
    if (!free[v]) {
      problem.SetParameterBlockConstant(delta[v].data());
      problem.SetParameterBlockConstant(delta[v].data() + 3);
      continue;
    }
    const double mean_depth = depth[v] / per_view[v];
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PriorResidual<3>, 3, 3>(
                                 new PriorResidual<3>{1.0 / (o.camera_rotation_prior_deg * kPi / 180.0)}),
                             nullptr, delta[v].data());
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PriorResidual<3>, 3, 3>(
                                 new PriorResidual<3>{1.0 / (o.camera_translation_prior * mean_depth)}),
                             nullptr, delta[v].data() + 3);
  }
  const ceres::Solver::Summary summary = solve(problem, o);
  if (!summary.IsSolutionUsable() || !(summary.final_cost <= summary.initial_cost)) return res;
  res.fitted = true;
  res.cost_before = summary.initial_cost;
  res.cost_after = summary.final_cost;
  for (std::size_t v = 0; v < V; ++v) {
    if (!free[v]) continue;
    const Eigen::Matrix3d E = exp_so3(Eigen::Vector3d(delta[v][0], delta[v][1], delta[v][2]));
    const Eigen::Vector3d tau(delta[v][3], delta[v][4], delta[v][5]);
    geom::Camera& c = res.cameras[v];
    c.R = E * c.R;
    c.t = E * c.t + tau;
    res.moved[v] = true;
  }
  for (std::size_t b = 0; b < bodies.size(); ++b) {
    if (used[b].empty()) continue;
    BodyCorrection& c = res.bodies[b];
    c.R = exp_so3(Eigen::Vector3d(sim[b].w[0], sim[b].w[1], sim[b].w[2]));
    c.t = Eigen::Vector3d(sim[b].t[0], sim[b].t[1], sim[b].t[2]);
    c.log_scale = sim[b].log_s;
    c.fitted = true;
  }
  return res;
}

}  // namespace mvhr::smpl
