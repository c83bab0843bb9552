// The custom-op example of docs/autodiff.md: an op defined outside autodiff/ with a hand-written VJP and a
// typed saved context, checked by the shared gradient checker (in double) and used in float.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

#include "autodiff/gradcheck.h"
#include "autodiff/op_helpers.h"
#include "autodiff/ops.h"

namespace example {

using namespace mvhr::ad;

// Squared distances between the rows of a [N, D] and b [M, D]: out [N, M], out_ij = ‖a_i − b_j‖².
// d out_ij / d a_i = 2 (a_i − b_j), d out_ij / d b_j = −2 (a_i − b_j).
template <class T>
class PairwiseSqDistCtx final : public BackwardCtx<T> {
 public:
  PairwiseSqDistCtx(int a, int b) : a_(a), b_(b) {}  // saved: only the input ids (values live on the tape)
  void backward(Tape<T>& tape, int out) override {
    const TensorRef<T> A = tape.value(a_), B = tape.value(b_), dY = tape.grad(out);
    const Index N = A.rows(), M = B.rows(), D = A.cols();
    TensorRef<T> dA = tape.grad_acc(a_);  // zeroed on first use, empty when a needs no gradient
    TensorRef<T> dB = tape.grad_acc(b_);
    for (Index i = 0; i < N; ++i)
      for (Index j = 0; j < M; ++j) {
        const T g = T(2) * dY[i * M + j];
        for (Index d = 0; d < D; ++d) {
          const T diff = A[i * D + d] - B[j * D + d];
          if (!dA.empty()) dA[i * D + d] += g * diff;  // VJPs accumulate
          if (!dB.empty()) dB[j * D + d] -= g * diff;
        }
      }
  }
  const char* name() const override { return "pairwise_sq_dist"; }

 private:
  int a_, b_;
};

// Public wrapper: checks shapes (clear message), computes the value in the tape's arena, records the context.
template <class T>
Var<T> pairwise_sq_dist(const Var<T>& a, const Var<T>& b) {
  Tape<T>& tape = same_tape("pairwise_sq_dist", a, b);
  if (a.shape().rank() != 2) shape_error("pairwise_sq_dist", "a", "[N, D]", a.shape());
  if (b.shape().rank() != 2 || b.shape()[1] != a.shape()[1])
    shape_error("pairwise_sq_dist", "b", "[M, " + std::to_string(a.shape()[1]) + "]", b.shape());
  const Index N = a.shape()[0], M = b.shape()[0], D = a.shape()[1];
  TensorRef<T> y = tape.alloc(Shape{N, M});
  const TensorRef<T> A = a.value(), B = b.value();
  for (Index i = 0; i < N; ++i)
    for (Index j = 0; j < M; ++j) {
      T s = T(0);
      for (Index d = 0; d < D; ++d) s += (A[i * D + d] - B[j * D + d]) * (A[i * D + d] - B[j * D + d]);
      y[i * M + j] = s;
    }
  return tape.template record<PairwiseSqDistCtx<T>>(y, {&a, &b}, a.id(), b.id());
}

TEST(CustomOp, GradientCheckPasses) {
  auto fn = [](Taped&, std::span<const Vard> x) { return pairwise_sq_dist(x[0], x[1]); };
  // Smooth polynomial op: central differences are exact up to round-off (~1e-10).
  GradCheckResult r = check_gradients(fn, {random_tensor(Shape{4, 3}, 1), random_tensor(Shape{5, 3}, 2)});
  EXPECT_TRUE(r.ok) << r.report;
}

TEST(CustomOp, ComposesWithBuiltInOpsInFloat) {
  Tapef tape;
  Tensorf a(Shape{2, 2}, {0, 0, 1, 1}), b(Shape{1, 2}, {1, 0});
  Varf va = tape.input(a), vb = tape.input(b);
  Varf loss = sum(sqrt(pairwise_sq_dist(va, vb) + 1e-12f));  // distances 1 and 1
  EXPECT_NEAR(loss.item(), 2.0f, 1e-6f);
  tape.backward(loss);
  EXPECT_NEAR(va.grad()[0], -1.0f, 1e-5f);  // d‖a0 − b‖/d a0 = (a0 − b)/‖·‖ = (−1, 0)
  EXPECT_THROW(pairwise_sq_dist(va, tape.constant_copy(Tensorf(Shape{1, 3}).ref())), std::invalid_argument);
}

}  // namespace example
