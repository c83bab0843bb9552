// Tape mechanics: leaves, parameter accumulation, grad mode, reset and buffer reuse, stale handles, determinism.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <omp.h>

#include <cstring>

#include "autodiff/gradcheck.h"
#include "autodiff/ops.h"

namespace mvhr::ad {
namespace {

TEST(Tape, ParameterUsedTwiceAccumulates) {
  Tapef tape;
  Parameter<float> p("w", Tensorf(Shape{2}, {1, 2}));
  Varf a = tape.param(p), b = tape.param(p);
  tape.backward(sum(a * b));  // d(Σ w²)/dw = 2w
  EXPECT_FLOAT_EQ(p.grad[0], 2);
  EXPECT_FLOAT_EQ(p.grad[1], 4);
  // A second step without zero_grad accumulates on top (as PyTorch); zero_grad clears.
  tape.reset();
  tape.backward(sum(tape.param(p)));
  EXPECT_FLOAT_EQ(p.grad[0], 3);
  p.zero_grad();
  EXPECT_FLOAT_EQ(p.grad[0], 0);
}

TEST(Tape, FrozenParameterGetsNoGradient) {
  Tapef tape;
  Parameter<float> p("w", Tensorf(Shape{2}, {1, 2}));
  Parameter<float> q("v", Tensorf(Shape{2}, {3, 4}));
  q.requires_grad = false;
  tape.backward(sum(tape.param(p) * tape.param(q)));
  EXPECT_FLOAT_EQ(p.grad[0], 3);
  EXPECT_FLOAT_EQ(q.grad[0], 0);
}

TEST(Tape, IntermediateGradientsAreReadable) {
  Taped tape;
  Tensord x0(Shape{3}, {1, 2, 3});
  Vard x = tape.input(x0);
  Vard y = x * 2.0;
  tape.backward(sum(square(y)));  // dL/dy = 2y = 4x
  EXPECT_DOUBLE_EQ(y.grad()[2], 12);
  EXPECT_DOUBLE_EQ(x.grad()[2], 24);
}

TEST(Tape, NoGradRecordsNoBackward) {
  Taped tape;
  Tensord x0(Shape{2}, {1, 2});
  Vard x = tape.input(x0);
  Vard y;
  {
    auto guard = tape.no_grad();
    y = x * 3.0;
  }
  EXPECT_FALSE(y.requires_grad());
  EXPECT_DOUBLE_EQ(y.value()[1], 6);
  Vard z = x * 3.0;
  EXPECT_TRUE(z.requires_grad());
}

TEST(Tape, StaleVarIsRejected) {
  Taped tape;
  Vard x = tape.constant_copy(Tensord(Shape{2}).ref());
  tape.reset();
  EXPECT_THROW(x.value(), std::invalid_argument);
  EXPECT_THROW(relu(x), std::invalid_argument);
}

TEST(Tape, VarsFromAnotherTapeAreRejected) {
  Taped t1, t2;
  Vard a = t1.constant_copy(Tensord(Shape{2}).ref());
  Vard b = t2.constant_copy(Tensord(Shape{2}).ref());
  EXPECT_THROW(add(a, b), std::invalid_argument);
}

TEST(Tape, BackwardNeedsAScalarAndRunsOnce) {
  Taped tape;
  Tensord x0(Shape{2}, {1, 2});
  Vard x = tape.input(x0);
  EXPECT_THROW(tape.backward(x * 2.0), std::invalid_argument);
  Vard l = sum(x);
  tape.backward(l);
  EXPECT_THROW(tape.backward(l), std::logic_error);
}

TEST(Tape, UnreachedInputHasZeroGradient) {
  Taped tape;
  Tensord a0(Shape{2}, {1, 2}), b0(Shape{2}, {3, 4});
  Vard a = tape.input(a0), b = tape.input(b0);
  Vard unused = b * 5.0;
  (void)unused;
  tape.backward(sum(a));
  EXPECT_DOUBLE_EQ(b.grad()[0], 0);
  EXPECT_DOUBLE_EQ(a.grad()[0], 1);
}

// A fixed graph replayed after reset() reuses the arena: no system allocation by the tape in steady state.
TEST(Tape, SteadyStateMakesNoArenaAllocation) {
  Tapef tape;
  Parameter<float> w("w", Tensorf(Shape{64, 32}));
  Parameter<float> b("b", Tensorf(Shape{64}));
  Tensorf x(Shape{1000, 32}), t(Shape{1000, 64});
  for (Index i = 0; i < x.numel(); ++i) x[i] = float(i % 7) * 0.1f;
  std::int64_t after_warmup = 0;
  for (int step = 0; step < 6; ++step) {
    tape.reset();
    Varf y = linear(tape.constant(x), tape.param(w), tape.param(b), Activation::kRelu);
    Varf loss = mse_loss(y, tape.constant(t)) + mean(y);
    tape.backward(loss);
    if (step == 2) after_warmup = tape.arena().system_allocations();
  }
  EXPECT_EQ(tape.arena().system_allocations(), after_warmup);
  EXPECT_LE(after_warmup, 3);
}

// Reductions and parallel loops give bit-identical results for any thread count (fixed partitions).
TEST(Tape, ResultsAreBitIdenticalAcrossThreadCounts) {
  const int saved = omp_get_max_threads();
  Tensorf x(Shape{300000, 4});
  for (Index i = 0; i < x.numel(); ++i) x[i] = float(std::sin(double(i)));
  auto run = [&](int threads, float* out_sum, float* out_grad) {
    omp_set_num_threads(threads);
    Tapef tape;
    Varf v = tape.input(x);
    Varf l = mean(sum(tanh(v) * v, 1)) + sum(mean(v, 0)) + sum(softplus(v));
    tape.backward(l);
    *out_sum = l.item();
    std::memcpy(out_grad, v.grad().data(), sizeof(float) * 16);
  };
  float s1, s2, g1[16], g2[16];
  run(1, &s1, g1);
  run(2, &s2, g2);
  omp_set_num_threads(saved);
  EXPECT_EQ(std::memcmp(&s1, &s2, sizeof(float)), 0);
  EXPECT_EQ(std::memcmp(g1, g2, sizeof(g1)), 0);
}

}  // namespace
}  // namespace mvhr::ad

namespace mvhr::ad {
namespace {

// GEMM blocking depends on the thread count, so matrix products are reproducible for a fixed count.
TEST(Tape, MatmulIsReproducibleForAFixedThreadCount) {
  Tensorf a(Shape{2000, 400}), b(Shape{300, 400});
  for (Index i = 0; i < a.numel(); ++i) a[i] = float(std::sin(0.37 * double(i)));
  for (Index i = 0; i < b.numel(); ++i) b[i] = float(std::cos(0.11 * double(i)));
  auto run = [&](Tensorf& out) {
    Tapef tape;
    Varf va = tape.input(a);
    Varf y = linear(va, tape.constant(b), Varf{}, Activation::kTanh);
    tape.backward(mean(y));
    out = to_tensor(va.grad());
  };
  Tensorf g1, g2;
  run(g1);
  run(g2);
  EXPECT_EQ(std::memcmp(g1.data(), g2.data(), sizeof(float) * std::size_t(g1.numel())), 0);
}

TEST(Tape, EmptyShapesAndEmptyVarsGiveErrorsNotCrashes) {
  EXPECT_EQ(Shape({0, 3}).cols(), 3);
  EXPECT_EQ(Shape({0, 3}).rows(), 0);
  EXPECT_THROW(Shape({Index(1) << 40, Index(1) << 40}), std::invalid_argument);
  Varf empty;
  EXPECT_THROW(empty.shape(), std::invalid_argument);
  EXPECT_THROW(empty.item(), std::invalid_argument);
  Tapef tape;
  Tensorf z(Shape{0}), one(Shape{1}, {2.f});
  EXPECT_EQ(add(tape.constant(z), tape.constant(one)).shape(), Shape{0});  // 0 against 1 broadcasts to 0
}

// Rank-1 inputs to the segment ops are N rows of one value (review finding: the backward used a [1, N] view).
TEST(Tape, SegmentSumOfRank1Input) {
  auto fn = [](Taped&, std::span<const Vard> x) {
    static const std::vector<std::int32_t> lab = {1, 0, 0, -1};
    return segment_mean(x[0], lab, 2) * 3.0;
  };
  GradCheckResult r = check_gradients(fn, {random_tensor(Shape{4}, 5)});
  EXPECT_TRUE(r.ok) << r.report;
}

}  // namespace
}  // namespace mvhr::ad
