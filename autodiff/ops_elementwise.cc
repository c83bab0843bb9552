#include "autodiff/ops_elementwise.h"

#include <cmath>
#include <cstring>

#include "autodiff/op_helpers.h"
#include "autodiff/parallel.h"

namespace mvhr::ad {

Shape broadcast_shape(const Shape& a, const Shape& b, const char* op) {
  const Index ra = a.rows(), ca = a.cols(), rb = b.rows(), cb = b.cols();
  const bool rows_ok = ra == rb || ra == 1 || rb == 1;
  const bool cols_ok = ca == cb || ca == 1 || cb == 1;
  if (!rows_ok || !cols_ok)
    throw std::invalid_argument(std::string(op) + ": shapes " + a.str() + " and " + b.str() +
                                " do not broadcast (each dimension of the 2-D views must match or be 1)");
  const Index r = ra == 1 ? rb : ra, c = ca == 1 ? cb : ca;  // a 0 against a 1 broadcasts to 0
  if (a.numel() == r * c) return a;
  if (b.numel() == r * c) return b;
  return Shape{r, c};
}

namespace {

// ---- binary ----------------------------------------------------------------------------------------------------
struct AddFn {
  template <class T>
  static T f(T a, T b) {
    return a + b;
  }
  template <class T>
  static T da(T, T, T) {
    return T(1);
  }
  template <class T>
  static T db(T, T, T) {
    return T(1);
  }
  static constexpr const char* name = "add";
};
struct SubFn {
  template <class T>
  static T f(T a, T b) {
    return a - b;
  }
  template <class T>
  static T da(T, T, T) {
    return T(1);
  }
  template <class T>
  static T db(T, T, T) {
    return T(-1);
  }
  static constexpr const char* name = "sub";
};
struct MulFn {
  template <class T>
  static T f(T a, T b) {
    return a * b;
  }
  template <class T>
  static T da(T, T b, T) {
    return b;
  }
  template <class T>
  static T db(T a, T, T) {
    return a;
  }
  static constexpr const char* name = "mul";
};
struct DivFn {
  template <class T>
  static T f(T a, T b) {
    return a / b;
  }
  template <class T>
  static T da(T, T b, T) {
    return T(1) / b;
  }
  template <class T>
  static T db(T, T b, T y) {
    return -y / b;
  }  // −a/b² = −y/b
  static constexpr const char* name = "div";
};

// Broadcast geometry of one operand inside the [R, C] output: element (r, c) is at r*rs + c*cs.
struct Bcast {
  Index rs, cs;
  static Bcast of(const Shape& s, Index R, Index C) {
    (void)R;
    return {s.rows() == 1 ? 0 : s.cols(), (s.cols() == 1 && C != 1) ? 0 : 1};
  }
};

template <class T, class Fn>
void binary_forward(const T* a, Bcast ba, const T* b, Bcast bb, T* y, Index R, Index C) {
  if (ba.rs == C && ba.cs == 1 && bb.rs == C && bb.cs == 1) {  // no broadcast: one flat loop
    parallel_for(R * C, 1, [=](Index s, Index e) {
      const T* __restrict pa = a;
      const T* __restrict pb = b;
      T* __restrict py = y;
      for (Index i = s; i < e; ++i) py[i] = Fn::f(pa[i], pb[i]);
    });
    return;
  }
  parallel_for(R, C, [&](Index r0, Index r1) {
    for (Index r = r0; r < r1; ++r) {
      const T* ar = a + r * ba.rs;
      const T* br = b + r * bb.rs;
      T* yr = y + r * C;
      if (ba.cs == 1 && bb.cs == 1) {
        for (Index c = 0; c < C; ++c) yr[c] = Fn::f(ar[c], br[c]);
      } else if (ba.cs == 1) {
        const T bv = br[0];
        for (Index c = 0; c < C; ++c) yr[c] = Fn::f(ar[c], bv);
      } else if (bb.cs == 1) {
        const T av = ar[0];
        for (Index c = 0; c < C; ++c) yr[c] = Fn::f(av, br[c]);
      } else {
        const T v = Fn::f(ar[0], br[0]);
        for (Index c = 0; c < C; ++c) yr[c] = v;
      }
    }
  });
}

// Adds Σ over broadcast positions of dy(r,c)·D(a(r,c), b(r,c), y(r,c)) into the operand gradient g.
template <class T, class D>
void reduce_into(Tape<T>& tape, GradSlot<T> g, const Shape& gs, Index R, Index C, D&& term) {
  const Index gr = gs.rows(), gc = gs.cols();
  const bool full_rows = gr == R && R != 1, full_cols = gc == C && C != 1;
  if (gr * gc == R * C) {  // same size: elementwise
    parallel_for(R, C, [&](Index r0, Index r1) {
      for (Index r = r0; r < r1; ++r)
        for (Index c = 0; c < C; ++c) {
          const T v = term(r, c);
          T& dst = g.ref[r * C + c];
          dst = g.fresh ? v : dst + v;
        }
    });
    return;
  }
  if (full_rows && !full_cols) {  // [R, 1]: sum each row
    parallel_for(R, C, [&](Index r0, Index r1) {
      for (Index r = r0; r < r1; ++r) {
        T s = T(0);
        for (Index c = 0; c < C; ++c) s += term(r, c);
        g.ref[r] = g.fresh ? s : g.ref[r] + s;
      }
    });
    return;
  }
  // [1, C] or [1]: sum over rows (and columns) in fixed row blocks, then the blocks in order.
  const Index width = full_cols ? C : 1;
  const Index nb = std::max<Index>(1, std::min(reduction_blocks(R * C), R));
  const Index block = (R + nb - 1) / nb;
  TensorRef<T> parts = tape.alloc(Shape{nb, width});
  parallel_for(nb, block * C, [&](Index b0, Index b1) {
    for (Index b = b0; b < b1; ++b) {
      T* p = parts.data() + b * width;
      for (Index k = 0; k < width; ++k) p[k] = T(0);
      const Index r1 = std::min(R, (b + 1) * block);
      for (Index r = b * block; r < r1; ++r)
        for (Index c = 0; c < C; ++c) p[full_cols ? c : 0] += term(r, c);
    }
  });
  for (Index k = 0; k < width; ++k) {
    T s = T(0);
    for (Index b = 0; b < nb; ++b) s += parts[b * width + k];
    g.ref[k] = g.fresh ? s : g.ref[k] + s;
  }
}

template <class T, class Fn>
class BinaryCtx final : public BackwardCtx<T> {
 public:
  BinaryCtx(int a, int b) : a_(a), b_(b) {}
  void backward(Tape<T>& tape, int out) override {
    const TensorRef<T> y = tape.value(out), dy = tape.grad(out);
    const TensorRef<T> a = tape.value(a_), b = tape.value(b_);
    const Index R = y.rows(), C = y.cols();
    const Bcast ba = Bcast::of(a.shape(), R, C), bb = Bcast::of(b.shape(), R, C);
    if (ba.rs == C && ba.cs == 1 && bb.rs == C && bb.cs == 1) {  // no broadcast: flat loops, as in forward
      if (GradSlot<T> ga = tape.grad_slot(a_))
        flat_grad(ga, a, b, y, dy, [](T av, T bv, T yv) { return Fn::da(av, bv, yv); });
      if (GradSlot<T> gb = tape.grad_slot(b_))
        flat_grad(gb, a, b, y, dy, [](T av, T bv, T yv) { return Fn::db(av, bv, yv); });
      return;
    }
    auto at = [&](const TensorRef<T>& t, Bcast bc, Index r, Index c) { return t[r * bc.rs + c * bc.cs]; };
    if (GradSlot<T> ga = tape.grad_slot(a_)) {
      reduce_into(tape, ga, a.shape(), R, C, [&](Index r, Index c) {
        return dy[r * C + c] * Fn::da(at(a, ba, r, c), at(b, bb, r, c), y[r * C + c]);
      });
    }
    if (GradSlot<T> gb = tape.grad_slot(b_)) {
      reduce_into(tape, gb, b.shape(), R, C, [&](Index r, Index c) {
        return dy[r * C + c] * Fn::db(at(a, ba, r, c), at(b, bb, r, c), y[r * C + c]);
      });
    }
  }
  const char* name() const override { return Fn::name; }

 private:
  // g (+)= dy ⊙ d(a, b, y) elementwise over equal shapes.
  template <class D>
  static void flat_grad(GradSlot<T> g, const TensorRef<T>& a, const TensorRef<T>& b, const TensorRef<T>& y,
                        const TensorRef<T>& dy, D d) {
    const T* __restrict pa = a.data();
    const T* __restrict pb = b.data();
    const T* __restrict py = y.data();
    const T* __restrict pd = dy.data();
    T* __restrict pg = g.ref.data();
    const bool fresh = g.fresh;
    parallel_for(y.numel(), 1, [=](Index s, Index e) {
      if (fresh) {
        for (Index i = s; i < e; ++i) pg[i] = pd[i] * d(pa[i], pb[i], py[i]);
      } else {
        for (Index i = s; i < e; ++i) pg[i] += pd[i] * d(pa[i], pb[i], py[i]);
      }
    });
  }
  int a_, b_;
};

template <class T, class Fn>
Var<T> binary(const Var<T>& a, const Var<T>& b) {
  Tape<T>& tape = same_tape(Fn::name, a, b);
  const Shape out = broadcast_shape(a.shape(), b.shape(), Fn::name);
  TensorRef<T> y = tape.alloc(out);
  const Index R = out.rows(), C = out.cols();
  binary_forward<T, Fn>(a.value().data(), Bcast::of(a.shape(), R, C), b.value().data(), Bcast::of(b.shape(), R, C),
                        y.data(), R, C);
  return tape.template record<BinaryCtx<T, Fn>>(y, {&a, &b}, a.id(), b.id());
}

// ---- unary -----------------------------------------------------------------------------------------------------
// Each functor: f(x) and the derivative d(x, y) from the input x and the output y.
template <class T>
struct ReluFn {
  T f(T x) const { return x > T(0) ? x : T(0); }
  T d(T x, T) const { return x > T(0) ? T(1) : T(0); }
  static constexpr const char* name = "relu";
};
template <class T>
struct LeakyReluFn {
  T slope;
  T f(T x) const { return x > T(0) ? x : slope * x; }
  T d(T x, T) const { return x > T(0) ? T(1) : slope; }
  static constexpr const char* name = "leaky_relu";
};
template <class T>
struct SigmoidFn {
  T f(T x) const { return x >= T(0) ? T(1) / (T(1) + std::exp(-x)) : std::exp(x) / (T(1) + std::exp(x)); }
  T d(T, T y) const { return y * (T(1) - y); }
  static constexpr const char* name = "sigmoid";
};
template <class T>
struct TanhFn {
  T f(T x) const { return std::tanh(x); }
  T d(T, T y) const { return T(1) - y * y; }
  static constexpr const char* name = "tanh";
};
template <class T>
struct SoftplusFn {
  T beta, threshold;
  T f(T x) const { return x * beta > threshold ? x : std::log1p(std::exp(beta * x)) / beta; }
  T d(T x, T) const {
    if (x * beta > threshold) return T(1);
    const T z = beta * x;
    return z >= T(0) ? T(1) / (T(1) + std::exp(-z)) : std::exp(z) / (T(1) + std::exp(z));
  }
  static constexpr const char* name = "softplus";
};
template <class T>
struct ExpFn {
  T f(T x) const { return std::exp(x); }
  T d(T, T y) const { return y; }
  static constexpr const char* name = "exp";
};
template <class T>
struct LogFn {
  T f(T x) const { return std::log(x); }
  T d(T x, T) const { return T(1) / x; }
  static constexpr const char* name = "log";
};
template <class T>
struct SqrtFn {
  T f(T x) const { return std::sqrt(x); }
  T d(T, T y) const { return T(0.5) / y; }
  static constexpr const char* name = "sqrt";
};
template <class T>
struct PowFn {
  T p;
  T f(T x) const { return std::pow(x, p); }
  T d(T x, T) const { return p * std::pow(x, p - T(1)); }
  static constexpr const char* name = "pow";
};
template <class T>
struct SquareFn {
  T f(T x) const { return x * x; }
  T d(T x, T) const { return T(2) * x; }
  static constexpr const char* name = "square";
};
template <class T>
struct AbsFn {
  T f(T x) const { return std::abs(x); }
  T d(T x, T) const { return x > T(0) ? T(1) : (x < T(0) ? T(-1) : T(0)); }
  static constexpr const char* name = "abs";
};
template <class T>
struct ClampFn {
  T lo, hi;
  T f(T x) const { return x < lo ? lo : (x > hi ? hi : x); }
  T d(T x, T) const { return (x >= lo && x <= hi) ? T(1) : T(0); }
  static constexpr const char* name = "clamp";
};
template <class T>
struct AddScalarFn {
  T s;
  T f(T x) const { return x + s; }
  T d(T, T) const { return T(1); }
  static constexpr const char* name = "add_scalar";
};
template <class T>
struct MulScalarFn {
  T s;
  T f(T x) const { return s * x; }
  T d(T, T) const { return s; }
  static constexpr const char* name = "mul_scalar";
};

template <class T, class Fn>
class UnaryCtx final : public BackwardCtx<T> {
 public:
  UnaryCtx(int x, Fn fn) : x_(x), fn_(fn) {}
  void backward(Tape<T>& tape, int out) override {
    GradSlot<T> gx = tape.grad_slot(x_);
    if (!gx) return;
    const T* px = tape.value(x_).data();
    const T* py = tape.value(out).data();
    const T* pdy = tape.grad(out).data();
    T* pg = gx.ref.data();
    const Fn fn = fn_;
    const bool fresh = gx.fresh;
    parallel_for(gx.ref.numel(), 4, [=](Index s, Index e) {
      const T* __restrict x = px;  // restrict locals: no reloads through the closure, loops vectorise
      const T* __restrict y = py;
      const T* __restrict dy = pdy;
      T* __restrict g = pg;
      if (fresh) {
        for (Index i = s; i < e; ++i) g[i] = dy[i] * fn.d(x[i], y[i]);
      } else {
        for (Index i = s; i < e; ++i) g[i] += dy[i] * fn.d(x[i], y[i]);
      }
    });
  }
  const char* name() const override { return Fn::name; }

 private:
  int x_;
  Fn fn_;
};

template <class T, class Fn>
Var<T> unary(const Var<T>& x, Fn fn) {
  Tape<T>& tape = one_tape(Fn::name, x);
  const TensorRef<T> xv = x.value();
  TensorRef<T> y = tape.alloc(xv.shape());
  const T* pxv = xv.data();
  T* pyv = y.data();
  parallel_for(xv.numel(), 4, [=](Index s, Index e) {
    const T* __restrict xp = pxv;
    T* __restrict yp = pyv;
    for (Index i = s; i < e; ++i) yp[i] = fn.f(xp[i]);
  });
  return tape.template record<UnaryCtx<T, Fn>>(y, {&x}, x.id(), fn);
}

}  // namespace

template <class T>
Var<T> add(const Var<T>& a, const Var<T>& b) {
  return binary<T, AddFn>(a, b);
}
template <class T>
Var<T> sub(const Var<T>& a, const Var<T>& b) {
  return binary<T, SubFn>(a, b);
}
template <class T>
Var<T> mul(const Var<T>& a, const Var<T>& b) {
  return binary<T, MulFn>(a, b);
}
template <class T>
Var<T> div(const Var<T>& a, const Var<T>& b) {
  return binary<T, DivFn>(a, b);
}
template <class T>
Var<T> add_scalar(const Var<T>& x, T s) {
  return unary(x, AddScalarFn<T>{s});
}
template <class T>
Var<T> mul_scalar(const Var<T>& x, T s) {
  return unary(x, MulScalarFn<T>{s});
}
template <class T>
Var<T> neg(const Var<T>& x) {
  return unary(x, MulScalarFn<T>{T(-1)});
}
template <class T>
Var<T> relu(const Var<T>& x) {
  return unary(x, ReluFn<T>{});
}
template <class T>
Var<T> leaky_relu(const Var<T>& x, T slope) {
  return unary(x, LeakyReluFn<T>{slope});
}
template <class T>
Var<T> sigmoid(const Var<T>& x) {
  return unary(x, SigmoidFn<T>{});
}
template <class T>
Var<T> tanh(const Var<T>& x) {
  return unary(x, TanhFn<T>{});
}
template <class T>
Var<T> softplus(const Var<T>& x, T beta, T threshold) {
  if (!(beta > T(0))) throw std::invalid_argument("softplus: beta must be > 0, got " + std::to_string(beta));
  return unary(x, SoftplusFn<T>{beta, threshold});
}
template <class T>
Var<T> exp(const Var<T>& x) {
  return unary(x, ExpFn<T>{});
}
template <class T>
Var<T> log(const Var<T>& x) {
  return unary(x, LogFn<T>{});
}
template <class T>
Var<T> sqrt(const Var<T>& x) {
  return unary(x, SqrtFn<T>{});
}
template <class T>
Var<T> pow(const Var<T>& x, T p) {
  return unary(x, PowFn<T>{p});
}
template <class T>
Var<T> square(const Var<T>& x) {
  return unary(x, SquareFn<T>{});
}
template <class T>
Var<T> abs(const Var<T>& x) {
  return unary(x, AbsFn<T>{});
}
template <class T>
Var<T> clamp(const Var<T>& x, T lo, T hi) {
  if (!(lo <= hi))
    throw std::invalid_argument("clamp: needs lo <= hi, got lo=" + std::to_string(lo) + " hi=" + std::to_string(hi));
  return unary(x, ClampFn<T>{lo, hi});
}
template <class T>
Var<T> detach(const Var<T>& x) {
  Tape<T>& tape = one_tape("detach", x);
  return tape.constant(x.value());
}

#define MVHR_INSTANTIATE(T)                          \
  template Var<T> add(const Var<T>&, const Var<T>&); \
  template Var<T> sub(const Var<T>&, const Var<T>&); \
  template Var<T> mul(const Var<T>&, const Var<T>&); \
  template Var<T> div(const Var<T>&, const Var<T>&); \
  template Var<T> add_scalar(const Var<T>&, T);      \
  template Var<T> mul_scalar(const Var<T>&, T);      \
  template Var<T> neg(const Var<T>&);                \
  template Var<T> relu(const Var<T>&);               \
  template Var<T> leaky_relu(const Var<T>&, T);      \
  template Var<T> sigmoid(const Var<T>&);            \
  template Var<T> tanh(const Var<T>&);               \
  template Var<T> softplus(const Var<T>&, T, T);     \
  template Var<T> exp(const Var<T>&);                \
  template Var<T> log(const Var<T>&);                \
  template Var<T> sqrt(const Var<T>&);               \
  template Var<T> pow(const Var<T>&, T);             \
  template Var<T> square(const Var<T>&);             \
  template Var<T> abs(const Var<T>&);                \
  template Var<T> clamp(const Var<T>&, T, T);        \
  template Var<T> detach(const Var<T>&);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::ad
