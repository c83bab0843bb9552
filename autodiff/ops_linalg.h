// Matrix products: matmul with optional transposes and the fused linear layer x·Wᵀ + b (+ activation).
#pragma once

#include "autodiff/tape.h"

namespace mvhr::ad {

// op(a)·op(b) on 2-D tensors, op = transpose when the flag is set. a [M, K] (or [K, M] with trans_a),
// b [K, N] (or [N, K] with trans_b) → [M, N].
// Y = A·B: dA = dY·Bᵀ, dB = Aᵀ·dY (transposed accordingly).
template <class T>
Var<T> matmul(const Var<T>& a, const Var<T>& b, bool trans_a = false, bool trans_b = false);

enum class Activation : std::uint8_t { kNone, kRelu, kLeakyRelu, kSigmoid, kTanh };
std::string to_string(Activation a);
Activation activation_from_string(const std::string& s);  // none|relu|leaky_relu|sigmoid|tanh

// y = act(x·Wᵀ + b): x [N, in], W [out, in], b [out] or [1, out] (or an empty Var for no bias) → [N, out].
// Backward from the output alone: dz = dy ⊙ act'(y) (relu: 1[y > 0]; leaky: 1 or slope by sign of y;
// sigmoid: y(1−y); tanh: 1−y²), then dx = dz·W, dW = dzᵀ·x, db = Σ_rows dz.
template <class T>
Var<T> linear(const Var<T>& x, const Var<T>& w, const Var<T>& b, Activation act = Activation::kNone,
              T leaky_slope = T(0.01));

}  // namespace mvhr::ad
