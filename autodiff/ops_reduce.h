// Reductions: sum / mean over everything or over one axis, with their VJPs (the gradient is broadcast back).
#pragma once

#include "autodiff/tape.h"

namespace mvhr::ad {

// Σ x → [1]; d/dx = 1
template <class T>
Var<T> sum(const Var<T>& x);
// Σ x / n → [1]; d/dx = 1/n
template <class T>
Var<T> mean(const Var<T>& x);
// Σ a ⊙ b over equal shapes → [1] (a weighted sum in one pass; its backward writes g·b and g·a once each)
template <class T>
Var<T> dot(const Var<T>& a, const Var<T>& b);
// Σ over `axis` (negative counts from the end). The axis is removed, or kept as 1 with keepdim; a rank-1 input
// reduces to [1]. d/dx = 1 broadcast along the axis.
template <class T>
Var<T> sum(const Var<T>& x, int axis, bool keepdim = false);
template <class T>
Var<T> mean(const Var<T>& x, int axis, bool keepdim = false);

}  // namespace mvhr::ad
