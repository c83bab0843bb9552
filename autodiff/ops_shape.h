// Shape and indexing ops: reshape, transpose, concat, slice, gather rows, segment sum/mean.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "autodiff/tape.h"

namespace mvhr::ad {

// Same data, new shape with the same element count; d/dx = reshape back.
template <class T>
Var<T> reshape(const Var<T>& x, const Shape& shape);
// [M, N] → [N, M]; d/dx = transpose of dy.
template <class T>
Var<T> transpose(const Var<T>& x);
// Concatenation along `axis` (negative from the end); all other dimensions must agree. d/dxk = slice of dy.
template <class T>
Var<T> concat(std::span<const Var<T>> xs, int axis);
template <class T>
Var<T> concat(std::initializer_list<Var<T>> xs, int axis) {
  return concat(std::span<const Var<T>>(xs.begin(), xs.size()), axis);
}
// Elements [start, end) along `axis`; d/dx = dy scattered into zeros.
template <class T>
Var<T> slice(const Var<T>& x, int axis, Index start, Index end);
// out[i] = x[idx[i]] for rows of the 2-D view: x [N, C], idx [M] in [0, N) → [M, C]; dx[idx[i]] += dy[i].
template <class T>
Var<T> gather_rows(const Var<T>& x, std::span<const std::int32_t> idx);
// out[k] = Σ_{i: labels[i] = k} x[i]: x [N, C], labels [N] in [0, K) or −1 (ignored) → [K, C]; dx[i] = dy[labels[i]].
template <class T>
Var<T> segment_sum(const Var<T>& x, std::span<const std::int32_t> labels, Index num_segments);
// out[k] = segment_sum[k] / count_k (0 for an empty segment); dx[i] = dy[labels[i]] / count.
template <class T>
Var<T> segment_mean(const Var<T>& x, std::span<const std::int32_t> labels, Index num_segments);

}  // namespace mvhr::ad
