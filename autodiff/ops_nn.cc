#include "autodiff/ops_nn.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "autodiff/op_helpers.h"
#include "autodiff/parallel.h"

namespace mvhr::ad {

namespace {

template <class T>
T stable_sigmoid(T z) {
  return z >= T(0) ? T(1) / (T(1) + std::exp(-z)) : std::exp(z) / (T(1) + std::exp(z));
}

template <class T>
void require_2d(const char* op, const char* what, const Shape& s) {
  if (s.rank() != 2) shape_error(op, what, "[N, C]", s);
}

// ---- l2 normalise -----------------------------------------------------------------------------------------------
template <class T>
class L2NormCtx final : public BackwardCtx<T> {
 public:
  L2NormCtx(int x, TensorRef<T> norms, T eps) : x_(x), norms_(norms), eps_(eps) {}
  // dx = (dy − y (y·dy)) / ‖x‖ for ‖x‖ > eps; dx = dy / eps otherwise (the denominator is the constant eps).
  void backward(Tape<T>& tape, int out) override {
    GradSlot<T> g = tape.grad_slot(x_);
    if (!g) return;
    const TensorRef<T> y = tape.value(out), dy = tape.grad(out);
    const Index N = y.rows(), C = y.cols();
    parallel_for(N, 3 * C, [&](Index r0, Index r1) {
      for (Index r = r0; r < r1; ++r) {
        const T* yr = y.data() + r * C;
        const T* dyr = dy.data() + r * C;
        T* gr = g.ref.data() + r * C;
        const T n = norms_[r];
        T dot = T(0);
        if (n > eps_)
          for (Index c = 0; c < C; ++c) dot += yr[c] * dyr[c];
        const T inv = T(1) / std::max(n, eps_);
        for (Index c = 0; c < C; ++c) {
          const T v = (dyr[c] - yr[c] * dot) * inv;
          gr[c] = g.fresh ? v : gr[c] + v;
        }
      }
    });
  }
  const char* name() const override { return "l2_normalize_rows"; }

 private:
  int x_;
  TensorRef<T> norms_;
  T eps_;
};

// ---- softmax / log-softmax --------------------------------------------------------------------------------------
template <class T>
class SoftmaxCtx final : public BackwardCtx<T> {
 public:
  SoftmaxCtx(int x, bool log) : x_(x), log_(log) {}
  void backward(Tape<T>& tape, int out) override {
    GradSlot<T> g = tape.grad_slot(x_);
    if (!g) return;
    const TensorRef<T> y = tape.value(out), dy = tape.grad(out);
    const Index N = y.rows(), C = y.cols();
    const bool lg = log_;
    parallel_for(N, 4 * C, [&](Index r0, Index r1) {
      for (Index r = r0; r < r1; ++r) {
        const T* yr = y.data() + r * C;
        const T* dyr = dy.data() + r * C;
        T* gr = g.ref.data() + r * C;
        T s = T(0);
        if (lg) {  // y = log softmax: dx = dy − softmax · Σ dy
          for (Index c = 0; c < C; ++c) s += dyr[c];
          for (Index c = 0; c < C; ++c) {
            const T v = dyr[c] - std::exp(yr[c]) * s;
            gr[c] = g.fresh ? v : gr[c] + v;
          }
        } else {  // y = softmax: dx = y ⊙ (dy − Σ y dy)
          for (Index c = 0; c < C; ++c) s += yr[c] * dyr[c];
          for (Index c = 0; c < C; ++c) {
            const T v = yr[c] * (dyr[c] - s);
            gr[c] = g.fresh ? v : gr[c] + v;
          }
        }
      }
    });
  }
  const char* name() const override { return log_ ? "log_softmax_rows" : "softmax_rows"; }

 private:
  int x_;
  bool log_;
};

template <class T>
Var<T> softmax_impl(const Var<T>& x, bool log, const char* op) {
  Tape<T>& tape = one_tape(op, x);
  require_2d<T>(op, "x", x.shape());
  const TensorRef<T> xv = x.value();
  const Index N = xv.rows(), C = xv.cols();
  TensorRef<T> y = tape.alloc(xv.shape());
  parallel_for(N, 4 * C, [&](Index r0, Index r1) {
    for (Index r = r0; r < r1; ++r) {
      const T* xr = xv.data() + r * C;
      T* yr = y.data() + r * C;
      T m = -std::numeric_limits<T>::infinity();
      for (Index c = 0; c < C; ++c) m = std::max(m, xr[c]);
      T s = T(0);
      for (Index c = 0; c < C; ++c) s += std::exp(xr[c] - m);
      if (log) {
        const T lse = m + std::log(s);
        for (Index c = 0; c < C; ++c) yr[c] = xr[c] - lse;
      } else {
        const T inv = T(1) / s;
        for (Index c = 0; c < C; ++c) yr[c] = std::exp(xr[c] - m) * inv;
      }
    }
  });
  return tape.template record<SoftmaxCtx<T>>(y, {&x}, x.id(), log);
}

// ---- cross-entropy --------------------------------------------------------------------------------------------
template <class T>
class CrossEntropyCtx final : public BackwardCtx<T> {
 public:
  CrossEntropyCtx(int z, std::span<const std::int32_t> labels, TensorRef<T> lse, T inv_n)
      : z_(z), labels_(labels), lse_(lse), inv_n_(inv_n) {}
  // d loss / dz_ic = (softmax_ic − 1[c = y_i]) / n_valid for valid rows, 0 for ignored rows.
  void backward(Tape<T>& tape, int out) override {
    GradSlot<T> g = tape.grad_slot(z_);
    if (!g) return;
    const TensorRef<T> z = tape.value(z_);
    const T scale = tape.grad(out)[0] * inv_n_;
    const Index N = z.rows(), C = z.cols();
    parallel_for(N, 2 * C, [&](Index r0, Index r1) {
      for (Index r = r0; r < r1; ++r) {
        const T* zr = z.data() + r * C;
        T* gr = g.ref.data() + r * C;
        const std::int32_t y = labels_[std::size_t(r)];
        if (y < 0) {
          if (g.fresh) std::fill_n(gr, C, T(0));
          continue;
        }
        const T lse = lse_[r];
        for (Index c = 0; c < C; ++c) {
          const T v = scale * (std::exp(zr[c] - lse) - (c == y ? T(1) : T(0)));
          gr[c] = g.fresh ? v : gr[c] + v;
        }
      }
    });
  }
  const char* name() const override { return "cross_entropy"; }

 private:
  int z_;
  std::span<const std::int32_t> labels_;
  TensorRef<T> lse_;
  T inv_n_;
};

// ---- elementwise pair losses --------------------------------------------------------------------------------------
// Each: value(a, b) per element and the partial derivatives da, db per element.
template <class T>
struct L1Fn {
  T value(T a, T b) const { return std::abs(a - b); }
  T da(T a, T b) const { return a > b ? T(1) : (a < b ? T(-1) : T(0)); }
  T db(T a, T b) const { return -da(a, b); }
  static constexpr const char* name = "l1_loss";
};
template <class T>
struct MseFn {
  T value(T a, T b) const { return (a - b) * (a - b); }
  T da(T a, T b) const { return T(2) * (a - b); }
  T db(T a, T b) const { return T(-2) * (a - b); }
  static constexpr const char* name = "mse_loss";
};
template <class T>
struct HuberFn {
  T delta;
  T value(T a, T b) const {
    const T r = std::abs(a - b);
    return r <= delta ? T(0.5) * r * r : delta * (r - T(0.5) * delta);
  }
  T da(T a, T b) const { return std::clamp(a - b, -delta, delta); }
  T db(T a, T b) const { return -da(a, b); }
  static constexpr const char* name = "huber_loss";
};
template <class T>
struct BceLogitsFn {  // a = logit z, b = target t
  T value(T z, T t) const { return std::max(z, T(0)) - z * t + std::log1p(std::exp(-std::abs(z))); }
  T da(T z, T t) const { return stable_sigmoid(z) - t; }
  T db(T z, T) const { return -z; }
  static constexpr const char* name = "bce_with_logits";
};
template <class T>
struct BceFn {  // a = probability p, b = target t; logs clamped at −100 as torch
  static T clog(T v) { return std::max(std::log(v), T(-100)); }
  T value(T p, T t) const { return -(t * clog(p) + (T(1) - t) * clog(T(1) - p)); }
  T da(T p, T t) const {
    const T pc = std::clamp(p, T(1e-12), T(1) - T(1e-12));
    return (p - t) / (pc * (T(1) - pc));
  }
  T db(T p, T) const { return clog(T(1) - p) - clog(p); }
  static constexpr const char* name = "bce";
};

template <class T, class Fn>
class PairLossCtx final : public BackwardCtx<T> {
 public:
  PairLossCtx(int a, int b, T inv_n, Fn fn) : a_(a), b_(b), inv_n_(inv_n), fn_(fn) {}
  void backward(Tape<T>& tape, int out) override {
    const T s = tape.grad(out)[0] * inv_n_;
    const T* pa = tape.value(a_).data();
    const T* pb = tape.value(b_).data();
    const Fn fn = fn_;
    // d/da when which = 0, d/db when which = 1; restrict locals so the loops vectorise.
    auto run = [=](GradSlot<T> gs, int which) {
      T* pg = gs.ref.data();
      const bool fresh = gs.fresh;
      parallel_for(gs.ref.numel(), 2, [=](Index i0, Index i1) {
        const T* __restrict a = pa;
        const T* __restrict b = pb;
        T* __restrict g = pg;
        for (Index i = i0; i < i1; ++i) {
          const T v = s * (which == 0 ? fn.da(a[i], b[i]) : fn.db(a[i], b[i]));
          g[i] = fresh ? v : g[i] + v;
        }
      });
    };
    if (GradSlot<T> ga = tape.grad_slot(a_)) run(ga, 0);
    if (GradSlot<T> gb = tape.grad_slot(b_)) run(gb, 1);
  }
  const char* name() const override { return Fn::name; }

 private:
  int a_, b_;
  T inv_n_;
  Fn fn_;
};

template <class T, class Fn>
Var<T> pair_loss(const Var<T>& a, const Var<T>& b, Fn fn) {
  Tape<T>& tape = same_tape(Fn::name, a, b);
  if (a.shape() != b.shape())
    throw std::invalid_argument(std::string(Fn::name) + ": inputs must have the same shape, got " + a.shape().str() +
                                " and " + b.shape().str());
  const Index n = a.shape().numel();
  if (n == 0) throw std::invalid_argument(std::string(Fn::name) + ": inputs are empty");
  const T* pa = a.value().data();
  const T* pb = b.value().data();
  const double s = parallel_sum<double>(n, [&](Index i0, Index i1) {
    double acc = 0;
    for (Index i = i0; i < i1; ++i) acc += double(fn.value(pa[i], pb[i]));
    return acc;
  });
  TensorRef<T> y = tape.alloc(Shape{1});
  y[0] = T(s / double(n));
  return tape.template record<PairLossCtx<T, Fn>>(y, {&a, &b}, a.id(), b.id(), T(1) / T(n), fn);
}

}  // namespace

template <class T>
Var<T> l2_normalize_rows(const Var<T>& x, T eps) {
  Tape<T>& tape = one_tape("l2_normalize_rows", x);
  require_2d<T>("l2_normalize_rows", "x", x.shape());
  const TensorRef<T> xv = x.value();
  const Index N = xv.rows(), C = xv.cols();
  TensorRef<T> y = tape.alloc(xv.shape());
  TensorRef<T> norms = tape.alloc(Shape{N});
  parallel_for(N, 2 * C, [&](Index r0, Index r1) {
    for (Index r = r0; r < r1; ++r) {
      const T* xr = xv.data() + r * C;
      T* yr = y.data() + r * C;
      T s = T(0);
      for (Index c = 0; c < C; ++c) s += xr[c] * xr[c];
      const T n = std::sqrt(s);
      norms[r] = n;
      const T inv = T(1) / std::max(n, eps);
      for (Index c = 0; c < C; ++c) yr[c] = xr[c] * inv;
    }
  });
  return tape.template record<L2NormCtx<T>>(y, {&x}, x.id(), norms, eps);
}

template <class T>
Var<T> softmax_rows(const Var<T>& x) {
  return softmax_impl(x, false, "softmax_rows");
}
template <class T>
Var<T> log_softmax_rows(const Var<T>& x) {
  return softmax_impl(x, true, "log_softmax_rows");
}

template <class T>
Var<T> cross_entropy(const Var<T>& logits, std::span<const std::int32_t> labels) {
  Tape<T>& tape = one_tape("cross_entropy", logits);
  require_2d<T>("cross_entropy", "logits", logits.shape());
  const TensorRef<T> z = logits.value();
  const Index N = z.rows(), C = z.cols();
  if (Index(labels.size()) != N)
    throw std::invalid_argument("cross_entropy: labels has " + std::to_string(labels.size()) + " entries, logits has " +
                                std::to_string(N) + " rows " + z.shape().str());
  Index valid = 0;
  for (std::size_t i = 0; i < labels.size(); ++i) {
    if (labels[i] < -1 || labels[i] >= C)
      throw std::invalid_argument("cross_entropy: labels[" + std::to_string(i) + "] = " + std::to_string(labels[i]) +
                                  " outside [-1, " + std::to_string(C) + ")");
    valid += labels[i] >= 0;
  }
  if (valid == 0) throw std::invalid_argument("cross_entropy: every label is -1 (ignored); the mean is undefined");
  TensorRef<T> lse = tape.alloc(Shape{N});
  const double total = parallel_sum<double>(N, [&](Index r0, Index r1) {
    double acc = 0;
    for (Index r = r0; r < r1; ++r) {
      const T* zr = z.data() + r * C;
      T m = -std::numeric_limits<T>::infinity();
      for (Index c = 0; c < C; ++c) m = std::max(m, zr[c]);
      T s = T(0);
      for (Index c = 0; c < C; ++c) s += std::exp(zr[c] - m);
      const T l = m + std::log(s);
      lse[r] = l;
      const std::int32_t y = labels[std::size_t(r)];
      if (y >= 0) acc += double(l - zr[y]);
    }
    return acc;
  });
  TensorRef<T> y = tape.alloc(Shape{1});
  y[0] = T(total / double(valid));
  return tape.template record<CrossEntropyCtx<T>>(y, {&logits}, logits.id(), tape.copy_indices(labels), lse,
                                                  T(1) / T(valid));
}

template <class T>
Var<T> bce_with_logits(const Var<T>& logits, const Var<T>& targets) {
  return pair_loss(logits, targets, BceLogitsFn<T>{});
}
template <class T>
Var<T> bce(const Var<T>& probs, const Var<T>& targets) {
  return pair_loss(probs, targets, BceFn<T>{});
}
template <class T>
Var<T> l1_loss(const Var<T>& a, const Var<T>& b) {
  return pair_loss(a, b, L1Fn<T>{});
}
template <class T>
Var<T> mse_loss(const Var<T>& a, const Var<T>& b) {
  return pair_loss(a, b, MseFn<T>{});
}
template <class T>
Var<T> huber_loss(const Var<T>& a, const Var<T>& b, T delta) {
  if (!(delta > T(0))) throw std::invalid_argument("huber_loss: delta must be > 0, got " + std::to_string(delta));
  return pair_loss(a, b, HuberFn<T>{delta});
}

#define MVHR_INSTANTIATE(T)                                                    \
  template Var<T> l2_normalize_rows(const Var<T>&, T);                         \
  template Var<T> softmax_rows(const Var<T>&);                                 \
  template Var<T> log_softmax_rows(const Var<T>&);                             \
  template Var<T> cross_entropy(const Var<T>&, std::span<const std::int32_t>); \
  template Var<T> bce_with_logits(const Var<T>&, const Var<T>&);               \
  template Var<T> bce(const Var<T>&, const Var<T>&);                           \
  template Var<T> l1_loss(const Var<T>&, const Var<T>&);                       \
  template Var<T> mse_loss(const Var<T>&, const Var<T>&);                      \
  template Var<T> huber_loss(const Var<T>&, const Var<T>&, T);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::ad
