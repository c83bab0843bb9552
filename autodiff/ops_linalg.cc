#include "autodiff/ops_linalg.h"

#include <cmath>
#include <stdexcept>

#include "autodiff/op_helpers.h"
#include "autodiff/parallel.h"

namespace mvhr::ad {

std::string to_string(Activation a) {
  switch (a) {
    case Activation::kNone:
      return "none";
    case Activation::kRelu:
      return "relu";
    case Activation::kLeakyRelu:
      return "leaky_relu";
    case Activation::kSigmoid:
      return "sigmoid";
    case Activation::kTanh:
      return "tanh";
  }
  return "?";
}

Activation activation_from_string(const std::string& s) {
  for (Activation a :
       {Activation::kNone, Activation::kRelu, Activation::kLeakyRelu, Activation::kSigmoid, Activation::kTanh})
    if (to_string(a) == s) return a;
  throw std::invalid_argument("activation must be one of none, relu, leaky_relu, sigmoid, tanh; got '" + s + "'");
}

namespace {

// g (=|+=) expr, honouring the slot's freshness.
template <class T, class Expr>
void write_grad(GradSlot<T>& g, const Expr& expr) {
  auto m = g.ref.mat();
  if (g.fresh)
    m.noalias() = expr;
  else
    m.noalias() += expr;
}

// ---- matmul -----------------------------------------------------------------------------------------------------
template <class T>
class MatmulCtx final : public BackwardCtx<T> {
 public:
  MatmulCtx(int a, int b, bool ta, bool tb) : a_(a), b_(b), ta_(ta), tb_(tb) {}
  void backward(Tape<T>& tape, int out) override {
    const auto dY = tape.grad(out).mat();
    const auto A = tape.value(a_).mat();
    const auto B = tape.value(b_).mat();
    if (GradSlot<T> ga = tape.grad_slot(a_)) {
      if (!ta_ && !tb_) write_grad(ga, dY * B.transpose());            // Y = AB:     dA = dY Bᵀ
      if (ta_ && !tb_) write_grad(ga, B * dY.transpose());             // Y = AᵀB:    dA = B dYᵀ
      if (!ta_ && tb_) write_grad(ga, dY * B);                         // Y = ABᵀ:    dA = dY B
      if (ta_ && tb_) write_grad(ga, B.transpose() * dY.transpose());  // Y = AᵀBᵀ: dA = Bᵀ dYᵀ
    }
    if (GradSlot<T> gb = tape.grad_slot(b_)) {
      if (!ta_ && !tb_) write_grad(gb, A.transpose() * dY);            // dB = Aᵀ dY
      if (ta_ && !tb_) write_grad(gb, A * dY);                         // dB = A dY
      if (!ta_ && tb_) write_grad(gb, dY.transpose() * A);             // dB = dYᵀ A
      if (ta_ && tb_) write_grad(gb, dY.transpose() * A.transpose());  // dB = dYᵀ Aᵀ
    }
  }
  const char* name() const override { return "matmul"; }

 private:
  int a_, b_;
  bool ta_, tb_;
};

// ---- linear -------------------------------------------------------------------------------------------------------
template <class T>
struct ActFn {
  Activation act;
  T slope;
  T f(T z) const {
    switch (act) {
      case Activation::kRelu:
        return z > T(0) ? z : T(0);
      case Activation::kLeakyRelu:
        return z > T(0) ? z : slope * z;
      case Activation::kSigmoid:
        return z >= T(0) ? T(1) / (T(1) + std::exp(-z)) : std::exp(z) / (T(1) + std::exp(z));
      case Activation::kTanh:
        return std::tanh(z);
      case Activation::kNone:
        break;
    }
    return z;
  }
  // act'(z) from the output y alone.
  T d(T y) const {
    switch (act) {
      case Activation::kRelu:
        return y > T(0) ? T(1) : T(0);
      case Activation::kLeakyRelu:
        return y > T(0) ? T(1) : slope;
      case Activation::kSigmoid:
        return y * (T(1) - y);
      case Activation::kTanh:
        return T(1) - y * y;
      case Activation::kNone:
        break;
    }
    return T(1);
  }
};

// y ← act(y + b) row by row (b may be null). Pointers are copied into __restrict locals inside each block so the
// compiler neither reloads them through the closure nor fears aliasing, and the loops vectorise.
template <class T, Activation A>
void bias_act(TensorRef<T> y, const T* pb_in, T slope) {
  const Index N = y.rows(), C = y.cols();
  T* py_in = y.data();
  parallel_for(N, C, [=](Index r0, Index r1) {
    const T* __restrict pb = pb_in;
    const ActFn<T> fn{A, slope};
    for (Index r = r0; r < r1; ++r) {
      T* __restrict row = py_in + r * C;
      if (pb)
        for (Index c = 0; c < C; ++c) row[c] += pb[c];
      if constexpr (A == Activation::kRelu) {
        for (Index c = 0; c < C; ++c) row[c] = std::max(row[c], T(0));
      } else if constexpr (A == Activation::kLeakyRelu) {
        for (Index c = 0; c < C; ++c) row[c] = row[c] > T(0) ? row[c] : slope * row[c];
      } else if constexpr (A != Activation::kNone) {
        for (Index c = 0; c < C; ++c) row[c] = fn.f(row[c]);
      }
    }
  });
}

// dz = dy ⊙ act'(y).
template <class T, Activation A>
void act_grad(TensorRef<T> y, TensorRef<T> dy, TensorRef<T> dz, T slope) {
  const T* py_in = y.data();
  const T* pdy_in = dy.data();
  T* pdz_in = dz.data();
  parallel_for(y.numel(), 2, [=](Index s, Index e) {
    const T* __restrict py = py_in;
    const T* __restrict pdy = pdy_in;
    T* __restrict pdz = pdz_in;
    if constexpr (A == Activation::kRelu) {
      for (Index i = s; i < e; ++i) pdz[i] = py[i] > T(0) ? pdy[i] : T(0);
    } else if constexpr (A == Activation::kLeakyRelu) {
      for (Index i = s; i < e; ++i) pdz[i] = py[i] > T(0) ? pdy[i] : slope * pdy[i];
    } else if constexpr (A == Activation::kSigmoid) {
      for (Index i = s; i < e; ++i) pdz[i] = pdy[i] * py[i] * (T(1) - py[i]);
    } else {
      for (Index i = s; i < e; ++i) pdz[i] = pdy[i] * (T(1) - py[i] * py[i]);
    }
  });
}

template <class T>
class LinearCtx final : public BackwardCtx<T> {
 public:
  LinearCtx(int x, int w, int b, ActFn<T> act) : x_(x), w_(w), b_(b), act_(act) {}
  void backward(Tape<T>& tape, int out) override {
    const TensorRef<T> y = tape.value(out), dy = tape.grad(out);
    const Index N = y.rows(), C = y.cols();
    // dz = dy ⊙ act'(y)
    TensorRef<T> dz = dy;
    if (act_.act != Activation::kNone) {
      dz = tape.alloc(y.shape());
      switch (act_.act) {
        case Activation::kRelu:
          act_grad<T, Activation::kRelu>(y, dy, dz, act_.slope);
          break;
        case Activation::kLeakyRelu:
          act_grad<T, Activation::kLeakyRelu>(y, dy, dz, act_.slope);
          break;
        case Activation::kSigmoid:
          act_grad<T, Activation::kSigmoid>(y, dy, dz, act_.slope);
          break;
        case Activation::kTanh:
          act_grad<T, Activation::kTanh>(y, dy, dz, act_.slope);
          break;
        case Activation::kNone:
          break;
      }
    }
    const auto dZ = dz.mat();
    const auto X = tape.value(x_).mat();
    const auto W = tape.value(w_).mat();
    if (GradSlot<T> gx = tape.grad_slot(x_)) write_grad(gx, dZ * W);              // dx = dz W
    if (GradSlot<T> gw = tape.grad_slot(w_)) write_grad(gw, dZ.transpose() * X);  // dW = dzᵀ x
    if (b_ >= 0) {
      if (GradSlot<T> gb = tape.grad_slot(b_)) {  // db = Σ_rows dz, in fixed row blocks
        const Index nb = std::max<Index>(1, std::min<Index>(reduction_blocks(N * C), N));
        const Index block = (N + nb - 1) / nb;
        TensorRef<T> parts = tape.alloc(Shape{nb, C});
        const T* pdz = dz.data();
        parallel_for(nb, block * C, [&](Index b0, Index b1) {
          for (Index bl = b0; bl < b1; ++bl) {
            T* p = parts.data() + bl * C;
            for (Index c = 0; c < C; ++c) p[c] = T(0);
            const Index r1 = std::min(N, (bl + 1) * block);
            for (Index r = bl * block; r < r1; ++r) {
              const T* row = pdz + r * C;
              for (Index c = 0; c < C; ++c) p[c] += row[c];
            }
          }
        });
        T* g = gb.ref.data();
        for (Index c = 0; c < C; ++c) {
          T s = T(0);
          for (Index bl = 0; bl < nb; ++bl) s += parts[bl * C + c];
          g[c] = gb.fresh ? s : g[c] + s;
        }
      }
    }
  }
  const char* name() const override { return "linear"; }

 private:
  int x_, w_, b_;
  ActFn<T> act_;
};

}  // namespace

template <class T>
Var<T> matmul(const Var<T>& a, const Var<T>& b, bool trans_a, bool trans_b) {
  Tape<T>& tape = same_tape("matmul", a, b);
  const Shape &sa = a.shape(), &sb = b.shape();
  if (sa.rank() != 2) shape_error("matmul", "a", "rank 2", sa);
  if (sb.rank() != 2) shape_error("matmul", "b", "rank 2", sb);
  const Index M = trans_a ? sa[1] : sa[0], K = trans_a ? sa[0] : sa[1];
  const Index Kb = trans_b ? sb[1] : sb[0], N = trans_b ? sb[0] : sb[1];
  if (K != Kb)
    throw std::invalid_argument("matmul: inner dimensions differ: op(a) is [" + std::to_string(M) + ", " +
                                std::to_string(K) + "], op(b) is [" + std::to_string(Kb) + ", " + std::to_string(N) +
                                "] (a " + sa.str() + (trans_a ? "ᵀ" : "") + ", b " + sb.str() + (trans_b ? "ᵀ" : "") +
                                ")");
  TensorRef<T> y = tape.alloc(Shape{M, N});
  auto Y = y.mat();
  const auto A = a.value().mat();
  const auto B = b.value().mat();
  if (!trans_a && !trans_b) Y.noalias() = A * B;
  if (trans_a && !trans_b) Y.noalias() = A.transpose() * B;
  if (!trans_a && trans_b) Y.noalias() = A * B.transpose();
  if (trans_a && trans_b) Y.noalias() = A.transpose() * B.transpose();
  return tape.template record<MatmulCtx<T>>(y, {&a, &b}, a.id(), b.id(), trans_a, trans_b);
}

template <class T>
Var<T> linear(const Var<T>& x, const Var<T>& w, const Var<T>& b, Activation act, T leaky_slope) {
  Tape<T>& tape = same_tape("linear", x, w);
  const Shape &sx = x.shape(), &sw = w.shape();
  if (sx.rank() != 2) shape_error("linear", "x", "[N, in]", sx);
  if (sw.rank() != 2) shape_error("linear", "weight", "[out, in]", sw);
  const Index N = sx[0], in = sx[1], out = sw[0];
  if (sw[1] != in) shape_error("linear", "weight", "[out, " + std::to_string(in) + "] to match x " + sx.str(), sw);
  if (act == Activation::kLeakyRelu && !(leaky_slope >= T(0)))
    throw std::invalid_argument(
        "linear: leaky_slope must be >= 0 (the backward pass reads the sign of the output), "
        "got " +
        std::to_string(leaky_slope));
  const bool has_bias = b.valid();
  if (has_bias) {
    same_tape("linear", x, b);
    if (b.shape().numel() != out || b.shape().rows() != 1)
      shape_error("linear", "bias", "[" + std::to_string(out) + "] or [1, " + std::to_string(out) + "]", b.shape());
  }
  TensorRef<T> y = tape.alloc(Shape{N, out});
  y.mat().noalias() = x.value().mat() * w.value().mat().transpose();
  const ActFn<T> fn{act, leaky_slope};
  const T* pb = has_bias ? b.value().data() : nullptr;
  if (has_bias || act != Activation::kNone) {
    switch (act) {  // the activation is a template argument so each inner loop vectorises
      case Activation::kNone:
        bias_act<T, Activation::kNone>(y, pb, leaky_slope);
        break;
      case Activation::kRelu:
        bias_act<T, Activation::kRelu>(y, pb, leaky_slope);
        break;
      case Activation::kLeakyRelu:
        bias_act<T, Activation::kLeakyRelu>(y, pb, leaky_slope);
        break;
      case Activation::kSigmoid:
        bias_act<T, Activation::kSigmoid>(y, pb, leaky_slope);
        break;
      case Activation::kTanh:
        bias_act<T, Activation::kTanh>(y, pb, leaky_slope);
        break;
    }
  }
  if (has_bias) return tape.template record<LinearCtx<T>>(y, {&x, &w, &b}, x.id(), w.id(), b.id(), fn);
  return tape.template record<LinearCtx<T>>(y, {&x, &w}, x.id(), w.id(), -1, fn);
}

#define MVHR_INSTANTIATE(T)                                         \
  template Var<T> matmul(const Var<T>&, const Var<T>&, bool, bool); \
  template Var<T> linear(const Var<T>&, const Var<T>&, const Var<T>&, Activation, T);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::ad
