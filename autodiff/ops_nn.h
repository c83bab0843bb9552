// Neural-network ops: row normalisation, softmax, and the losses (cross-entropy, BCE, L1, MSE, Huber).
// Losses return the mean over elements (rows for cross-entropy) as [1].
#pragma once

#include <cstdint>
#include <span>

#include "autodiff/tape.h"

namespace mvhr::ad {

// y = x / max(‖x‖, eps) per row of [N, C] (as torch's F.normalize).
// d: dx = (dy − y (y·dy)) / ‖x‖ where ‖x‖ > eps, dy / eps otherwise.
template <class T>
Var<T> l2_normalize_rows(const Var<T>& x, T eps = T(1e-12));
// Softmax over each row; dx = y ⊙ (dy − Σ_c y_c dy_c).
template <class T>
Var<T> softmax_rows(const Var<T>& x);
// log-softmax over each row (max-subtracted); dx = dy − softmax ⊙ Σ_c dy_c.
template <class T>
Var<T> log_softmax_rows(const Var<T>& x);
// mean over rows with labels[i] ≥ 0 of −log softmax(logits_i)[labels_i]; logits [N, K], labels [N] in [−1, K).
// Rows labelled −1 are ignored. d logits_i = (softmax_i − onehot_i) / n_valid.
template <class T>
Var<T> cross_entropy(const Var<T>& logits, std::span<const std::int32_t> labels);
// mean of max(z,0) − z·t + log(1 + e^−|z|) (stable); dz = (σ(z) − t)/n, dt = −z/n.
template <class T>
Var<T> bce_with_logits(const Var<T>& logits, const Var<T>& targets);
// mean of −(t·log p + (1−t)·log(1−p)) with each log clamped at −100 (as torch); dp = (p − t)/(p(1−p))/n
// (with p clamped to [1e-12, 1 − 1e-12] in the derivative), dt = (log(1−p) − log p)/n.
template <class T>
Var<T> bce(const Var<T>& probs, const Var<T>& targets);
// mean |a − b|; d/da = sign(a − b)/n.
template <class T>
Var<T> l1_loss(const Var<T>& a, const Var<T>& b);
// mean (a − b)²; d/da = 2(a − b)/n.
template <class T>
Var<T> mse_loss(const Var<T>& a, const Var<T>& b);
// mean of ½r² for |r| ≤ δ, δ(|r| − ½δ) otherwise, r = a − b; d/da = clamp(r, −δ, δ)/n.
template <class T>
Var<T> huber_loss(const Var<T>& a, const Var<T>& b, T delta = T(1));

}  // namespace mvhr::ad
