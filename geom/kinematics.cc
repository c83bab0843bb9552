#include "geom/kinematics.h"

#include <Eigen/Core>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>

#include "autodiff/op_helpers.h"
#include "autodiff/parallel.h"

namespace mvhr::geom {

using ad::Index;

namespace {

static_assert(sizeof(int) == sizeof(std::int32_t), "parents are stored as int32");

template <class T>
using Row4 = Eigen::Matrix<T, 1, 4>;  // one row of a row-major 3×4 transform

// Work per joint in scalar operations (for the parallel grain).
constexpr Index kFkCost = 60;
constexpr Index kFkBackwardCost = 120;
// Trees up to this many joints keep the backward accumulator on the stack.
constexpr Index kStackJoints = 64;

template <class T>
class FkCtx final : public ad::BackwardCtx<T> {
 public:
  FkCtx(int R, int joints, std::span<const std::int32_t> parents, int B)
      : R_(R), joints_(joints), parents_(parents), B_(B) {}

  void backward(ad::Tape<T>& tape, int out) override {
    ad::GradSlot<T> gR = tape.grad_slot(R_);
    ad::GradSlot<T> gJ = tape.grad_slot(joints_);
    if (!gR && !gJ) return;
    const Index J = Index(parents_.size());
    const T* Rl = tape.value(R_).data();
    const T* Jr = tape.value(joints_).data();
    const T* G = tape.value(out).data();
    const T* dG = tape.grad(out).data();
    // Children's contributions to dL/dG of each joint, per body: on the stack (L1-resident) for trees up to
    // kStackJoints joints, else in an arena buffer.
    T* heap_acc = J > kStackJoints ? tape.alloc(tape.shape(out)).data() : nullptr;
    const std::int32_t* par = parents_.data();
    ad::parallel_for(B_, J * kFkBackwardCost, [&](Index b0, Index b1) {
      alignas(64) T stack_acc[kStackJoints * 12];
      for (Index b = b0; b < b1; ++b) {
        const Index base = b * J;
        T* acc = heap_acc ? heap_acc + 12 * base : stack_acc;
        std::memset(static_cast<void*>(acc), 0, sizeof(T) * std::size_t(12 * J));
        if (gJ && gJ.fresh)
          std::memset(static_cast<void*>(gJ.ref.data() + 3 * base), 0, sizeof(T) * std::size_t(3 * J));
        for (Index j = J - 1; j >= 0; --j) {
          const Index row = base + j;
          const int p = par[j];
          // D_r = row r of dL/dG_j = [dR^G_j(r, :), dt^G_j(r)]: downstream gradient + children's contributions.
          const T* a = acc + 12 * j;
          const T* o = dG + 12 * row;
          const Row4<T> D0 = Eigen::Map<const Row4<T>>(o) + Eigen::Map<const Row4<T>>(a);
          const Row4<T> D1 = Eigen::Map<const Row4<T>>(o + 4) + Eigen::Map<const Row4<T>>(a + 4);
          const Row4<T> D2 = Eigen::Map<const Row4<T>>(o + 8) + Eigen::Map<const Row4<T>>(a + 8);
          // M_k = [dR_j(k, :), e_k] with dR_j = R^G_pᵀ dR^G_j and e = R^G_pᵀ dt^G_j (root: R^G_p = I, e = dt^G_j).
          Row4<T> M0, M1, M2;
          if (p < 0) {
            M0 = D0, M1 = D1, M2 = D2;  // dR_j = dR^G_j and dJ_j += dt^G_j: M_k = D_k
          } else {
            const Index prow = base + p;
            const T* gp = G + 12 * prow;
            const Row4<T> P0 = Eigen::Map<const Row4<T>>(gp), P1 = Eigen::Map<const Row4<T>>(gp + 4),
                          P2 = Eigen::Map<const Row4<T>>(gp + 8);
            M0 = P0[0] * D0 + P1[0] * D1 + P2[0] * D2;
            M1 = P0[1] * D0 + P1[1] * D1 + P2[1] * D2;
            M2 = P0[2] * D0 + P1[2] * D1 + P2[2] * D2;
            // Parent: dG_p(r, :) += Σ_c D_r[c]·C_c, C_c = column c of [R_j, d; 0, 1] (d = J_j − J_p).
            const T* r = Rl + 9 * row;
            const T* jj = Jr + 3 * row;
            const T* jp = Jr + 3 * prow;
            const Row4<T> C0(r[0], r[3], r[6], T(0)), C1(r[1], r[4], r[7], T(0)), C2(r[2], r[5], r[8], T(0));
            const Row4<T> C3(jj[0] - jp[0], jj[1] - jp[1], jj[2] - jp[2], T(1));
            T* ap = acc + 12 * p;
            Eigen::Map<Row4<T>> A0(ap), A1(ap + 4), A2(ap + 8);
            A0 += D0[0] * C0 + D0[1] * C1 + D0[2] * C2 + D0[3] * C3;
            A1 += D1[0] * C0 + D1[1] * C1 + D1[2] * C2 + D1[3] * C3;
            A2 += D2[0] * C0 + D2[1] * C1 + D2[2] * C2 + D2[3] * C3;
            if (gJ) {
              T* dp = gJ.ref.data() + 3 * prow;
              dp[0] -= M0[3], dp[1] -= M1[3], dp[2] -= M2[3];
            }
          }
          if (gJ) {
            T* dj = gJ.ref.data() + 3 * row;
            dj[0] += M0[3], dj[1] += M1[3], dj[2] += M2[3];
          }
          if (gR) {
            T* dr = gR.ref.data() + 9 * row;
            const Row4<T>* M[3] = {&M0, &M1, &M2};
            for (int k = 0; k < 3; ++k)
              for (int c = 0; c < 3; ++c) dr[3 * k + c] = gR.fresh ? (*M[k])[c] : dr[3 * k + c] + (*M[k])[c];
          }
        }
      }
    });
  }
  const char* name() const override { return "forward_kinematics"; }

 private:
  int R_, joints_;
  std::span<const std::int32_t> parents_;  // in the tape's arena
  int B_;
};

template <class T>
class SkinCtx final : public ad::BackwardCtx<T> {
 public:
  SkinCtx(int G, int joints) : G_(G), joints_(joints) {}

  void backward(ad::Tape<T>& tape, int out) override {
    ad::GradSlot<T> gG = tape.grad_slot(G_);
    ad::GradSlot<T> gJ = tape.grad_slot(joints_);
    if (!gG && !gJ) return;
    const T* G = tape.value(G_).data();
    const T* Jr = tape.value(joints_).data();
    const T* dA = tape.grad(out).data();
    // Per row r of the 3×4 transforms: A_r = G_r − (G_r[0:3]·J) e₃, so dG_r = dA_r − dA_r[3]·[J, 0] and
    // dJ −= Σ_r dA_r[3]·G_r[0:3].
    ad::parallel_for(tape.shape(out)[0], 40, [&](Index r0, Index r1) {
      for (Index i = r0; i < r1; ++i) {
        const T* da = dA + 12 * i;
        const T* jj = Jr + 3 * i;
        if (gG) {
          T* dg = gG.ref.data() + 12 * i;
          const Row4<T> j4(jj[0], jj[1], jj[2], T(0));
          for (int r = 0; r < 3; ++r) {
            const Row4<T> v = Eigen::Map<const Row4<T>>(da + 4 * r) - da[4 * r + 3] * j4;
            Eigen::Map<Row4<T>> d(dg + 4 * r);
            if (gG.fresh) {
              d = v;
            } else {
              d += v;
            }
          }
        }
        if (gJ) {
          const T* g = G + 12 * i;
          T e[3];
          for (int c = 0; c < 3; ++c) e[c] = -(da[3] * g[c] + da[7] * g[4 + c] + da[11] * g[8 + c]);
          T* dj = gJ.ref.data() + 3 * i;
          for (int c = 0; c < 3; ++c) dj[c] = gJ.fresh ? e[c] : dj[c] + e[c];
        }
      }
    });
  }

  const char* name() const override { return "skinning_transforms"; }

 private:
  int G_, joints_;
};

}  // namespace

template <class T>
ad::Var<T> forward_kinematics(const ad::Var<T>& R, const ad::Var<T>& joints, std::span<const int> parents, int B) {
  static constexpr const char* kOp = "forward_kinematics";
  ad::Tape<T>& tape = ad::same_tape(kOp, R, joints);
  const Index J = Index(parents.size());
  if (J < 1) throw std::invalid_argument("forward_kinematics: parents must not be empty");
  if (B < 1) throw std::invalid_argument("forward_kinematics: B must be >= 1, got " + std::to_string(B));
  for (Index j = 0; j < J; ++j) {
    const int p = parents[std::size_t(j)];
    if (p < -1 || p >= j)
      throw std::invalid_argument("forward_kinematics: parents[" + std::to_string(j) + "] = " + std::to_string(p) +
                                  " must be in [-1, " + std::to_string(j) + ") (root -1, parent before child)");
  }
  auto expected = [&](int cols) { return "[B*J, " + std::to_string(cols) + "] with B*J = " + std::to_string(B * J); };
  if (R.shape().rank() != 2 || R.shape()[0] != B * J || R.shape()[1] != 9)
    ad::shape_error(kOp, "R", expected(9), R.shape());
  if (joints.shape().rank() != 2 || joints.shape()[0] != B * J || joints.shape()[1] != 3)
    ad::shape_error(kOp, "joints", expected(3), joints.shape());

  ad::TensorRef<T> Gv = tape.alloc(ad::Shape{B * J, 12});
  const T* Rl = R.value().data();
  const T* Jr = joints.value().data();
  T* G = Gv.data();
  ad::parallel_for(B, J * kFkCost, [&](Index b0, Index b1) {
    for (Index b = b0; b < b1; ++b) {
      for (Index j = 0; j < J; ++j) {
        const int p = parents[std::size_t(j)];
        const Index row = b * J + j;
        const T* r = Rl + 9 * row;
        const T* jj = Jr + 3 * row;
        T* g = G + 12 * row;
        if (p < 0) {
          for (int k = 0; k < 3; ++k) {
            g[4 * k] = r[3 * k], g[4 * k + 1] = r[3 * k + 1], g[4 * k + 2] = r[3 * k + 2];
            g[4 * k + 3] = jj[k];
          }
          continue;
        }
        // Row r of G_j = Σ_k G_p(r, k)·L_k + G_p(r, 3)·e₃ with L_k = [R_j(k, :), d_k], d = J_j − J_p: four
        // broadcast multiply-adds of 4-vectors per row.
        const T* jp = Jr + 3 * (b * J + p);
        const Row4<T> L0(r[0], r[1], r[2], jj[0] - jp[0]);
        const Row4<T> L1(r[3], r[4], r[5], jj[1] - jp[1]);
        const Row4<T> L2(r[6], r[7], r[8], jj[2] - jp[2]);
        const T* gp = G + 12 * (b * J + p);
        const Row4<T> P0 = Eigen::Map<const Row4<T>>(gp), P1 = Eigen::Map<const Row4<T>>(gp + 4),
                      P2 = Eigen::Map<const Row4<T>>(gp + 8);
        const Row4<T> e3(T(0), T(0), T(0), T(1));
        Eigen::Map<Row4<T>> G0(g), G1(g + 4), G2(g + 8);
        G0 = P0[0] * L0 + P0[1] * L1 + P0[2] * L2 + P0[3] * e3;
        G1 = P1[0] * L0 + P1[1] * L1 + P1[2] * L2 + P1[3] * e3;
        G2 = P2[0] * L0 + P2[1] * L1 + P2[2] * L2 + P2[3] * e3;
      }
    }
  });
  // The parents are saved in the arena only when a backward context will be recorded.
  std::span<const std::int32_t> saved;
  if (tape.grad_enabled() && (R.requires_grad() || joints.requires_grad()))
    saved = tape.copy_indices(
        std::span<const std::int32_t>(reinterpret_cast<const std::int32_t*>(parents.data()), parents.size()));
  return tape.template record<FkCtx<T>>(Gv, {&R, &joints}, R.id(), joints.id(), saved, B);
}

template <class T>
ad::Var<T> skinning_transforms(const ad::Var<T>& G, const ad::Var<T>& joints) {
  static constexpr const char* kOp = "skinning_transforms";
  ad::Tape<T>& tape = ad::same_tape(kOp, G, joints);
  if (G.shape().rank() != 2 || G.shape()[1] != 12) ad::shape_error(kOp, "G", "[M, 12]", G.shape());
  const Index M = G.shape()[0];
  if (joints.shape().rank() != 2 || joints.shape()[0] != M || joints.shape()[1] != 3)
    ad::shape_error(kOp, "joints", "[M, 3] with M = " + std::to_string(M), joints.shape());
  ad::TensorRef<T> Av = tape.alloc(ad::Shape{M, 12});
  const T* g = G.value().data();
  const T* Jr = joints.value().data();
  T* A = Av.data();
  ad::parallel_for(M, 24, [&](Index r0, Index r1) {
    for (Index i = r0; i < r1; ++i) {
      const T* gi = g + 12 * i;
      const T* jj = Jr + 3 * i;
      T* a = A + 12 * i;
      for (int r = 0; r < 3; ++r) {
        const T* gr = gi + 4 * r;
        a[4 * r] = gr[0], a[4 * r + 1] = gr[1], a[4 * r + 2] = gr[2];
        a[4 * r + 3] = gr[3] - (gr[0] * jj[0] + gr[1] * jj[1] + gr[2] * jj[2]);
      }
    }
  });
  return tape.template record<SkinCtx<T>>(Av, {&G, &joints}, G.id(), joints.id());
}

#define MVHR_INSTANTIATE(T)                                                                                \
  template ad::Var<T> forward_kinematics(const ad::Var<T>&, const ad::Var<T>&, std::span<const int>, int); \
  template ad::Var<T> skinning_transforms(const ad::Var<T>&, const ad::Var<T>&);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::geom
