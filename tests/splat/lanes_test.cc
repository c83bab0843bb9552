// Parts wider than the target's registers (64 bytes without AVX-512) pass by value in the always-inlined helpers;
// the ABI note GCC emits for such signatures does not apply to them.
#pragma GCC diagnostic ignored "-Wpsabi"

#include "splat/lanes.h"

#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <random>

// Every operation of the lane vectors against a per-lane loop, in each layout: one part (the native width holds all
// 16 lanes), two, four and eight parts. The layouts are fixed by the template parameter, so each runs on any
// machine whatever it targets.

namespace mvhr::splat::lanes {
namespace {

template <class E, std::size_t B>
struct Layout {
  using Elem = E;
  static constexpr std::size_t kBytes = B;
};

template <class L>
class LanesTest : public ::testing::Test {};

using Layouts = ::testing::Types<Layout<float, 16>, Layout<float, 32>, Layout<float, 64>, Layout<double, 16>,
                                 Layout<double, 32>, Layout<double, 64>>;
TYPED_TEST_SUITE(LanesTest, Layouts);

constexpr int N = 16;

template <class E>
std::array<E, N> random_lanes(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  std::array<E, N> a{};
  for (E& x : a) x = E(u(rng));
  return a;
}

TYPED_TEST(LanesTest, LayoutIsWholeNativeParts) {
  using E = typename TypeParam::Elem;
  using V = Vec<E, N, TypeParam::kBytes>;
  EXPECT_EQ(sizeof(V), sizeof(E) * N);
  EXPECT_EQ(V::kPartLanes * V::kParts, N);
  EXPECT_EQ(sizeof(typename V::Part), std::min(TypeParam::kBytes, sizeof(E) * N));
  EXPECT_EQ(sizeof(MaskOf<V>), sizeof(V));
  EXPECT_EQ(MaskOf<V>::kParts, V::kParts);
}

TYPED_TEST(LanesTest, ArithmeticComparisonsAndSelectAgreeWithPerLaneLoops) {
  using E = typename TypeParam::Elem;
  using V = Vec<E, N, TypeParam::kBytes>;
  using M = MaskOf<V>;
  using I = IntOf<E>;
  std::mt19937 rng(7);
  for (int trial = 0; trial < 20; ++trial) {
    const auto a = random_lanes<E>(rng), b = random_lanes<E>(rng);
    const E s = a[3];
    const V va = load<V>(a.data()), vb = load<V>(b.data());
    const V sum = va + vb, diff = va - s, prod = s * vb, quot = va / vb, neg = -va;
    const M lt = va<vb, le = va <= s, gt = va> vb, ge = va >= vb, eq = va == s, ne = va != vb;
    const V sel = select(lt, va, vb);
    V acc = va;
    acc += vb;
    acc *= vb;
    for (int l = 0; l < N; ++l) {
      SCOPED_TRACE(l);
      EXPECT_EQ(va[l], a[l]);
      EXPECT_EQ(sum[l], a[l] + b[l]);
      EXPECT_EQ(diff[l], a[l] - s);
      EXPECT_EQ(prod[l], s * b[l]);
      EXPECT_EQ(quot[l], a[l] / b[l]);
      EXPECT_EQ(neg[l], -a[l]);
      EXPECT_EQ(lt[l], a[l] < b[l] ? I(-1) : I(0));
      EXPECT_EQ(le[l], a[l] <= s ? I(-1) : I(0));
      EXPECT_EQ(gt[l], a[l] > b[l] ? I(-1) : I(0));
      EXPECT_EQ(ge[l], a[l] >= b[l] ? I(-1) : I(0));
      EXPECT_EQ(eq[l], a[l] == s ? I(-1) : I(0));
      EXPECT_EQ(ne[l], a[l] != b[l] ? I(-1) : I(0));
      EXPECT_EQ(sel[l], a[l] < b[l] ? a[l] : b[l]);
      EXPECT_EQ(acc[l], (a[l] + b[l]) * b[l]);
    }
    // Masks: bitwise operations, counters (mask lanes are −1) and integer arithmetic.
    const M both = lt & ~eq, either = lt | gt;
    M count{};
    count -= lt;
    count -= ge;
    const M ramp = (iota<M>() & I(7)) + I(2);
    for (int l = 0; l < N; ++l) {
      EXPECT_EQ(both[l], (a[l] < b[l] && !(a[l] == s)) ? I(-1) : I(0));
      EXPECT_EQ(either[l], a[l] != b[l] ? I(-1) : I(0));
      EXPECT_EQ(count[l], I(a[l] < b[l]) + I(a[l] >= b[l]));
      EXPECT_EQ(ramp[l], I((l & 7) + 2));
    }
  }
}

TYPED_TEST(LanesTest, AnyIsSetWhenOneLaneIs) {
  using E = typename TypeParam::Elem;
  using V = Vec<E, N, TypeParam::kBytes>;
  using M = MaskOf<V>;
  EXPECT_FALSE(any(M{}));
  for (int l = 0; l < N; ++l) EXPECT_TRUE(any(iota<V>() == E(l))) << l;
  EXPECT_FALSE(any(iota<V>() == E(N)));
}

TYPED_TEST(LanesTest, HalvesSplitAndJoin) {
  using E = typename TypeParam::Elem;
  using V = Vec<E, N, TypeParam::kBytes>;
  std::mt19937 rng(3);
  const auto a = random_lanes<E>(rng);
  const V v = load<V>(a.data());
  const HalfOf<V> lo = lower(v), hi = upper(v);
  for (int l = 0; l < N / 2; ++l) {
    EXPECT_EQ(lo[l], a[std::size_t(l)]);
    EXPECT_EQ(hi[l], a[std::size_t(l + N / 2)]);
  }
  const V back = concat(hi, lo);
  for (int l = 0; l < N; ++l) EXPECT_EQ(back[l], a[std::size_t((l + N / 2) % N)]);
  E out[N];
  store(out, v);
  for (int l = 0; l < N; ++l) EXPECT_EQ(out[l], a[std::size_t(l)]);
}

TYPED_TEST(LanesTest, SumAddsInTheFixedPairwiseOrder) {
  using E = typename TypeParam::Elem;
  using V = Vec<E, N, TypeParam::kBytes>;
  std::mt19937 rng(11);
  for (int trial = 0; trial < 20; ++trial) {
    auto a = random_lanes<E>(rng);
    for (int l = 0; l < N; l += 3) a[std::size_t(l)] *= E(1e6);  // so that another order rounds differently
    std::array<E, N> r = a;
    for (int n = N / 2; n >= 1; n /= 2)
      for (int l = 0; l < n; ++l) r[std::size_t(l)] = r[std::size_t(l)] + r[std::size_t(l + n)];
    EXPECT_EQ(sum(load<V>(a.data())), r[0]);
  }
}

TYPED_TEST(LanesTest, TransposeTransposes) {
  using E = typename TypeParam::Elem;
  using V = Vec<E, N, TypeParam::kBytes>;
  V m[N];
  for (int r = 0; r < N; ++r) m[r] = iota<V>() + E(100 * r);
  transpose(m);
  for (int r = 0; r < N; ++r)
    for (int l = 0; l < N; ++l) EXPECT_EQ(m[r][l], E(100 * l + r)) << r << ", " << l;
}

}  // namespace
}  // namespace mvhr::splat::lanes
