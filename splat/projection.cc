#include "splat/projection.h"

#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>

#include "autodiff/parallel.h"
#include "splat/sh.h"

namespace mvhr::splat::detail {

namespace {

template <class T>
M3<T> quat_to_rotmat(T w, T x, T y, T z) {
  M3<T> R;
  R << T(1) - T(2) * (y * y + z * z), T(2) * (x * y - w * z), T(2) * (x * z + w * y),  //
      T(2) * (x * y + w * z), T(1) - T(2) * (x * x + z * z), T(2) * (y * z - w * x),   //
      T(2) * (x * z - w * y), T(2) * (y * z + w * x), T(1) - T(2) * (x * x + y * y);
  return R;
}

// Everything the forward pass computes for one Gaussian, kept for its VJP.
template <class T>
struct ProjWork {
  bool visible = false;
  V3<T> m, p, qh, s, dir, vdir;
  T qnorm, z, ux, uy, sig, comp, A, B, C, A0, C0, det, det0;
  bool clamp_x, clamp_y;
  M3<T> Rq, M, Sig, Sc;
  Eigen::Matrix<T, 2, 3> J;
  T rgb_raw[3];
  T basis[16];
};

// Projects Gaussian i (forward). Writes proj, its colour and depth (rgbz [4]) and the intermediates into w.
template <class T>
void project_one(const Inputs<T>& in, const CamParams& cam, const M3<T>& Rc, const V3<T>& tc, const V3<T>& center,
                 bool antialiased, Index i, Proj<T>& out, T* rgbz, ProjWork<T>& w) {
  out.x0 = 1;
  out.x1 = 0;
  w.visible = false;
  w.m = V3<T>(in.means[3 * i], in.means[3 * i + 1], in.means[3 * i + 2]);
  w.p = Rc * w.m + tc;
  w.z = w.p.z();
  if (!(w.z > T(kNear))) return;
  const T fx = T(cam.fx), fy = T(cam.fy), cx = T(cam.cx), cy = T(cam.cy);
  const T* q = in.quats + 4 * i;
  w.qnorm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (!(w.qnorm > T(0))) return;
  const T qw = q[0] / w.qnorm, qx = q[1] / w.qnorm, qy = q[2] / w.qnorm, qz = q[3] / w.qnorm;
  w.Rq = quat_to_rotmat(qw, qx, qy, qz);
  w.s = V3<T>(std::exp(in.log_scales[3 * i]), std::exp(in.log_scales[3 * i + 1]), std::exp(in.log_scales[3 * i + 2]));
  w.M = w.Rq * w.s.asDiagonal();
  w.Sig = w.M * w.M.transpose();
  w.Sc = Rc * w.Sig * Rc.transpose();
  const T W = T(cam.width), H = T(cam.height);
  const T tan_x = T(0.5) * W / fx, tan_y = T(0.5) * H / fy;
  const T lim_xp = (W - cx) / fx + T(kFovClamp - 1) * tan_x, lim_xn = cx / fx + T(kFovClamp - 1) * tan_x;
  const T lim_yp = (H - cy) / fy + T(kFovClamp - 1) * tan_y, lim_yn = cy / fy + T(kFovClamp - 1) * tan_y;
  const T rx = w.p.x() / w.z, ry = w.p.y() / w.z;
  w.ux = std::clamp(rx, -lim_xn, lim_xp);
  w.uy = std::clamp(ry, -lim_yn, lim_yp);
  w.clamp_x = w.ux != rx;
  w.clamp_y = w.uy != ry;
  w.J << fx / w.z, T(0), -fx * w.ux / w.z, T(0), fy / w.z, -fy * w.uy / w.z;
  const Eigen::Matrix<T, 2, 2> S2 = w.J * w.Sc * w.J.transpose();
  w.A0 = S2(0, 0);
  w.C0 = S2(1, 1);
  w.B = T(0.5) * (S2(0, 1) + S2(1, 0));
  w.A = w.A0 + T(kDilation);
  w.C = w.C0 + T(kDilation);
  w.det = w.A * w.C - w.B * w.B;
  if (!(w.det > T(0))) return;
  w.det0 = w.A0 * w.C0 - w.B * w.B;
  w.comp = antialiased ? std::sqrt(std::max(T(0), w.det0 / w.det)) : T(1);
  w.sig = T(1) / (T(1) + std::exp(-in.opac[i]));
  const T o = w.sig * w.comp;
  if (!(o >= T(kAlphaMin))) return;
  out.ca = w.C / w.det;
  out.cb = -w.B / w.det;
  out.cc = w.A / w.det;
  out.op = o;
  const T log_o = std::log(T(255) * o);  // α = o·exp(−σ) ≥ 1/255 ⇔ σ ≤ ln(255·o)
  out.sigma_max = log_o + T(1e-3);
  out.mx = fx * w.p.x() / w.z + cx;
  out.my = fy * w.p.y() / w.z + cy;
  out.depth = w.z;
  const T e = std::min(T(kMaxExtent), std::sqrt(T(2) * log_o));
  const T ext_x = std::ceil(e * std::sqrt(w.A)), ext_y = std::ceil(e * std::sqrt(w.C));
  // Pixel centres j + 0.5 with |mx − (j + 0.5)| ≤ ext_x.
  const T fx0 = std::ceil(out.mx - ext_x - T(0.5)), fx1 = std::floor(out.mx + ext_x - T(0.5));
  const T fy0 = std::ceil(out.my - ext_y - T(0.5)), fy1 = std::floor(out.my + ext_y - T(0.5));
  if (!(fx1 >= T(0) && fx0 <= W - T(1) && fy1 >= T(0) && fy0 <= H - T(1))) return;
  out.x0 = int(std::max(T(0), fx0));
  out.x1 = int(std::min(W - T(1), fx1));
  out.y0 = int(std::max(T(0), fy0));
  out.y1 = int(std::min(H - T(1), fy1));
  // RGB from SH, and the depth.
  w.vdir = w.m - center;
  const T vn = w.vdir.norm();
  w.dir = vn > T(0) ? V3<T>(w.vdir / vn) : V3<T>(T(0), T(0), T(1));
  sh_basis<T>(in.degree, w.dir.x(), w.dir.y(), w.dir.z(), w.basis, nullptr);
  const int nb = sh_coeffs(in.degree);
  const T* shi = in.sh + Index(in.K) * 3 * i;
  for (int c = 0; c < 3; ++c) {
    T v = T(0.5);
    for (int k = 0; k < nb; ++k) v += w.basis[k] * shi[3 * k + c];
    w.rgb_raw[c] = v;
    rgbz[c] = std::max(T(0), v);
  }
  rgbz[3] = w.z;
  w.visible = true;
}

// Camera gradient partial: dL/dR (effective, 9) and dL/dt (3).
struct CamGrad {
  double v[12] = {0};
  CamGrad& operator+=(const CamGrad& o) {
    for (int k = 0; k < 12; ++k) v[k] += o.v[k];
    return *this;
  }
};

}  // namespace

template <class T>
void project_gaussians(const Inputs<T>& in, const CamParams& cam, bool antialiased, Proj<T>* proj, T* colours) {
  const M3<T> Rc = cam.extrinsics.R().cast<T>();
  const V3<T> tc = cam.extrinsics.t().cast<T>(), center = cam.center.cast<T>();
  ad::parallel_for(in.n, 400, [&](Index s, Index e) {
    for (Index i = s; i < e; ++i) {
      ProjWork<T> w;
      project_one(in, cam, Rc, tc, center, antialiased, i, proj[i], colours + i * 4, w);
    }
  });
}

template <class T>
void project_gaussians_vjp(ad::Tape<T>& tape, const Inputs<T>& in, const CamParams& cam, const Frame<T>& f,
                           bool antialiased, bool detach, const T* slots, const ProjectionGrads<T>& grads) {
  const int D = in.D, SW = kSlotGeom + D;
  const M3<T> Rc = cam.extrinsics.R().template cast<T>();
  const V3<T> tc = cam.extrinsics.t().template cast<T>(), center = cam.center.template cast<T>();
  ad::TensorRef<T> g_means = grads.means, g_ls = grads.log_scales, g_q = grads.quats, g_op = grads.opacity_logits;
  ad::TensorRef<T> g_sh = grads.sh, g_feat = grads.features, g_delta = grads.pose_delta;
  const int nthreads = std::max(1, omp_get_max_threads());
  const Index nvis = Index(f.vis.size());
  constexpr Index kBlock = 256;
  const Index nblocks = (nvis + kBlock - 1) / kBlock;
  std::span<CamGrad> cam_parts = arena_array<CamGrad>(tape, std::max<Index>(nblocks, 1));
  const bool want_cam = !g_delta.empty();
  const T fx = T(cam.fx), fy = T(cam.fy);
  const int nb = sh_coeffs(in.degree);
#pragma omp parallel for schedule(dynamic, 4) if (nblocks > 1 && nthreads > 1)
  for (Index blk = 0; blk < nblocks; ++blk) {
    CamGrad cg;
    T sums[kSlotGeom + 256];
    for (Index kv = blk * kBlock; kv < std::min(nvis, (blk + 1) * kBlock); ++kv) {
      const Index i = f.vis[std::size_t(kv)];
      std::fill(sums, sums + SW, T(0));
      for (std::int32_t j = f.g_off[std::size_t(kv)]; j < f.g_off[std::size_t(kv) + 1]; ++j) {
        const T* sl = slots + Index(f.g_slots[std::size_t(j)]) * SW;
        for (int c = 0; c < SW; ++c) sums[c] += sl[c];
      }
      Proj<T> P;
      T rgbz[4];
      ProjWork<T> w;
      project_one(in, cam, Rc, tc, center, antialiased, i, P, rgbz, w);
      const T* dcol = sums + kSlotGeom;
      // Colour: clamp max(0, ·), SH coefficients, direction.
      T g_rgb[3];
      for (int c = 0; c < 3; ++c) g_rgb[c] = w.rgb_raw[c] > T(0) ? dcol[c] : T(0);
      T* gsh = g_sh.data() + Index(in.K) * 3 * i;
      for (int k = 0; k < nb; ++k)
        for (int c = 0; c < 3; ++c) gsh[3 * k + c] += w.basis[k] * g_rgb[c];
      if (!g_feat.empty())
        for (int fi = 0; fi < in.F; ++fi) g_feat[Index(in.F) * i + fi] += dcol[3 + fi];
      if (detach) continue;
      V3<T> g_m = V3<T>::Zero(), g_p = V3<T>::Zero(), g_center = V3<T>::Zero();
      if (nb > 1) {  // dL/ddir = Σ_k (Σ_c g_c sh_kc) ∇b_k; d dir/dv = (I − dir dirᵀ)/|v|
        T basis[16], db[48];
        sh_basis<T>(in.degree, w.dir.x(), w.dir.y(), w.dir.z(), basis, db);
        const T* shi = in.sh + Index(in.K) * 3 * i;
        V3<T> g_dir = V3<T>::Zero();
        for (int k = 1; k < nb; ++k) {
          const T gk = g_rgb[0] * shi[3 * k] + g_rgb[1] * shi[3 * k + 1] + g_rgb[2] * shi[3 * k + 2];
          g_dir += gk * V3<T>(db[3 * k], db[3 * k + 1], db[3 * k + 2]);
        }
        const T vn = w.vdir.norm();
        if (vn > T(0)) {
          const V3<T> g_v = (g_dir - w.dir * w.dir.dot(g_dir)) / vn;
          g_m += g_v;
          g_center -= g_v;
        }
      }
      g_p.z() += dcol[3 + in.F];  // depth channel
      // Opacity: o = sigmoid(l)·comp.
      const T dop = sums[5];
      g_op[i] += dop * w.comp * w.sig * (T(1) - w.sig);
      const T g_comp = dop * w.sig;
      // Conic → Σ': dL/dΣ' = −Q Gq Q (matrix form; Gq holds dL/db / 2 off the diagonal).
      Eigen::Matrix<T, 2, 2> Q, Gq;
      Q << P.ca, P.cb, P.cb, P.cc;
      Gq << sums[2], T(0.5) * sums[3], T(0.5) * sums[3], sums[4];
      Eigen::Matrix<T, 2, 2> G2 = -Q * Gq * Q;
      if (antialiased && w.comp > T(0)) {  // d comp = comp/2 (tr(M0⁻¹ dΣ') − tr(Σ'⁻¹ dΣ'))
        Eigen::Matrix<T, 2, 2> M0inv;
        M0inv << w.C0 / w.det0, -w.B / w.det0, -w.B / w.det0, w.A0 / w.det0;
        G2 += g_comp * w.comp * T(0.5) * (M0inv - Q);
      }
      // mean2d = (fx x/z + cx, fy y/z + cy).
      const T z = w.z, z2 = z * z;
      g_p.x() += sums[0] * fx / z;
      g_p.y() += sums[1] * fy / z;
      g_p.z() += -sums[0] * fx * w.p.x() / z2 - sums[1] * fy * w.p.y() / z2;
      // Σ' = J Sc Jᵀ + εI: dL/dSc = Jᵀ G2 J, dL/dJ = 2 G2 J Sc.
      const M3<T> G_Sc = w.J.transpose() * G2 * w.J;
      const Eigen::Matrix<T, 2, 3> G_J = T(2) * G2 * w.J * w.Sc;
      g_p.z() += -G_J(0, 0) * fx / z2 - G_J(1, 1) * fy / z2;
      if (!w.clamp_x) {
        g_p.x() += -G_J(0, 2) * fx / z2;
        g_p.z() += G_J(0, 2) * T(2) * fx * w.p.x() / (z2 * z);
      } else {
        g_p.z() += G_J(0, 2) * fx * w.ux / z2;
      }
      if (!w.clamp_y) {
        g_p.y() += -G_J(1, 2) * fy / z2;
        g_p.z() += G_J(1, 2) * T(2) * fy * w.p.y() / (z2 * z);
      } else {
        g_p.z() += G_J(1, 2) * fy * w.uy / z2;
      }
      // Sc = R Σ Rᵀ; Σ = M Mᵀ, M = R_q diag(s).
      const M3<T> G_Sig = Rc.transpose() * G_Sc * Rc;
      const M3<T> G_M = T(2) * G_Sig * w.M;
      const M3<T> G_Rq = G_M * w.s.asDiagonal();
      for (int j = 0; j < 3; ++j) {
        const T gs = G_M.col(j).dot(w.Rq.col(j));
        g_ls[3 * i + j] += gs * w.s[j];
      }
      {
        const T* q = in.quats + 4 * i;
        const T qw = q[0] / w.qnorm, qx = q[1] / w.qnorm, qy = q[2] / w.qnorm, qz = q[3] / w.qnorm;
        const M3<T>& G = G_Rq;
        const T gw = T(2) * (-qz * G(0, 1) + qy * G(0, 2) + qz * G(1, 0) - qx * G(1, 2) - qy * G(2, 0) + qx * G(2, 1));
        const T gx = T(2) * (qy * G(0, 1) + qz * G(0, 2) + qy * G(1, 0) - T(2) * qx * G(1, 1) - qw * G(1, 2) +
                             qz * G(2, 0) + qw * G(2, 1) - T(2) * qx * G(2, 2));
        const T gy = T(2) * (-T(2) * qy * G(0, 0) + qx * G(0, 1) + qw * G(0, 2) + qx * G(1, 0) + qz * G(1, 2) -
                             qw * G(2, 0) + qz * G(2, 1) - T(2) * qy * G(2, 2));
        const T gz = T(2) * (-T(2) * qz * G(0, 0) - qw * G(0, 1) + qx * G(0, 2) + qw * G(1, 0) - T(2) * qz * G(1, 1) +
                             qy * G(1, 2) + qx * G(2, 0) + qy * G(2, 1));
        const T dot = qw * gw + qx * gx + qy * gy + qz * gz;  // normalisation: (g − q̂(q̂·g))/|q|
        g_q[4 * i] += (gw - qw * dot) / w.qnorm;
        g_q[4 * i + 1] += (gx - qx * dot) / w.qnorm;
        g_q[4 * i + 2] += (gy - qy * dot) / w.qnorm;
        g_q[4 * i + 3] += (gz - qz * dot) / w.qnorm;
      }
      // p = R m + t.
      g_m += Rc.transpose() * g_p;
      for (int k = 0; k < 3; ++k) g_means[3 * i + k] += g_m[k];
      if (want_cam) {  // dL/dR += 2 G_Sc R Σ + g_p mᵀ − t g_cᵀ; dL/dt += g_p − R g_c
        const M3<T> G_R = T(2) * G_Sc * Rc * w.Sig + g_p * w.m.transpose() - tc * g_center.transpose();
        const V3<T> G_t = g_p - Rc * g_center;
        for (int r = 0; r < 3; ++r)
          for (int c = 0; c < 3; ++c) cg.v[3 * r + c] += double(G_R(r, c));
        for (int r = 0; r < 3; ++r) cg.v[9 + r] += double(G_t[r]);
      }
    }
    cam_parts[std::size_t(blk)] = cg;
  }
  if (want_cam) {
    CamGrad total;
    for (Index blk = 0; blk < nblocks; ++blk) total += cam_parts[std::size_t(blk)];
    Mat3d G_R;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) G_R(r, c) = total.v[3 * r + c];
    const Vec3d G_t(total.v[9], total.v[10], total.v[11]);
    // R = R_δ R0, t = R_δ t0 + J_l ρ: geom::PerturbedExtrinsics::vjp.
    const geom::Vector6d dL_ddelta = cam.extrinsics.vjp(G_R, G_t);
    for (int k = 0; k < 6; ++k) g_delta[k] += T(dL_ddelta[k]);
  }
}

#define MVHR_INSTANTIATE(T)                                                                                          \
  template void project_gaussians(const Inputs<T>&, const CamParams&, bool, Proj<T>*, T*);                           \
  template void project_gaussians_vjp(ad::Tape<T>&, const Inputs<T>&, const CamParams&, const Frame<T>&, bool, bool, \
                                      const T*, const ProjectionGrads<T>&);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::splat::detail
