#include "autodiff/ops_reduce.h"

#include <cstring>

#include "autodiff/op_helpers.h"
#include "autodiff/parallel.h"

namespace mvhr::ad {

namespace {

// ---- full reduction ------------------------------------------------------------------------------------------
template <class T>
class SumAllCtx final : public BackwardCtx<T> {
 public:
  SumAllCtx(int x, T scale) : x_(x), scale_(scale) {}
  // d(scale·Σx)/dx_i = scale
  void backward(Tape<T>& tape, int out) override {
    GradSlot<T> g = tape.grad_slot(x_);
    if (!g) return;
    const T v = tape.grad(out)[0] * scale_;
    T* p = g.ref.data();
    const bool fresh = g.fresh;
    parallel_for(g.ref.numel(), 1, [&](Index s, Index e) {
      if (fresh) {
        for (Index i = s; i < e; ++i) p[i] = v;
      } else {
        for (Index i = s; i < e; ++i) p[i] += v;
      }
    });
  }
  const char* name() const override { return "sum"; }

 private:
  int x_;
  T scale_;
};

template <class T>
Var<T> sum_all(const Var<T>& x, bool average, const char* op) {
  Tape<T>& tape = one_tape(op, x);
  const TensorRef<T> xv = x.value();
  const T* p = xv.data();
  const double s = parallel_sum<double>(xv.numel(), [&](Index b, Index e) {
    double acc = 0;
    for (Index i = b; i < e; ++i) acc += double(p[i]);
    return acc;
  });
  const T scale = average ? T(1) / T(std::max<Index>(xv.numel(), 1)) : T(1);
  TensorRef<T> y = tape.alloc(Shape{1});
  y[0] = T(s) * scale;
  return tape.template record<SumAllCtx<T>>(y, {&x}, x.id(), scale);
}

template <class T>
class DotCtx final : public BackwardCtx<T> {
 public:
  DotCtx(int a, int b) : a_(a), b_(b) {}
  // d(Σ a_i b_i)/da_i = b_i, /db_i = a_i
  void backward(Tape<T>& tape, int out) override {
    const T g = tape.grad(out)[0];
    scaled_into(tape.grad_slot(a_), tape.value(b_), g);
    scaled_into(tape.grad_slot(b_), tape.value(a_), g);
  }
  const char* name() const override { return "dot"; }

 private:
  static void scaled_into(GradSlot<T> slot, const TensorRef<T>& v, T g) {
    if (!slot) return;
    T* __restrict dst = slot.ref.data();
    const T* __restrict src = v.data();
    const bool fresh = slot.fresh;
    parallel_for(v.numel(), 1, [=](Index s, Index e) {
      if (fresh) {
        for (Index i = s; i < e; ++i) dst[i] = g * src[i];
      } else {
        for (Index i = s; i < e; ++i) dst[i] += g * src[i];
      }
    });
  }
  int a_, b_;
};

// ---- one axis ----------------------------------------------------------------------------------------------------
// x viewed as [outer, n, inner]; out [outer, inner].
struct AxisView {
  Index outer = 1, n = 1, inner = 1;
};

AxisView axis_view(const Shape& s, int axis) {
  AxisView v;
  for (int i = 0; i < axis; ++i) v.outer *= s[i];
  v.n = s[axis];
  for (int i = axis + 1; i < s.rank(); ++i) v.inner *= s[i];
  return v;
}

template <class T>
class SumAxisCtx final : public BackwardCtx<T> {
 public:
  SumAxisCtx(int x, AxisView v, T scale) : x_(x), v_(v), scale_(scale) {}
  // d out[o, i] / d x[o, k, i] = scale
  void backward(Tape<T>& tape, int out) override {
    TensorRef<T> g = tape.grad_acc(x_);
    if (g.empty()) return;
    const T* dy = tape.grad(out).data();
    T* gx = g.data();
    const AxisView v = v_;
    const T scale = scale_;
    parallel_for(v.outer * v.n, v.inner, [&](Index s, Index e) {
      for (Index ok = s; ok < e; ++ok) {
        const Index o = ok / v.n;
        T* dst = gx + ok * v.inner;
        const T* src = dy + o * v.inner;
        for (Index i = 0; i < v.inner; ++i) dst[i] += scale * src[i];
      }
    });
  }
  const char* name() const override { return "sum_axis"; }

 private:
  int x_;
  AxisView v_;
  T scale_;
};

template <class T>
Var<T> sum_axis(const Var<T>& x, int axis, bool keepdim, bool average, const char* op) {
  Tape<T>& tape = one_tape(op, x);
  const Shape& s = x.shape();
  const int a = axis < 0 ? axis + s.rank() : axis;
  if (a < 0 || a >= s.rank())
    throw std::invalid_argument(std::string(op) + ": axis " + std::to_string(axis) + " out of range for shape " +
                                s.str());
  const AxisView v = axis_view(s, a);
  Index dims[Shape::kMaxRank];
  int r = 0;
  for (int i = 0; i < s.rank(); ++i) {
    if (i != a)
      dims[r++] = s[i];
    else if (keepdim)
      dims[r++] = 1;
  }
  if (r == 0) dims[r++] = 1;
  TensorRef<T> y = tape.alloc(Shape(std::span<const Index>(dims, std::size_t(r))));
  const T scale = average ? T(1) / T(std::max<Index>(v.n, 1)) : T(1);
  const T* px = x.value().data();
  T* py = y.data();
  if (v.inner == 1) {
    parallel_for(v.outer, v.n, [&](Index s0, Index s1) {
      for (Index o = s0; o < s1; ++o) {
        const T* row = px + o * v.n;
        T acc = T(0);
        for (Index k = 0; k < v.n; ++k) acc += row[k];
        py[o] = acc * scale;
      }
    });
  } else {
    // Each output element is summed by one thread in k order: deterministic. Parallel over (outer, inner block).
    const Index iblk = 256, nib = (v.inner + iblk - 1) / iblk;
    parallel_for(v.outer * nib, v.n * iblk, [&](Index s0, Index s1) {
      for (Index job = s0; job < s1; ++job) {
        const Index o = job / nib, i0 = (job % nib) * iblk, i1 = std::min(v.inner, i0 + iblk);
        T* dst = py + o * v.inner;
        for (Index i = i0; i < i1; ++i) dst[i] = T(0);
        for (Index k = 0; k < v.n; ++k) {
          const T* src = px + (o * v.n + k) * v.inner;
          for (Index i = i0; i < i1; ++i) dst[i] += src[i];
        }
        for (Index i = i0; i < i1; ++i) dst[i] *= scale;
      }
    });
  }
  return tape.template record<SumAxisCtx<T>>(y, {&x}, x.id(), v, scale);
}

}  // namespace

template <class T>
Var<T> sum(const Var<T>& x) {
  return sum_all(x, false, "sum");
}
template <class T>
Var<T> mean(const Var<T>& x) {
  return sum_all(x, true, "mean");
}
template <class T>
Var<T> dot(const Var<T>& a, const Var<T>& b) {
  Tape<T>& tape = same_tape("dot", a, b);
  if (a.shape() != b.shape()) shape_error("dot", "b", a.shape().str() + " (the shape of a)", b.shape());
  const T* pa = a.value().data();
  const T* pb = b.value().data();
  const double s = parallel_sum<double>(a.shape().numel(), [&](Index i0, Index i1) {
    double acc = 0;
    for (Index i = i0; i < i1; ++i) acc += double(pa[i]) * double(pb[i]);
    return acc;
  });
  TensorRef<T> y = tape.alloc(Shape{1});
  y[0] = T(s);
  return tape.template record<DotCtx<T>>(y, {&a, &b}, a.id(), b.id());
}
template <class T>
Var<T> sum(const Var<T>& x, int axis, bool keepdim) {
  return sum_axis(x, axis, keepdim, false, "sum");
}
template <class T>
Var<T> mean(const Var<T>& x, int axis, bool keepdim) {
  return sum_axis(x, axis, keepdim, true, "mean");
}

#define MVHR_INSTANTIATE(T)                          \
  template Var<T> sum(const Var<T>&);                \
  template Var<T> mean(const Var<T>&);               \
  template Var<T> dot(const Var<T>&, const Var<T>&); \
  template Var<T> sum(const Var<T>&, int, bool);     \
  template Var<T> mean(const Var<T>&, int, bool);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::ad
