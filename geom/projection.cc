#include "geom/projection.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "autodiff/op_helpers.h"
#include "autodiff/parallel.h"

namespace mvhr::geom {

using ad::Index;

namespace {

struct Acc6 {
  double v[6];
  Acc6() : v{0, 0, 0, 0, 0, 0} {}
  Acc6& operator+=(const Acc6& o) {
    for (int k = 0; k < 6; ++k) v[k] += o.v[k];
    return *this;
  }
};

template <class T>
class ProjectCtx final : public ad::BackwardCtx<T> {
 public:
  ProjectCtx(int points, int delta, const Camera& cam, const PerturbedExtrinsics& pose)
      : points_(points), delta_(delta), fx_(cam.fx), fy_(cam.fy), pose_(pose) {}

  void backward(ad::Tape<T>& tape, int out) override {
    ad::GradSlot<T> gp = tape.grad_slot(points_);
    const bool want_delta = delta_ >= 0 && tape.requires_grad(delta_);
    if (!gp && !want_delta) return;
    const T* x = tape.value(points_).data();
    const T* y = tape.value(out).data();
    const T* dy = tape.grad(out).data();
    const Index n = tape.value(points_).rows();
    const Eigen::Matrix<T, 3, 3> Rt = pose_.R().transpose().template cast<T>();
    const Eigen::Matrix<T, 3, 3> R = pose_.R().template cast<T>();
    const Eigen::Matrix<T, 3, 1> t = pose_.t().template cast<T>();
    const T fx = T(fx_), fy = T(fy_), near = T(kNearPlane);
    // One pass: point gradients (written per point) and, for δ, s1 = Σ g_y and s2 = Σ x_c × g_y. The sums use
    // fixed blocks added in order, so they are identical for any thread count (no OpenMP region when serial).
    auto partial = [&](Index s, Index e) {
      Acc6 acc;
      for (Index i = s; i < e; ++i) {
        const Eigen::Matrix<T, 3, 1> xw(x[3 * i], x[3 * i + 1], x[3 * i + 2]);
        const Eigen::Matrix<T, 3, 1> xc = R * xw + t;
        const T z = xc.z();
        const T gu = dy[3 * i], gv = dy[3 * i + 1], gz = dy[3 * i + 2];
        Eigen::Matrix<T, 3, 1> g(T(0), T(0), gz);
        if (y[3 * i + 2] > near) {
          const T iz = T(1) / z;
          g.x() = gu * fx * iz;
          g.y() = gv * fy * iz;
          g.z() = gz - (gu * fx * xc.x() + gv * fy * xc.y()) * iz * iz;
        }
        if (gp) {
          const Eigen::Matrix<T, 3, 1> gx = Rt * g;
          T* d = gp.ref.data() + 3 * i;
          if (gp.fresh) {
            d[0] = gx[0], d[1] = gx[1], d[2] = gx[2];
          } else {
            d[0] += gx[0], d[1] += gx[1], d[2] += gx[2];
          }
        }
        if (want_delta) {
          const Eigen::Vector3d gd = g.template cast<double>(), xd = xc.template cast<double>();
          const Eigen::Vector3d c = xd.cross(gd);
          for (int k = 0; k < 3; ++k) {
            acc.v[k] += gd[k];
            acc.v[3 + k] += c[k];
          }
        }
      }
      return acc;
    };
    const Index nb = ad::reduction_blocks(n), block = (n + nb - 1) / nb;
    Acc6 parts[64];
    ad::parallel_for(nb, block * 40, [&](Index b0, Index b1) {
      for (Index b = b0; b < b1; ++b) parts[b] = partial(b * block, std::min(n, (b + 1) * block));
    });
    Acc6 sums;
    for (Index b = 0; b < nb; ++b) sums += parts[b];
    if (!want_delta) return;
    const Vector6d dL_ddelta = pose_.vjp_from_points(Eigen::Vector3d(sums.v[0], sums.v[1], sums.v[2]),
                                                     Eigen::Vector3d(sums.v[3], sums.v[4], sums.v[5]));
    ad::GradSlot<T> gd = tape.grad_slot(delta_);
    for (int k = 0; k < 6; ++k) {
      const T v = T(dL_ddelta[k]);
      gd.ref[k] = gd.fresh ? v : gd.ref[k] + v;
    }
  }
  const char* name() const override { return "project_points"; }

 private:
  int points_, delta_;
  double fx_, fy_;
  PerturbedExtrinsics pose_;
};

template <class T>
ad::Var<T> project_impl(const ad::Var<T>& points, const Camera& cam, const ad::Var<T>& delta,
                        std::vector<std::uint8_t>* valid) {
  static constexpr const char* kOp = "project_points";
  ad::Tape<T>& tape = ad::one_tape(kOp, points);
  const ad::Shape& ps = points.shape();
  if (ps.rank() != 2 || ps[1] != 3) ad::shape_error(kOp, "points_world", "[N, 3]", ps);
  Vector6d dv;
  const bool has_delta = delta.valid();
  if (has_delta) {
    ad::same_tape(kOp, points, delta);
    const ad::Shape& ds = delta.shape();
    if (!(ds.rank() == 1 && ds[0] == 6) && !(ds.rank() == 2 && ds[0] == 1 && ds[1] == 6))
      ad::shape_error(kOp, "pose_delta", "[6] (or an empty Var)", ds);
    const T* d = delta.value().data();
    for (int k = 0; k < 6; ++k) dv[k] = double(d[k]);
    if (!dv.allFinite()) throw std::invalid_argument("project_points: pose_delta must be finite");
  }
  if (const std::string msg = cam.validate(); !msg.empty())
    throw std::invalid_argument("project_points: camera \"" + cam.name + "\": " + msg);
  const PerturbedExtrinsics pose(cam, has_delta ? &dv : nullptr);

  const Index n = ps[0];
  ad::TensorRef<T> out = tape.alloc(ad::Shape{n, 3});
  if (valid) valid->assign(std::size_t(n), 0);
  const Eigen::Matrix<T, 3, 3> R = pose.R().template cast<T>();
  const Eigen::Matrix<T, 3, 1> t = pose.t().template cast<T>();
  const T fx = T(cam.fx), fy = T(cam.fy), cx = T(cam.cx), cy = T(cam.cy), near = T(kNearPlane);
  const T* x = points.value().data();
  T* o = out.data();
  std::uint8_t* vm = valid ? valid->data() : nullptr;
  ad::parallel_for(n, 30, [&](Index s, Index e) {
    for (Index i = s; i < e; ++i) {
      const Eigen::Matrix<T, 3, 1> xc = R * Eigen::Matrix<T, 3, 1>(x[3 * i], x[3 * i + 1], x[3 * i + 2]) + t;
      const bool ok = xc.z() > near;
      o[3 * i] = ok ? fx * xc.x() / xc.z() + cx : T(0);
      o[3 * i + 1] = ok ? fy * xc.y() / xc.z() + cy : T(0);
      o[3 * i + 2] = xc.z();
      if (vm) vm[i] = ok ? 1 : 0;
    }
  });
  if (has_delta) return tape.template record<ProjectCtx<T>>(out, {&points, &delta}, points.id(), delta.id(), cam, pose);
  return tape.template record<ProjectCtx<T>>(out, {&points}, points.id(), -1, cam, pose);
}

}  // namespace

template <class T>
ad::Var<T> project_points(const ad::Var<T>& points_world, const Camera& camera, const ad::Var<T>& pose_delta) {
  return project_impl(points_world, camera, pose_delta, nullptr);
}

template <class T>
ad::Var<T> project_points(const ad::Var<T>& points_world, const Camera& camera, const ad::Var<T>& pose_delta,
                          std::vector<std::uint8_t>& valid) {
  return project_impl(points_world, camera, pose_delta, &valid);
}

#define MVHR_INSTANTIATE(T)                                                                \
  template ad::Var<T> project_points(const ad::Var<T>&, const Camera&, const ad::Var<T>&); \
  template ad::Var<T> project_points(const ad::Var<T>&, const Camera&, const ad::Var<T>&, std::vector<std::uint8_t>&);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::geom
