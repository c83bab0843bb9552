#include "geom/kinematics.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>
#include <vector>

#include "autodiff/gradcheck.h"
#include "autodiff/ops_elementwise.h"
#include "autodiff/ops_reduce.h"
#include "geom/rotation.h"
#include "geom/testing.h"

namespace mvhr::geom {
namespace {

using ad::Shape;
using ad::Tensord;
using ad::Vard;

const std::vector<int> kSmallTree = {-1, 0, 1, 1, 0};  // B=2, J=5: a branch at joint 1
const std::vector<int> kSmpl(std::begin(kSmplParents), std::end(kSmplParents));

// Random local rotations (exact rotations, for the value tests) and joints.
Tensord random_rotations(int rows, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  Tensord R(Shape{rows, 9});
  for (int i = 0; i < rows; ++i) {
    const Eigen::Matrix3d r = testing::random_rotation(rng);
    for (int k = 0; k < 9; ++k) R[9 * i + k] = r(k / 3, k % 3);
  }
  return R;
}

// The obviously-correct reference: 4×4 homogeneous matrices, G_j = G_p · [R_j, J_j − J_p; 0, 1].
std::vector<Eigen::Matrix4d> reference_fk(const Tensord& R, const Tensord& J, const std::vector<int>& parents, int B) {
  const int n = int(parents.size());
  std::vector<Eigen::Matrix4d> G(std::size_t(B * n));
  for (int b = 0; b < B; ++b)
    for (int j = 0; j < n; ++j) {
      const int row = b * n + j, p = parents[std::size_t(j)];
      Eigen::Matrix4d local = Eigen::Matrix4d::Identity();
      for (int k = 0; k < 9; ++k) local(k / 3, k % 3) = R[9 * row + k];
      Eigen::Vector3d offset(J[3 * row], J[3 * row + 1], J[3 * row + 2]);
      if (p >= 0) offset -= Eigen::Vector3d(J[3 * (b * n + p)], J[3 * (b * n + p) + 1], J[3 * (b * n + p) + 2]);
      local.topRightCorner<3, 1>() = offset;
      G[std::size_t(row)] = p < 0 ? local : Eigen::Matrix4d(G[std::size_t(b * n + p)] * local);
    }
  return G;
}

void expect_fk_matches_reference(const std::vector<int>& parents, int B, std::uint64_t seed) {
  const int n = int(parents.size());
  const Tensord R = random_rotations(B * n, seed);
  const Tensord J = ad::random_tensor(Shape{B * n, 3}, seed + 1, -1, 1);
  ad::Taped tape;
  const Vard G = forward_kinematics(tape.constant(R), tape.constant(J), parents, B);
  const Vard A = skinning_transforms(G, tape.constant(J));
  ASSERT_EQ(G.shape(), (Shape{B * n, 12}));
  const auto ref = reference_fk(R, J, parents, B);
  for (int row = 0; row < B * n; ++row) {
    // smplx: A = G · [I, −J; 0, 1].
    Eigen::Matrix4d unrest = Eigen::Matrix4d::Identity();
    unrest.topRightCorner<3, 1>() = -Eigen::Vector3d(J[3 * row], J[3 * row + 1], J[3 * row + 2]);
    const Eigen::Matrix4d ref_A = ref[std::size_t(row)] * unrest;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) {
        EXPECT_NEAR(G.value()[12 * row + 4 * r + c], ref[std::size_t(row)](r, c), 1e-14) << row;
        EXPECT_NEAR(A.value()[12 * row + 4 * r + c], ref_A(r, c), 1e-14) << row;
      }
  }
}

TEST(ForwardKinematics, MatchesHomogeneousReferenceSmallTree) { expect_fk_matches_reference(kSmallTree, 2, 1); }
TEST(ForwardKinematics, MatchesHomogeneousReferenceSmpl) { expect_fk_matches_reference(kSmpl, 3, 2); }
TEST(ForwardKinematics, MatchesHomogeneousReferenceForest) { expect_fk_matches_reference({-1, 0, -1, 2, 1}, 2, 3); }
TEST(ForwardKinematics, MatchesHomogeneousReferenceLargeBatchParallel) { expect_fk_matches_reference(kSmpl, 64, 4); }

TEST(ForwardKinematics, RestPoseIsIdentity) {
  // Identity local rotations: every global transform is [I | J_j], every skinning transform is [I | 0].
  const int B = 2, n = 24;
  Tensord R(Shape{B * n, 9});
  for (int i = 0; i < B * n; ++i) R[9 * i] = R[9 * i + 4] = R[9 * i + 8] = 1;
  const Tensord J = ad::random_tensor(Shape{B * n, 3}, 5, -1, 1);
  ad::Taped tape;
  const Vard G = forward_kinematics(tape.constant(R), tape.constant(J), kSmpl, B);
  const Vard A = skinning_transforms(G, tape.constant(J));
  for (int i = 0; i < B * n; ++i)
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        EXPECT_EQ(G.value()[12 * i + 4 * r + c], r == c ? 1 : 0);
        EXPECT_EQ(A.value()[12 * i + 4 * r + c], r == c ? 1 : 0);
      }
      EXPECT_NEAR(G.value()[12 * i + 4 * r + 3], J[3 * i + r], 1e-15);
      EXPECT_NEAR(A.value()[12 * i + 4 * r + 3], 0, 1e-15);
    }
}

// FK and skinning are polynomial in their inputs (degree ≤ J in R), so they are checked on general (not
// orthonormal) matrices. Central differences of a polynomial have truncation error eps²·|f'''| ≈ 1e-12 and
// roundoff ~1e-16·|L|/eps ≈ 1e-9 for |L| ≈ 10; rtol 1e-6 / atol 1e-7 keep a wide margin and catch any wrong term.
ad::GradCheckOptions fk_options() {
  ad::GradCheckOptions o;
  o.rtol = 1e-6;
  o.atol = 1e-7;
  return o;
}

void check_fk_gradients(const std::vector<int>& parents, int B, std::uint64_t seed) {
  const int n = int(parents.size());
  // Rotations slightly perturbed off SO(3) so every entry of R matters independently.
  Tensord R = random_rotations(B * n, seed);
  const Tensord noise = ad::random_tensor(Shape{B * n, 9}, seed + 1, -0.1, 0.1);
  for (ad::Index i = 0; i < R.numel(); ++i) R[i] += noise[i];
  const Tensord J = ad::random_tensor(Shape{B * n, 3}, seed + 2, -1, 1);
  auto fk = ad::check_gradients(
      [&](ad::Taped&, std::span<const Vard> in) { return forward_kinematics(in[0], in[1], parents, B); }, {R, J},
      fk_options());
  EXPECT_TRUE(fk.ok) << fk.report;
  EXPECT_EQ(fk.checked, B * n * 12);
  const Tensord G = ad::random_tensor(Shape{B * n, 12}, seed + 3, -1, 1);
  auto skin = ad::check_gradients(
      [&](ad::Taped&, std::span<const Vard> in) { return skinning_transforms(in[0], in[1]); }, {G, J}, fk_options());
  EXPECT_TRUE(skin.ok) << skin.report;
  // Both ops chained, with the joints used by both (gradient accumulation into joints).
  auto chain = ad::check_gradients(
      [&](ad::Taped&, std::span<const Vard> in) {
        return skinning_transforms(forward_kinematics(in[0], in[1], parents, B), in[1]);
      },
      {R, J}, fk_options());
  EXPECT_TRUE(chain.ok) << chain.report;
}

TEST(ForwardKinematics, GradientsSmallTree) { check_fk_gradients(kSmallTree, 2, 10); }
TEST(ForwardKinematics, GradientsSmplTree) { check_fk_gradients(kSmpl, 1, 20); }
TEST(ForwardKinematics, GradientsForest) { check_fk_gradients({-1, 0, -1, 2, 2, 1}, 2, 30); }

TEST(ForwardKinematics, GradientOfTheBenchmarkPipeline) {
  // rot6d → FK → skinning, loss-like output (G and A together) on the SMPL tree, B = 1.
  const int n = 24;
  const Tensord x = ad::random_tensor(Shape{n, 6}, 40, -1, 1);
  const Tensord J = ad::random_tensor(Shape{n, 3}, 41, -1, 1);
  auto res = ad::check_gradients(
      [&](ad::Taped&, std::span<const Vard> in) {
        const Vard G = forward_kinematics(rot6d_to_matrix(in[0]), in[1], kSmpl, 1);
        return ad::add(G, skinning_transforms(G, in[1]));
      },
      {x, J}, fk_options());
  EXPECT_TRUE(res.ok) << res.report;
}

TEST(ForwardKinematics, FloatMatchesDouble) {
  const int B = 64, n = 24;
  const Tensord R = random_rotations(B * n, 50);
  const Tensord J = ad::random_tensor(Shape{B * n, 3}, 51, -1, 1);
  const ad::Tensorf Rf = R.cast<float>(), Jf = J.cast<float>();
  ad::Taped td;
  ad::Tapef tf;
  const Vard Rd = td.input(R), Jd = td.input(J);
  const ad::Varf Rv = tf.input(Rf), Jv = tf.input(Jf);
  const Vard Ad = skinning_transforms(forward_kinematics(Rd, Jd, kSmpl, B), Jd);
  const ad::Varf Af = skinning_transforms(forward_kinematics(Rv, Jv, kSmpl, B), Jv);
  for (ad::Index i = 0; i < Ad.value().numel(); ++i) EXPECT_NEAR(Af.value()[i], Ad.value()[i], 1e-5);
  td.backward(ad::sum(ad::square(Ad)));
  tf.backward(ad::sum(ad::square(Af)));
  // Float rounding in the reverse sweep scales with the largest partial sums (|dL/dR| near the root reaches
  // ~10³, built from up to 9 levels of O(1) products), not with each entry: small entries come from cancellation.
  // So the bound is relative to the largest gradient: the worst observed error is 1-2e-7 · max (float's 6e-8
  // times a small growth factor); 2e-6 · max leaves a 10× margin, plus 1e-5 relative.
  auto check = [](const ad::TensorRef<float>& f, const ad::TensorRef<double>& d) {
    double max_abs = 0;
    for (ad::Index i = 0; i < d.numel(); ++i) max_abs = std::max(max_abs, std::abs(d[i]));
    for (ad::Index i = 0; i < d.numel(); ++i) EXPECT_NEAR(f[i], d[i], 2e-6 * max_abs + 1e-5 * std::abs(d[i])) << i;
  };
  check(Rv.grad(), Rd.grad());
  check(Jv.grad(), Jd.grad());
}

TEST(ForwardKinematics, RejectsBadParentsAndShapes) {
  ad::Taped tape;
  const Tensord R(Shape{10, 9}), J(Shape{10, 3}), J9(Shape{9, 3});
  const Vard r = tape.constant(R), j = tape.constant(J);
  auto message = [&](auto f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  using ::testing::HasSubstr;
  EXPECT_THAT(message([&] {
                forward_kinematics(r, j, std::vector<int>{-1, 0, 3, 1, 0}, 2);
              }),
              HasSubstr("parents[2] = 3 must be in [-1, 2)"));
  EXPECT_THAT(message([&] {
                forward_kinematics(r, j, std::vector<int>{0, 0, 1, 1, 0}, 2);
              }),
              HasSubstr("parents[0] = 0"));
  EXPECT_THAT(message([&] {
                forward_kinematics(r, j, std::vector<int>{-1, 0, 1, 1, -2}, 2);
              }),
              HasSubstr("parents[4] = -2"));
  EXPECT_THAT(message([&] { forward_kinematics(r, j, kSmallTree, 3); }),
              HasSubstr("forward_kinematics: R must be [B*J, 9] with B*J = 15, got [10, 9]"));
  EXPECT_THAT(message([&] { forward_kinematics(r, tape.constant(J9), kSmallTree, 2); }),
              HasSubstr("joints must be [B*J, 3] with B*J = 10, got [9, 3]"));
  EXPECT_THAT(message([&] { forward_kinematics(r, j, kSmallTree, 0); }), HasSubstr("B must be >= 1"));
  EXPECT_THAT(message([&] { skinning_transforms(r, j); }), HasSubstr("skinning_transforms: G must be [M, 12]"));
}

}  // namespace
}  // namespace mvhr::geom
