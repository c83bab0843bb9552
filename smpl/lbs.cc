#include "smpl/lbs.h"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "autodiff/op_helpers.h"
#include "autodiff/ops.h"
#include "autodiff/parallel.h"
#include "geom/kinematics.h"
#include "geom/rotation.h"

namespace mvhr::smpl {

using ad::Index;
using ad::Shape;
using ad::Tape;
using ad::TensorRef;
using ad::Var;

namespace {

// Fixed number of blocks (a function of the problem size only) for deterministic reductions over vertices.
constexpr ad::Index kMaxBlocks = 32;
// Persons handled together in the skinning backward pass (a stack buffer of 12 values each).
constexpr ad::Index kMaxPersonsPerRun = 16;

template <class T>
using RowMat = ad::RowMat<T>;
template <class T>
using CMap = Eigen::Map<const RowMat<T>>;
template <class T>
using MMap = Eigen::Map<RowMat<T>>;

template <class T>
void require_constant(const char* op, const char* what, const Var<T>& x) {
  if (x.requires_grad())
    throw std::invalid_argument(std::string(op) + ": " + what +
                                " is a model array and must be a constant (its gradient is not computed)");
}

std::string dims(std::initializer_list<Index> d) {
  std::string s = "[";
  bool first = true;
  for (Index x : d) s += (first ? "" : ", ") + std::to_string(x), first = false;
  return s + "]";
}

// ---- shaped_joints --------------------------------------------------------------------------------------------
template <class T>
class ShapedJointsCtx final : public ad::BackwardCtx<T> {
 public:
  ShapedJointsCtx(int betas, int jdirs) : betas_(betas), jdirs_(jdirs) {}
  void backward(Tape<T>& tape, int out) override {
    TensorRef<T> dB = tape.grad_acc(betas_);
    if (dB.empty()) return;
    const TensorRef<T> D = tape.value(jdirs_), g = tape.grad(out);
    const Index P = dB.rows(), b = dB.cols(), B = D.cols();
    const CMap<T> Dm(D.data(), 3 * kNumJoints, B);
    const CMap<T> G(g.data(), P, 3 * kNumJoints);
    dB.mat().noalias() += G * Dm.leftCols(b);  // [P, 72]·[72, b]
  }
  const char* name() const override { return "smpl_shaped_joints"; }

 private:
  int betas_, jdirs_;
};

// ---- blend_vertices -------------------------------------------------------------------------------------------
template <class T>
class BlendCtx final : public ad::BackwardCtx<T> {
 public:
  BlendCtx(int betas, int R, int dirs) : betas_(betas), R_(R), dirs_(dirs) {}
  void backward(Tape<T>& tape, int out) override {
    TensorRef<T> dB = tape.grad_acc(betas_), dR = tape.grad_acc(R_);
    if (dB.empty() && dR.empty()) return;
    const TensorRef<T> D = tape.value(dirs_), g = tape.grad(out);
    const Index P = g.rows(), V3 = D.rows(), K = D.cols(), B = K - kNumPoseBasis;
    // dC = g·D [P, K], a reduction over the V*3 rows: fixed row blocks (a function of V only), one partial per
    // block, added in block order — deterministic for any thread count. Reads D once.
    const Index nb = std::clamp<Index>(V3 / 512, 1, kMaxBlocks);
    const Index rows_per = (V3 + nb - 1) / nb;
    TensorRef<T> parts = tape.alloc(Shape{nb, P * K});
    const T* Dp = D.data();
    ad::parallel_for(nb, rows_per * P * K, [&](Index b0, Index b1) {
      for (Index b = b0; b < b1; ++b) {
        MMap<T> part(parts.data() + b * P * K, P, K);
        part.setZero();
        const Index r0 = b * rows_per, r1 = std::min(V3, r0 + rows_per);
        for (Index i = r0; i < r1; ++i) {
          const Eigen::Map<const Eigen::Matrix<T, 1, Eigen::Dynamic>> Di(Dp + i * K, K);
          for (Index p = 0; p < P; ++p) part.row(p) += g[p * V3 + i] * Di;
        }
      }
    });
    TensorRef<T> dC = tape.alloc(Shape{P, K});
    MMap<T> dCm(dC.data(), P, K);
    dCm = MMap<T>(parts.data(), P, K);
    for (Index b = 1; b < nb; ++b) dCm += MMap<T>(parts.data() + b * P * K, P, K);
    for (Index p = 0; p < P; ++p) {
      if (!dB.empty())
        for (Index b = 0; b < dB.cols(); ++b) dB[p * dB.cols() + b] += dC[p * K + b];
      if (!dR.empty())
        for (Index i = 0; i < kNumPoseBasis; ++i) dR[(p * kNumJoints + 1) * 9 + i] += dC[p * K + B + i];
    }
  }
  const char* name() const override { return "smpl_blend_vertices"; }

 private:
  int betas_, R_, dirs_;
};

// ---- skin_vertices --------------------------------------------------------------------------------------------
template <class T>
class SkinCtx final : public ad::BackwardCtx<T> {
 public:
  SkinCtx(int vp, int A, int W, TensorRef<T> blended, TensorRef<T> nonzero)
      : vp_(vp), A_(A), W_(W), blended_(blended), nonzero_(nonzero) {}
  void backward(Tape<T>& tape, int out) override {
    TensorRef<T> dvp = tape.grad_acc(vp_), dA = tape.grad_acc(A_);
    if (dvp.empty() && dA.empty()) return;
    const TensorRef<T> vp = tape.value(vp_), W = tape.value(W_), g = tape.grad(out);
    const Index P = vp.rows(), V = W.rows(), PC = P * 12, AJ = Index(kNumJoints) * PC;
    const T* Tb = blended_.data();  // [V, P*12]
    // dA is a reduction over vertices: fixed vertex blocks (a function of V only), one partial per block, added
    // in block order — deterministic for any thread count.
    const Index nb = std::clamp<Index>(V / 256, 1, kMaxBlocks), per = (V + nb - 1) / nb;
    TensorRef<T> parts;
    if (!dA.empty()) parts = tape.alloc(Shape{nb, AJ});
    ad::parallel_for(nb, per * P * 200, [&](Index b0, Index b1) {
      for (Index blk = b0; blk < b1; ++blk) {
        T* part = dA.empty() ? nullptr : parts.data() + blk * AJ;
        if (part) std::fill(part, part + AJ, T(0));
        const Index v0 = blk * per, v1 = std::min(V, v0 + per);
        for (Index v = v0; v < v1; ++v) {
          const T* wv = W.data() + v * kNumJoints;
          const T* Tv = Tb + v * PC;
          T dT[12 * kMaxPersonsPerRun];  // dL/dT_pv for the persons of this run, contiguous
          for (Index p0 = 0; p0 < P; p0 += kMaxPersonsPerRun) {
            const Index np = std::min<Index>(kMaxPersonsPerRun, P - p0);
            for (Index p = p0; p < p0 + np; ++p) {
              const T* Tp = Tv + p * 12;
              const T* gv = g.data() + p * V * 3 + v * 3;
              if (!dvp.empty()) {
                T* d = dvp.data() + p * V * 3 + v * 3;
                for (int c = 0; c < 3; ++c) d[c] += Tp[c] * gv[0] + Tp[4 + c] * gv[1] + Tp[8 + c] * gv[2];
              }
              const T* x = vp.data() + p * V * 3 + v * 3;
              T* dt = dT + (p - p0) * 12;
              for (int r = 0; r < 3; ++r) {
                dt[r * 4 + 0] = gv[r] * x[0];
                dt[r * 4 + 1] = gv[r] * x[1];
                dt[r * 4 + 2] = gv[r] * x[2];
                dt[r * 4 + 3] = gv[r];
              }
            }
            if (!part) continue;
            const T* list = nonzero_.data() + v * 25;
            const int n = int(list[0]);
            for (int q = 1; q <= n; ++q) {
              const Index j = Index(list[q]);
              const T w = wv[j];
              T* dAj = part + j * PC + p0 * 12;  // [24, P*12] joint-major partial
              for (Index c = 0; c < np * 12; ++c) dAj[c] += w * dT[c];
            }
          }
        }
      }
    });
    if (dA.empty()) return;
    for (Index blk = 0; blk < nb; ++blk) {
      const T* part = parts.data() + blk * AJ;
      for (Index p = 0; p < P; ++p)
        for (Index j = 0; j < kNumJoints; ++j)
          for (Index c = 0; c < 12; ++c) dA[(p * kNumJoints + j) * 12 + c] += part[j * PC + p * 12 + c];
    }
  }
  const char* name() const override { return "smpl_skin_vertices"; }

 private:
  int vp_, A_, W_;
  TensorRef<T> blended_;  // [V, P*12] Σ_j w_vj A_pj, arena memory filled in the forward pass
  TensorRef<T> nonzero_;  // [V, 25] count + joints of the nonzero weights (arena, forward pass)
};

// ---- scale_translate ------------------------------------------------------------------------------------------
template <class T>
class ScaleTranslateCtx final : public ad::BackwardCtx<T> {
 public:
  ScaleTranslateCtx(int x, int s, int t) : x_(x), s_(s), t_(t) {}
  void backward(Tape<T>& tape, int out) override {
    const TensorRef<T> g = tape.grad(out), x = tape.value(x_);
    const Index P = x.rows(), M = x.cols() / 3;
    TensorRef<T> dx = tape.grad_acc(x_), dt = tape.grad_acc(t_);
    TensorRef<T> ds = s_ >= 0 ? tape.grad_acc(s_) : TensorRef<T>();
    const TensorRef<T> s = s_ >= 0 ? tape.value(s_) : TensorRef<T>();
    for (Index p = 0; p < P; ++p) {
      const T sp = s.empty() ? T(1) : s[p];
      T acc_s = 0, acc_t[3] = {0, 0, 0};
      for (Index m = 0; m < M; ++m)
        for (int k = 0; k < 3; ++k) {
          const Index i = p * M * 3 + m * 3 + k;
          if (!dx.empty()) dx[i] += sp * g[i];
          acc_s += g[i] * x[i];
          acc_t[k] += g[i];
        }
      if (!ds.empty()) ds[p] += acc_s;
      if (!dt.empty())
        for (int k = 0; k < 3; ++k) dt[p * 3 + k] += acc_t[k];
    }
  }
  const char* name() const override { return "smpl_scale_translate"; }

 private:
  int x_, s_, t_;  // s_ = −1: no scale
};

// ---- regress_joints -------------------------------------------------------------------------------------------
template <class T>
class RegressCtx final : public ad::BackwardCtx<T> {
 public:
  RegressCtx(int verts, int reg) : verts_(verts), reg_(reg) {}
  void backward(Tape<T>& tape, int out) override {
    TensorRef<T> dX = tape.grad_acc(verts_);
    if (dX.empty()) return;
    const TensorRef<T> Rg = tape.value(reg_), g = tape.grad(out);
    const Index P = dX.rows(), J = Rg.rows(), V = Rg.cols();
    const CMap<T> Rm(Rg.data(), J, V);
    for (Index p = 0; p < P; ++p)
      MMap<T>(dX.data() + p * V * 3, V, 3).noalias() += Rm.transpose() * CMap<T>(g.data() + p * J * 3, J, 3);
  }
  const char* name() const override { return "smpl_regress_joints"; }

 private:
  int verts_, reg_;
};

}  // namespace

// ---- public ops -------------------------------------------------------------------------------------------------

template <class T>
Var<T> shaped_joints(const Var<T>& betas, const Var<T>& j_template, const Var<T>& j_shapedirs) {
  const char* op = "shaped_joints";
  Tape<T>& tape = ad::same_tape(op, betas, j_template, j_shapedirs);
  if (j_shapedirs.shape().rank() != 2 || j_shapedirs.shape()[0] != 3 * kNumJoints)
    ad::shape_error(op, "j_shapedirs", "[72, B]", j_shapedirs.shape());
  const Index B = j_shapedirs.shape()[1];
  if (j_template.shape() != Shape{1, 3 * kNumJoints}) ad::shape_error(op, "j_template", "[1, 72]", j_template.shape());
  if (betas.shape().rank() != 2 || betas.shape()[1] < 1 || betas.shape()[1] > B)
    ad::shape_error(op, "betas", "[P, b] with 1 <= b <= " + std::to_string(B), betas.shape());
  require_constant(op, "j_template", j_template);
  require_constant(op, "j_shapedirs", j_shapedirs);
  const Index P = betas.shape()[0], b = betas.shape()[1];
  TensorRef<T> J = tape.alloc(Shape{P * kNumJoints, 3});
  const CMap<T> D(j_shapedirs.value().data(), 3 * kNumJoints, B);
  MMap<T> Jm(J.data(), P, 3 * kNumJoints);
  Jm.noalias() = CMap<T>(betas.value().data(), P, b) * D.leftCols(b).transpose();
  Jm.rowwise() += CMap<T>(j_template.value().data(), 1, 3 * kNumJoints).row(0);
  return tape.template record<ShapedJointsCtx<T>>(J, {&betas}, betas.id(), j_shapedirs.id());
}

template <class T>
Var<T> blend_vertices(const Var<T>& betas, const Var<T>& R, const Var<T>& v_template, const Var<T>& blend_dirs) {
  const char* op = "blend_vertices";
  Tape<T>& tape = ad::same_tape(op, betas, R, v_template, blend_dirs);
  if (blend_dirs.shape().rank() != 2 || blend_dirs.shape()[1] <= kNumPoseBasis || blend_dirs.shape()[0] % 3 != 0)
    ad::shape_error(op, "blend_dirs", "[V*3, B + 207] with B >= 1", blend_dirs.shape());
  const Index V3 = blend_dirs.shape()[0], K = blend_dirs.shape()[1], B = K - kNumPoseBasis;
  if (v_template.shape() != Shape{1, V3}) ad::shape_error(op, "v_template", dims({1, V3}), v_template.shape());
  if (betas.shape().rank() != 2 || betas.shape()[1] < 1 || betas.shape()[1] > B)
    ad::shape_error(op, "betas", "[P, b] with 1 <= b <= " + std::to_string(B), betas.shape());
  const Index P = betas.shape()[0], b = betas.shape()[1];
  if (R.shape() != Shape{P * kNumJoints, 9}) ad::shape_error(op, "R", dims({P * kNumJoints, 9}), R.shape());
  require_constant(op, "v_template", v_template);
  require_constant(op, "blend_dirs", blend_dirs);
  TensorRef<T> C = tape.alloc(Shape{P, K});
  const TensorRef<T> bv = betas.value(), Rv = R.value();
  for (Index p = 0; p < P; ++p) {
    T* c = C.data() + p * K;
    for (Index i = 0; i < B; ++i) c[i] = i < b ? bv[p * b + i] : T(0);
    for (Index i = 0; i < kNumPoseBasis; ++i) {
      const Index k = i % 9;
      c[B + i] = Rv[(p * kNumJoints + 1) * 9 + i] - ((k == 0 || k == 4 || k == 8) ? T(1) : T(0));
    }
  }
  // out_pi = v_template_i + C_p·D_i, streaming D [V*3, K] once for all persons (rows split over threads; D_i is
  // read from memory once and reused from L1 for the P dot products).
  TensorRef<T> out = tape.alloc(Shape{P, V3});
  const T* Dp = blend_dirs.value().data();
  const T* vt = v_template.value().data();
  ad::parallel_for(V3, P * K, [&](Index i0, Index i1) {
    for (Index i = i0; i < i1; ++i) {
      const Eigen::Map<const Eigen::Matrix<T, Eigen::Dynamic, 1>> Di(Dp + i * K, K);
      for (Index p = 0; p < P; ++p) out[p * V3 + i] = vt[i] + C.mat().row(p).dot(Di.transpose());
    }
  });
  return tape.template record<BlendCtx<T>>(out, {&betas, &R}, betas.id(), R.id(), blend_dirs.id());
}

template <class T>
Var<T> skin_vertices(const Var<T>& v_posed, const Var<T>& A, const Var<T>& weights) {
  const char* op = "skin_vertices";
  Tape<T>& tape = ad::same_tape(op, v_posed, A, weights);
  if (weights.shape().rank() != 2 || weights.shape()[1] != kNumJoints)
    ad::shape_error(op, "weights", "[V, 24]", weights.shape());
  const Index V = weights.shape()[0];
  if (v_posed.shape().rank() != 2 || v_posed.shape()[1] != 3 * V)
    ad::shape_error(op, "v_posed", "[P, " + std::to_string(3 * V) + "]", v_posed.shape());
  const Index P = v_posed.shape()[0], PC = P * 12;
  if (A.shape() != Shape{P * kNumJoints, 12}) ad::shape_error(op, "A", dims({P * kNumJoints, 12}), A.shape());
  require_constant(op, "weights", weights);
  // Per vertex: T_pv = Σ_j w_vj A_pj (zero weights skipped), then out_pv = T_pv·[v_posed_pv; 1]. T is kept for
  // the backward pass.
  const TensorRef<T> Av = A.value(), vp = v_posed.value(), W = weights.value();
  // A rearranged to [24, P*12] (joint-major) so each weight scales every person's transform in one run.
  TensorRef<T> Ar = tape.alloc(Shape{kNumJoints, PC});
  for (Index p = 0; p < P; ++p)
    for (Index j = 0; j < kNumJoints; ++j)
      for (Index c = 0; c < 12; ++c) Ar[j * PC + p * 12 + c] = Av[(p * kNumJoints + j) * 12 + c];
  TensorRef<T> Tb = tape.alloc(Shape{V, PC});
  TensorRef<T> out = tape.alloc(Shape{P, 3 * V});
  // The nonzero weights of each vertex, compacted without branches (SMPL's are sparse: a handful per vertex) and
  // kept for the backward pass: nz[v·25] = count, nz[v·25 + 1 + n] = joint of the n-th nonzero weight (small
  // integers, stored exactly in T because the tape's arena hands out T buffers).
  TensorRef<T> nzt = tape.alloc(Shape{V, 25});
  T* nz = nzt.data();
  ad::parallel_for(V, 24 * PC, [&](Index v0, Index v1) {
    for (Index v = v0; v < v1; ++v) {
      T* Tv = Tb.data() + v * PC;
      std::fill(Tv, Tv + PC, T(0));
      const T* wv = W.data() + v * kNumJoints;
      T* list = nz + v * 25 + 1;
      int n = 0;
      for (int j = 0; j < kNumJoints; ++j) {
        list[n] = T(j);
        n += wv[j] != T(0);
      }
      nz[v * 25] = T(n);
      for (int q = 0; q < n; ++q) {
        const Index j = Index(list[q]);
        const T w = wv[j];
        const T* Aj = Ar.data() + j * PC;  // every person's A_j, contiguous
        for (Index c = 0; c < PC; ++c) Tv[c] += w * Aj[c];
      }
      for (Index p = 0; p < P; ++p) {
        const T* Tp = Tv + p * 12;
        const T* x = vp.data() + p * V * 3 + v * 3;
        T* o = out.data() + p * V * 3 + v * 3;
        for (int r = 0; r < 3; ++r)
          o[r] = Tp[r * 4] * x[0] + Tp[r * 4 + 1] * x[1] + Tp[r * 4 + 2] * x[2] + Tp[r * 4 + 3];
      }
    }
  });
  return tape.template record<SkinCtx<T>>(out, {&v_posed, &A}, v_posed.id(), A.id(), weights.id(), Tb, nzt);
}

template <class T>
Var<T> scale_translate(const Var<T>& x, const Var<T>& scale, const Var<T>& transl) {
  const char* op = "scale_translate";
  Tape<T>& tape = ad::same_tape(op, x, transl);
  if (x.shape().rank() != 2 || x.shape()[1] % 3 != 0) ad::shape_error(op, "x", "[P, M*3]", x.shape());
  const Index P = x.shape()[0], M = x.shape()[1] / 3;
  if (transl.shape() != Shape{P, 3}) ad::shape_error(op, "transl", dims({P, 3}), transl.shape());
  const bool has_scale = scale.valid();
  if (has_scale) {
    ad::same_tape(op, x, scale);
    if (scale.shape() != Shape{P, 1}) ad::shape_error(op, "scale", dims({P, 1}), scale.shape());
  }
  TensorRef<T> out = tape.alloc(x.shape());
  const TensorRef<T> xv = x.value(), tv = transl.value();
  const TensorRef<T> sv = has_scale ? scale.value() : TensorRef<T>();
  for (Index p = 0; p < P; ++p) {
    const T s = has_scale ? sv[p] : T(1);
    for (Index m = 0; m < M; ++m)
      for (int k = 0; k < 3; ++k) out[(p * M + m) * 3 + k] = s * xv[(p * M + m) * 3 + k] + tv[p * 3 + k];
  }
  if (has_scale)
    return tape.template record<ScaleTranslateCtx<T>>(out, {&x, &scale, &transl}, x.id(), scale.id(), transl.id());
  return tape.template record<ScaleTranslateCtx<T>>(out, {&x, &transl}, x.id(), -1, transl.id());
}

template <class T>
Var<T> regress_joints(const Var<T>& verts, const Var<T>& regressor) {
  const char* op = "regress_joints";
  Tape<T>& tape = ad::same_tape(op, verts, regressor);
  if (regressor.shape().rank() != 2) ad::shape_error(op, "regressor", "[J, V]", regressor.shape());
  const Index J = regressor.shape()[0], V = regressor.shape()[1];
  if (verts.shape().rank() != 2 || verts.shape()[1] != 3 * V)
    ad::shape_error(op, "verts", "[P, " + std::to_string(3 * V) + "]", verts.shape());
  require_constant(op, "regressor", regressor);
  const Index P = verts.shape()[0];
  TensorRef<T> out = tape.alloc(Shape{P, J * 3});
  const CMap<T> Rm(regressor.value().data(), J, V);
  for (Index p = 0; p < P; ++p)
    MMap<T>(out.data() + p * J * 3, J, 3).noalias() = Rm * CMap<T>(verts.value().data() + p * V * 3, V, 3);
  return tape.template record<RegressCtx<T>>(out, {&verts}, verts.id(), regressor.id());
}

// ---- BodyModel, body_forward --------------------------------------------------------------------------------------

template <class T>
BodyModel<T>::BodyModel(const SmplModelData& d) {
  d.validate();
  const Index V = d.num_vertices(), B = d.num_betas(), K = B + kNumPoseBasis;
  if (B < 1) throw std::invalid_argument("SMPL model: shapedirs must have at least 1 shape direction, got 0");
  num_vertices = int(V), num_betas = int(B);
  v_template = ad::Tensor<T>(Shape{1, 3 * V});
  for (Index i = 0; i < 3 * V; ++i) v_template[i] = T(d.v_template[i]);
  blend_dirs = ad::Tensor<T>(Shape{3 * V, K});
  for (Index r = 0; r < 3 * V; ++r) {
    for (Index b = 0; b < B; ++b) blend_dirs[r * K + b] = T(d.shapedirs[r * B + b]);
    for (Index i = 0; i < kNumPoseBasis; ++i) blend_dirs[r * K + B + i] = T(d.posedirs[r * kNumPoseBasis + i]);
  }
  // In double, then cast: J = J_regressor · v_template and J_regressor · shapedirs (linear, so J_regressor ·
  // v_shaped = j_template + j_shapedirs · β).
  const CMap<double> Jr(d.j_regressor.data(), kNumJoints, V);
  const RowMat<double> jt = Jr * CMap<double>(d.v_template.data(), V, 3);  // [24, 3]
  j_template = ad::Tensor<T>(Shape{1, 3 * kNumJoints});
  for (Index i = 0; i < 3 * kNumJoints; ++i) j_template[i] = T(jt.data()[i]);
  j_shapedirs = ad::Tensor<T>(Shape{3 * kNumJoints, B});
  for (int k = 0; k < 3; ++k) {
    // shapedirs[:, k, :] as a [V, B] matrix with row stride 3B.
    Eigen::Map<const RowMat<double>, 0, Eigen::OuterStride<>> Sk(d.shapedirs.data() + k * B, V, B,
                                                                 Eigen::OuterStride<>(3 * B));
    const RowMat<double> js = Jr * Sk;  // [24, B]
    for (Index j = 0; j < kNumJoints; ++j)
      for (Index b = 0; b < B; ++b) j_shapedirs[(j * 3 + k) * B + b] = T(js(j, b));
  }
  weights = d.weights.template cast<T>();
  parents = d.parents;
  faces = d.faces;
  for (const auto& [name, r] : d.joint_regressors) joint_regressors[name] = r.template cast<T>();
}

template <class T>
BodyOutputs<T> body_forward(const BodyModel<T>& model, const BodyInputs<T>& in) {
  const char* op = "body_forward";
  Tape<T>& tape = ad::one_tape(op, in.pose);
  if (in.pose.shape().rank() != 2 || (in.pose.shape()[1] != 72 && in.pose.shape()[1] != 144))
    ad::shape_error(op, "pose", "[P, 72] (axis-angle) or [P, 144] (6D)", in.pose.shape());
  const Index P = in.pose.shape()[0];
  Var<T> betas = in.betas;
  if (!betas.valid()) betas = tape.constant(tape.alloc_zero(Shape{P, model.num_betas}));
  if (betas.shape().rank() != 2 || betas.shape()[0] != P)
    ad::shape_error(op, "betas", "[" + std::to_string(P) + ", b]", betas.shape());
  Var<T> transl = in.transl;
  if (!transl.valid()) transl = tape.constant(tape.alloc_zero(Shape{P, 3}));

  BodyOutputs<T> out;
  out.rotations = in.pose.shape()[1] == 72 ? geom::axis_angle_to_matrix(ad::reshape(in.pose, Shape{P * kNumJoints, 3}))
                                           : geom::rot6d_to_matrix(ad::reshape(in.pose, Shape{P * kNumJoints, 6}));
  const Var<T> J = shaped_joints(betas, tape.constant(model.j_template), tape.constant(model.j_shapedirs));
  const Var<T> v_posed =
      blend_vertices(betas, out.rotations, tape.constant(model.v_template), tape.constant(model.blend_dirs));
  const Var<T> G = geom::forward_kinematics(out.rotations, J, std::span<const int>(model.parents), int(P));
  const Var<T> A = geom::skinning_transforms(G, J);
  const Var<T> verts = skin_vertices(v_posed, A, tape.constant(model.weights));
  const Var<T> joints =
      ad::reshape(ad::slice(ad::reshape(G, Shape{P * kNumJoints, 3, 4}), 2, 3, 4), Shape{P, 3 * kNumJoints});
  out.vertices = scale_translate(verts, in.scale, transl);
  out.joints = scale_translate(joints, in.scale, transl);
  for (const auto& [name, r] : model.joint_regressors)
    out.joint_sets[name] = regress_joints(out.vertices, tape.constant(r));
  return out;
}

PosedBody pose_body(const BodyModel<double>& model, const SmplParams& params) {
  if (params.pose.size() != 72 && params.pose.size() != 144)
    throw std::invalid_argument("pose_body: pose must have 72 (axis-angle) or 144 (6D) values, got " +
                                std::to_string(params.pose.size()));
  if (params.betas.size() > std::size_t(model.num_betas))
    throw std::invalid_argument("pose_body: " + std::to_string(params.betas.size()) +
                                " betas given but the model has " + std::to_string(model.num_betas));
  ad::Taped tape;
  auto guard = tape.no_grad();
  ad::Tensord pose(Shape{1, Index(params.pose.size())}, std::span<const double>(params.pose));
  ad::Tensord betas(Shape{1, Index(model.num_betas)});
  for (std::size_t i = 0; i < params.betas.size(); ++i) betas[Index(i)] = params.betas[i];
  ad::Tensord transl(Shape{1, 3}, std::span<const double>(params.transl)), scale(Shape{1, 1}, {params.scale});
  BodyInputs<double> in{tape.constant(pose), tape.constant(betas), tape.constant(transl), tape.constant(scale)};
  const BodyOutputs<double> o = body_forward(model, in);
  PosedBody body;
  body.vertices = ad::to_tensor(o.vertices.value());
  body.vertices.reshape(Shape{Index(model.num_vertices), 3});
  body.joints = ad::to_tensor(o.joints.value());
  body.joints.reshape(Shape{kNumJoints, 3});
  for (const auto& [name, v] : o.joint_sets) {
    ad::Tensord t = ad::to_tensor(v.value());
    t.reshape(Shape{t.numel() / 3, 3});
    body.joint_sets[name] = std::move(t);
  }
  return body;
}

#define MVHR_SMPL_INSTANTIATE(T)                                                              \
  template struct BodyModel<T>;                                                               \
  template Var<T> shaped_joints(const Var<T>&, const Var<T>&, const Var<T>&);                 \
  template Var<T> blend_vertices(const Var<T>&, const Var<T>&, const Var<T>&, const Var<T>&); \
  template Var<T> skin_vertices(const Var<T>&, const Var<T>&, const Var<T>&);                 \
  template Var<T> scale_translate(const Var<T>&, const Var<T>&, const Var<T>&);               \
  template Var<T> regress_joints(const Var<T>&, const Var<T>&);                               \
  template BodyOutputs<T> body_forward(const BodyModel<T>&, const BodyInputs<T>&);
MVHR_SMPL_INSTANTIATE(float)
MVHR_SMPL_INSTANTIATE(double)
#undef MVHR_SMPL_INSTANTIATE

}  // namespace mvhr::smpl
