#include "autodiff/ops_shape.h"

#include <algorithm>
#include <cstring>
#include <limits>
#include <vector>

#include "autodiff/op_helpers.h"
#include "autodiff/parallel.h"

namespace mvhr::ad {

namespace {

int normalise_axis(int axis, int rank, const char* op, const Shape& s) {
  const int a = axis < 0 ? axis + rank : axis;
  if (a < 0 || a >= rank)
    throw std::invalid_argument(std::string(op) + ": axis " + std::to_string(axis) + " out of range for shape " +
                                s.str());
  return a;
}

// [outer, n, inner] around `axis`.
void split_axis(const Shape& s, int axis, Index& outer, Index& inner) {
  outer = 1;
  inner = 1;
  for (int i = 0; i < axis; ++i) outer *= s[i];
  for (int i = axis + 1; i < s.rank(); ++i) inner *= s[i];
}

template <class T>
void add_into(GradSlot<T>& g, const T* src, Index n) {
  T* dst = g.ref.data();
  if (g.fresh)
    std::copy_n(src, n, dst);
  else
    for (Index i = 0; i < n; ++i) dst[i] += src[i];
}

// ---- reshape ----------------------------------------------------------------------------------------------------
template <class T>
class ReshapeCtx final : public BackwardCtx<T> {
 public:
  explicit ReshapeCtx(int x) : x_(x) {}
  void backward(Tape<T>& tape, int out) override {  // dx = dy with the input's shape
    if (GradSlot<T> g = tape.grad_slot(x_)) add_into(g, tape.grad(out).data(), g.ref.numel());
  }
  const char* name() const override { return "reshape"; }

 private:
  int x_;
};

// ---- transpose -------------------------------------------------------------------------------------------------
template <class T>
class TransposeCtx final : public BackwardCtx<T> {
 public:
  explicit TransposeCtx(int x) : x_(x) {}
  void backward(Tape<T>& tape, int out) override {  // dx = dyᵀ
    GradSlot<T> g = tape.grad_slot(x_);
    if (!g) return;
    if (g.fresh)
      g.ref.mat().noalias() = tape.grad(out).mat().transpose();
    else
      g.ref.mat().noalias() += tape.grad(out).mat().transpose();
  }
  const char* name() const override { return "transpose"; }

 private:
  int x_;
};

// ---- concat / slice --------------------------------------------------------------------------------------------
// Copies block [outer, w_src] at column offset `src_off` of a [outer, W_src] array into [outer, W_dst] at `dst_off`.
template <class T>
void copy_cols(const T* src, Index W_src, Index src_off, T* dst, Index W_dst, Index dst_off, Index outer, Index w,
               bool add) {
  parallel_for(outer, w, [&](Index o0, Index o1) {
    for (Index o = o0; o < o1; ++o) {
      const T* s = src + o * W_src + src_off;
      T* d = dst + o * W_dst + dst_off;
      if (add)
        for (Index i = 0; i < w; ++i) d[i] += s[i];
      else
        std::copy_n(s, w, d);
    }
  });
}

template <class T>
class ConcatCtx final : public BackwardCtx<T> {
 public:
  // ids/widths: arena arrays of the inputs' ids and their widths (axis size × inner).
  ConcatCtx(std::span<const std::int32_t> ids, std::span<const std::int32_t> widths, Index outer, Index total)
      : ids_(ids), widths_(widths), outer_(outer), total_(total) {}
  void backward(Tape<T>& tape, int out) override {  // dx_k = the k-th block of dy
    const T* dy = tape.grad(out).data();
    Index off = 0;
    for (std::size_t k = 0; k < ids_.size(); ++k) {
      const Index w = widths_[k];
      if (GradSlot<T> g = tape.grad_slot(ids_[k])) copy_cols(dy, total_, off, g.ref.data(), w, 0, outer_, w, !g.fresh);
      off += w;
    }
  }
  const char* name() const override { return "concat"; }

 private:
  std::span<const std::int32_t> ids_, widths_;
  Index outer_, total_;
};

template <class T>
class SliceCtx final : public BackwardCtx<T> {
 public:
  SliceCtx(int x, Index outer, Index W, Index off, Index w) : x_(x), outer_(outer), W_(W), off_(off), w_(w) {}
  void backward(Tape<T>& tape, int out) override {  // dx = dy in the slice, 0 elsewhere
    TensorRef<T> g = tape.grad_acc(x_);
    if (g.empty()) return;
    copy_cols(tape.grad(out).data(), w_, 0, g.data(), W_, off_, outer_, w_, true);
  }
  const char* name() const override { return "slice"; }

 private:
  int x_;
  Index outer_, W_, off_, w_;
};

// ---- gather / segment ------------------------------------------------------------------------------------------
template <class T>
class GatherCtx final : public BackwardCtx<T> {
 public:
  GatherCtx(int x, std::span<const std::int32_t> idx) : x_(x), idx_(idx) {}
  void backward(Tape<T>& tape, int out) override {  // dx[idx[i]] += dy[i], in order i = 0.. (deterministic)
    TensorRef<T> g = tape.grad_acc(x_);
    if (g.empty()) return;
    const Index C = g.cols();
    const T* dy = tape.grad(out).data();
    for (std::size_t i = 0; i < idx_.size(); ++i) {
      T* d = g.data() + Index(idx_[i]) * C;
      const T* s = dy + Index(i) * C;
      for (Index c = 0; c < C; ++c) d[c] += s[c];
    }
  }
  const char* name() const override { return "gather_rows"; }

 private:
  int x_;
  std::span<const std::int32_t> idx_;
};

template <class T>
class SegmentCtx final : public BackwardCtx<T> {
 public:
  // inv_count: arena array [K] of 1 (sum) or 1/count (mean).
  SegmentCtx(int x, std::span<const std::int32_t> labels, TensorRef<T> inv_count, Index N, Index C)
      : x_(x), labels_(labels), inv_count_(inv_count), N_(N), C_(C) {}
  void backward(Tape<T>& tape, int out) override {  // dx[i] = dy[labels[i]] · inv_count[labels[i]]
    GradSlot<T> g = tape.grad_slot(x_);
    if (!g) return;
    const Index N = N_, C = C_;  // the forward's row view ([N] is N rows of 1)
    const T* dy = tape.grad(out).data();
    parallel_for(N, C, [&](Index r0, Index r1) {
      for (Index r = r0; r < r1; ++r) {
        T* d = g.ref.data() + r * C;
        const std::int32_t k = labels_[std::size_t(r)];
        if (k < 0) {
          if (g.fresh) std::fill_n(d, C, T(0));
          continue;
        }
        const T s = inv_count_[k];
        const T* src = dy + Index(k) * C;
        if (g.fresh)
          for (Index c = 0; c < C; ++c) d[c] = s * src[c];
        else
          for (Index c = 0; c < C; ++c) d[c] += s * src[c];
      }
    });
  }
  const char* name() const override { return "segment_sum"; }

 private:
  int x_;
  std::span<const std::int32_t> labels_;
  TensorRef<T> inv_count_;
  Index N_, C_;
};

template <class T>
Var<T> segment_reduce(const Var<T>& x, std::span<const std::int32_t> labels, Index K, bool average, const char* op) {
  Tape<T>& tape = one_tape(op, x);
  const Shape& s = x.shape();
  const Index N = s.rank() == 1 ? s[0] : s.rows(), C = s.rank() == 1 ? 1 : s.cols();
  if (Index(labels.size()) != N)
    throw std::invalid_argument(std::string(op) + ": labels has " + std::to_string(labels.size()) + " entries, x has " +
                                std::to_string(N) + " rows " + s.str());
  if (K <= 0) throw std::invalid_argument(std::string(op) + ": num_segments must be > 0, got " + std::to_string(K));
  for (std::size_t i = 0; i < labels.size(); ++i)
    if (labels[i] < -1 || labels[i] >= K)
      throw std::invalid_argument(std::string(op) + ": labels[" + std::to_string(i) +
                                  "] = " + std::to_string(labels[i]) + " outside [-1, " + std::to_string(K) + ")");
  Index dims[Shape::kMaxRank];
  dims[0] = K;
  for (int i = 1; i < s.rank(); ++i) dims[i] = s[i];
  TensorRef<T> y =
      tape.alloc_zero(s.rank() == 1 ? Shape{K} : Shape(std::span<const Index>(dims, std::size_t(s.rank()))));
  TensorRef<T> inv = tape.alloc_zero(Shape{K});
  const T* px = x.value().data();
  for (Index r = 0; r < N; ++r) {  // serial in row order: deterministic
    const std::int32_t k = labels[std::size_t(r)];
    if (k < 0) continue;
    inv[k] += T(1);
    T* d = y.data() + Index(k) * C;
    const T* src = px + r * C;
    for (Index c = 0; c < C; ++c) d[c] += src[c];
  }
  for (Index k = 0; k < K; ++k) {
    const T cnt = inv[k];
    inv[k] = average ? (cnt > T(0) ? T(1) / cnt : T(0)) : T(1);
    if (average && cnt > T(0))
      for (Index c = 0; c < C; ++c) y[k * C + c] *= inv[k];
  }
  return tape.template record<SegmentCtx<T>>(y, {&x}, x.id(), tape.copy_indices(labels), inv, N, C);
}

}  // namespace

template <class T>
Var<T> reshape(const Var<T>& x, const Shape& shape) {
  Tape<T>& tape = one_tape("reshape", x);
  if (shape.numel() != x.shape().numel())
    throw std::invalid_argument("reshape: cannot reshape " + x.shape().str() + " to " + shape.str() +
                                ": element counts differ");
  return tape.template record<ReshapeCtx<T>>(TensorRef<T>(x.value().data(), shape), {&x}, x.id());
}

template <class T>
Var<T> transpose(const Var<T>& x) {
  Tape<T>& tape = one_tape("transpose", x);
  if (x.shape().rank() != 2) shape_error("transpose", "x", "rank 2 [M, N]", x.shape());
  TensorRef<T> y = tape.alloc(Shape{x.shape()[1], x.shape()[0]});
  y.mat().noalias() = x.value().mat().transpose();
  return tape.template record<TransposeCtx<T>>(y, {&x}, x.id());
}

template <class T>
Var<T> concat(std::span<const Var<T>> xs, int axis) {
  if (xs.empty()) throw std::invalid_argument("concat: needs at least one input");
  Tape<T>& tape = one_tape("concat", xs[0]);
  const Shape& s0 = xs[0].shape();
  const int a = normalise_axis(axis, s0.rank(), "concat", s0);
  Index outer, inner;
  split_axis(s0, a, outer, inner);
  Index along = 0;
  std::int32_t ids_buf[64], widths_buf[64];
  std::vector<std::int32_t> ids_vec, widths_vec;  // only for > 64 inputs
  const bool small = xs.size() <= 64;
  if (!small) {
    ids_vec.resize(xs.size());
    widths_vec.resize(xs.size());
  }
  std::int32_t* ids = small ? ids_buf : ids_vec.data();
  std::int32_t* widths = small ? widths_buf : widths_vec.data();
  for (std::size_t k = 0; k < xs.size(); ++k) {
    one_tape("concat", xs[k]);
    if (xs[k].tape() != &tape) throw std::invalid_argument("concat: inputs come from different tapes");
    const Shape& s = xs[k].shape();
    bool ok = s.rank() == s0.rank();
    for (int i = 0; ok && i < s.rank(); ++i) ok = i == a || s[i] == s0[i];
    if (!ok)
      throw std::invalid_argument("concat: input " + std::to_string(k) + " has shape " + s.str() +
                                  ", which differs from input 0 " + s0.str() + " outside axis " + std::to_string(a));
    along += s[a];
    if (s[a] * inner > std::numeric_limits<std::int32_t>::max())
      throw std::invalid_argument("concat: input " + std::to_string(k) + " " + s.str() +
                                  " is too large (2^31 elements per row block)");
    ids[k] = xs[k].id();
    widths[k] = std::int32_t(s[a] * inner);
  }
  Index dims[Shape::kMaxRank];
  for (int i = 0; i < s0.rank(); ++i) dims[i] = i == a ? along : s0[i];
  TensorRef<T> y = tape.alloc(Shape(std::span<const Index>(dims, std::size_t(s0.rank()))));
  const Index total = along * inner;
  Index off = 0;
  for (std::size_t k = 0; k < xs.size(); ++k) {
    copy_cols(xs[k].value().data(), widths[k], 0, y.data(), total, off, outer, widths[k], false);
    off += widths[k];
  }
  auto ids_s = tape.copy_indices({ids, xs.size()});
  auto widths_s = tape.copy_indices({widths, xs.size()});
  return tape.template record_n<ConcatCtx<T>>(y, xs, ids_s, widths_s, outer, total);
}

template <class T>
Var<T> slice(const Var<T>& x, int axis, Index start, Index end) {
  Tape<T>& tape = one_tape("slice", x);
  const Shape& s = x.shape();
  const int a = normalise_axis(axis, s.rank(), "slice", s);
  if (start < 0 || end > s[a] || start >= end)
    throw std::invalid_argument("slice: range [" + std::to_string(start) + ", " + std::to_string(end) +
                                ") is empty or outside axis " + std::to_string(a) + " of shape " + s.str());
  Index outer, inner;
  split_axis(s, a, outer, inner);
  Index dims[Shape::kMaxRank];
  for (int i = 0; i < s.rank(); ++i) dims[i] = i == a ? end - start : s[i];
  TensorRef<T> y = tape.alloc(Shape(std::span<const Index>(dims, std::size_t(s.rank()))));
  const Index W = s[a] * inner, off = start * inner, w = (end - start) * inner;
  copy_cols(x.value().data(), W, off, y.data(), w, 0, outer, w, false);
  return tape.template record<SliceCtx<T>>(y, {&x}, x.id(), outer, W, off, w);
}

template <class T>
Var<T> gather_rows(const Var<T>& x, std::span<const std::int32_t> idx) {
  Tape<T>& tape = one_tape("gather_rows", x);
  const Shape& s = x.shape();
  if (s.rank() < 2) shape_error("gather_rows", "x", "[N, C] (rank >= 2)", s);
  const Index N = s[0], C = s.cols();
  for (std::size_t i = 0; i < idx.size(); ++i)
    if (idx[i] < 0 || idx[i] >= N)
      throw std::invalid_argument("gather_rows: idx[" + std::to_string(i) + "] = " + std::to_string(idx[i]) +
                                  " outside [0, " + std::to_string(N) + ")");
  if (idx.empty()) throw std::invalid_argument("gather_rows: idx is empty");
  Index dims[Shape::kMaxRank];
  dims[0] = Index(idx.size());
  for (int i = 1; i < s.rank(); ++i) dims[i] = s[i];
  TensorRef<T> y = tape.alloc(Shape(std::span<const Index>(dims, std::size_t(s.rank()))));
  const T* px = x.value().data();
  parallel_for(Index(idx.size()), C, [&](Index i0, Index i1) {
    for (Index i = i0; i < i1; ++i) std::copy_n(px + Index(idx[std::size_t(i)]) * C, C, y.data() + i * C);
  });
  return tape.template record<GatherCtx<T>>(y, {&x}, x.id(), tape.copy_indices(idx));
}

template <class T>
Var<T> segment_sum(const Var<T>& x, std::span<const std::int32_t> labels, Index num_segments) {
  return segment_reduce(x, labels, num_segments, false, "segment_sum");
}
template <class T>
Var<T> segment_mean(const Var<T>& x, std::span<const std::int32_t> labels, Index num_segments) {
  return segment_reduce(x, labels, num_segments, true, "segment_mean");
}

#define MVHR_INSTANTIATE(T)                                                         \
  template Var<T> reshape(const Var<T>&, const Shape&);                             \
  template Var<T> transpose(const Var<T>&);                                         \
  template Var<T> concat(std::span<const Var<T>>, int);                             \
  template Var<T> slice(const Var<T>&, int, Index, Index);                          \
  template Var<T> gather_rows(const Var<T>&, std::span<const std::int32_t>);        \
  template Var<T> segment_sum(const Var<T>&, std::span<const std::int32_t>, Index); \
  template Var<T> segment_mean(const Var<T>&, std::span<const std::int32_t>, Index);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::ad
