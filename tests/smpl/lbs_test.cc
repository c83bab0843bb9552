// LBS against a slow reference written plainly (loops, double, straight from the official arrays), invariants,
// 6D round trip, and the gradient checker on every op and on the whole model.
#include "smpl/lbs.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <omp.h>

#include <cmath>
#include <random>

#include "autodiff/gradcheck.h"
#include "autodiff/ops.h"
#include "geom/rotation.h"
#include "smpl/test_body.h"

namespace mvhr::smpl {
namespace {

using ad::Index;
using ad::Shape;
using ad::Taped;
using ad::Tensord;
using ad::Vard;

struct RefBody {
  std::vector<double> verts;   // [V*3]
  std::vector<double> joints;  // [72]
};

void mat3_mul(const double* a, const double* b, double* out) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) {
      double s = 0;
      for (int k = 0; k < 3; ++k) s += a[r * 3 + k] * b[k * 3 + c];
      out[r * 3 + c] = s;
    }
}

// smplx's batch_rodrigues, plainly.
void ref_rodrigues(const double* r, double* R) {
  double rr[3] = {r[0] + 1e-8, r[1] + 1e-8, r[2] + 1e-8};
  const double th = std::sqrt(rr[0] * rr[0] + rr[1] * rr[1] + rr[2] * rr[2]);
  const double k[3] = {r[0] / th, r[1] / th, r[2] / th};
  const double K[9] = {0, -k[2], k[1], k[2], 0, -k[0], -k[1], k[0], 0};
  double K2[9];
  mat3_mul(K, K, K2);
  for (int i = 0; i < 9; ++i) R[i] = (i % 4 == 0 ? 1.0 : 0.0) + std::sin(th) * K[i] + (1 - std::cos(th)) * K2[i];
}

// (to_rot6d below uses the accurate Rodrigues: smplx's is orthonormal only to O(1e-8).)
// Gram–Schmidt on [a1 | a2] = ([x0 x1 x2], [x3 x4 x5]) as columns.
void ref_rot6d(const double* x, double* R) {
  double b1[3], b2[3], b3[3];
  double n1 = std::sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
  for (int i = 0; i < 3; ++i) b1[i] = x[i] / n1;
  const double d = b1[0] * x[3] + b1[1] * x[4] + b1[2] * x[5];
  for (int i = 0; i < 3; ++i) b2[i] = x[3 + i] - d * b1[i];
  const double n2 = std::sqrt(b2[0] * b2[0] + b2[1] * b2[1] + b2[2] * b2[2]);
  for (int i = 0; i < 3; ++i) b2[i] /= n2;
  b3[0] = b1[1] * b2[2] - b1[2] * b2[1];
  b3[1] = b1[2] * b2[0] - b1[0] * b2[2];
  b3[2] = b1[0] * b2[1] - b1[1] * b2[0];
  for (int i = 0; i < 3; ++i) R[i * 3 + 0] = b1[i], R[i * 3 + 1] = b2[i], R[i * 3 + 2] = b3[i];
}

// smplx's lbs written out: v_shaped, J, rotations, pose feature, v_posed, chain, A, skinning, then s·x + t.
RefBody reference_lbs(const SmplModelData& m, const std::vector<double>& pose, const std::vector<double>& betas,
                      const double* transl, double scale, std::map<std::string, std::vector<double>>* sets = nullptr) {
  const int V = m.num_vertices(), B = m.num_betas();
  std::vector<double> vs(std::size_t(V) * 3);
  for (int v = 0; v < V; ++v)
    for (int k = 0; k < 3; ++k) {
      double s = m.v_template[v * 3 + k];
      for (std::size_t b = 0; b < betas.size(); ++b) s += m.shapedirs[(v * 3 + k) * B + Index(b)] * betas[b];
      vs[std::size_t(v * 3 + k)] = s;
    }
  double J[24][3] = {};
  for (int j = 0; j < 24; ++j)
    for (int k = 0; k < 3; ++k)
      for (int v = 0; v < V; ++v) J[j][k] += m.j_regressor[Index(j) * V + v] * vs[std::size_t(v * 3 + k)];
  double R[24][9];
  for (int j = 0; j < 24; ++j) {
    if (pose.size() == 72)
      ref_rodrigues(&pose[std::size_t(j * 3)], R[j]);
    else
      ref_rot6d(&pose[std::size_t(j * 6)], R[j]);
  }
  double feat[207];
  for (int j = 1; j < 24; ++j)
    for (int i = 0; i < 9; ++i) feat[(j - 1) * 9 + i] = R[j][i] - (i % 4 == 0 ? 1.0 : 0.0);
  std::vector<double> vp = vs;
  for (int v = 0; v < V; ++v)
    for (int k = 0; k < 3; ++k)
      for (int p = 0; p < 207; ++p) vp[std::size_t(v * 3 + k)] += m.posedirs[(Index(v) * 3 + k) * 207 + p] * feat[p];
  double GR[24][9], Gt[24][3];
  for (int j = 0; j < 24; ++j) {
    const int p = m.parents[std::size_t(j)];
    if (p < 0) {
      std::copy(R[j], R[j] + 9, GR[j]);
      for (int k = 0; k < 3; ++k) Gt[j][k] = J[j][k];
    } else {
      mat3_mul(GR[p], R[j], GR[j]);
      for (int r = 0; r < 3; ++r) {
        Gt[j][r] = Gt[p][r];
        for (int c = 0; c < 3; ++c) Gt[j][r] += GR[p][r * 3 + c] * (J[j][c] - J[p][c]);
      }
    }
  }
  double At[24][3];
  for (int j = 0; j < 24; ++j)
    for (int r = 0; r < 3; ++r) {
      At[j][r] = Gt[j][r];
      for (int c = 0; c < 3; ++c) At[j][r] -= GR[j][r * 3 + c] * J[j][c];
    }
  RefBody out;
  out.verts.resize(std::size_t(V) * 3);
  for (int v = 0; v < V; ++v) {
    double T[12] = {};
    for (int j = 0; j < 24; ++j) {
      const double w = m.weights[Index(v) * 24 + j];
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) T[r * 4 + c] += w * GR[j][r * 3 + c];
        T[r * 4 + 3] += w * At[j][r];
      }
    }
    for (int r = 0; r < 3; ++r) {
      double s = T[r * 4 + 3];
      for (int c = 0; c < 3; ++c) s += T[r * 4 + c] * vp[std::size_t(v * 3 + c)];
      out.verts[std::size_t(v * 3 + r)] = scale * s + transl[r];
    }
  }
  for (int j = 0; j < 24; ++j)
    for (int k = 0; k < 3; ++k) out.joints.push_back(scale * Gt[j][k] + transl[k]);
  if (sets)
    for (const auto& [name, reg] : m.joint_regressors) {
      const Index Jn = reg.shape()[0];
      std::vector<double> js(std::size_t(Jn) * 3, 0.0);
      for (Index j = 0; j < Jn; ++j)
        for (int v = 0; v < V; ++v)
          for (int k = 0; k < 3; ++k) js[std::size_t(j * 3 + k)] += reg[j * V + v] * out.verts[std::size_t(v * 3 + k)];
      (*sets)[name] = js;
    }
  return out;
}

std::vector<double> random_vec(std::size_t n, std::uint64_t seed, double sd) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> d(0, sd);
  std::vector<double> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

std::vector<double> to_rot6d(const std::vector<double>& aa) {
  std::vector<double> out;
  for (int j = 0; j < 24; ++j) {
    const geom::Vector6d x =
        geom::matrix_to_rot6d(geom::axis_angle_to_matrix(Eigen::Vector3d(aa[j * 3], aa[j * 3 + 1], aa[j * 3 + 2])));
    for (int i = 0; i < 6; ++i) out.push_back(x[i]);
  }
  return out;
}

double max_abs_diff(std::span<const double> a, std::span<const double> b) {
  EXPECT_EQ(a.size(), b.size());
  double m = 0;
  for (std::size_t i = 0; i < a.size() && i < b.size(); ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}

class LbsTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    body_ = new SmplModelData(make_test_body());
    random_ = new SmplModelData(make_random_model(60, 6, 11));
    random_->joint_regressors["sparse3"] = make_random_model(60, 1, 12).j_regressor;  // [24, 60] as a 24-joint set
  }
  static void TearDownTestSuite() {
    delete body_;
    delete random_;
  }
  static SmplModelData* body_;
  static SmplModelData* random_;
};
SmplModelData* LbsTest::body_ = nullptr;
SmplModelData* LbsTest::random_ = nullptr;

TEST_F(LbsTest, MatchesReferenceOnTheTestBodyAndRandomArrays) {
  for (const SmplModelData* m : {body_, random_}) {
    const BodyModel<double> model(*m);
    for (int fmt = 0; fmt < 2; ++fmt) {
      SmplParams p;
      const std::vector<double> aa = random_vec(72, 3 + fmt, 0.5);
      p.pose = fmt == 0 ? aa : to_rot6d(aa);
      p.betas = random_vec(std::size_t(m->num_betas() - 1), 5, 1.0);  // fewer betas than the model has
      p.transl = {0.3, -0.2, 1.5};
      p.scale = 1.3;
      const PosedBody fast = pose_body(model, p);
      std::map<std::string, std::vector<double>> sets;
      const RefBody ref = reference_lbs(*m, p.pose, p.betas, p.transl.data(), p.scale, &sets);
      // Same arithmetic in double, different summation order (GEMMs, J via J_regressor·shapedirs): ~1e-15 relative.
      EXPECT_LT(max_abs_diff(fast.vertices.span(), ref.verts), 1e-10);
      EXPECT_LT(max_abs_diff(fast.joints.span(), ref.joints), 1e-10);
      for (const auto& [name, js] : sets) EXPECT_LT(max_abs_diff(fast.joint_sets.at(name).span(), js), 1e-10) << name;
    }
  }
}

TEST_F(LbsTest, FloatAgreesWithDoubleForSeveralPersons) {
  const BodyModel<float> mf(*body_);
  const BodyModel<double> md(*body_);
  constexpr int P = 3;
  ad::Tapef tape;
  const std::vector<double> pose = random_vec(P * 72, 9, 0.4), betas = random_vec(P * 10, 10, 1.0);
  ad::Tensorf tp(Shape{P, 72}), tb(Shape{P, 10}), tt(Shape{P, 3}), ts(Shape{P, 1});
  for (Index i = 0; i < tp.numel(); ++i) tp[i] = float(pose[std::size_t(i)]);
  for (Index i = 0; i < tb.numel(); ++i) tb[i] = float(betas[std::size_t(i)]);
  for (Index i = 0; i < P * 3; ++i) tt[i] = 0.1f * float(i);
  for (Index i = 0; i < P; ++i) ts[i] = 1.0f + 0.1f * float(i);
  const BodyOutputs<float> o =
      body_forward(mf, {tape.constant(tp), tape.constant(tb), tape.constant(tt), tape.constant(ts)});
  for (int p = 0; p < P; ++p) {
    SmplParams sp;
    sp.pose.assign(pose.begin() + p * 72, pose.begin() + (p + 1) * 72);
    sp.betas.assign(betas.begin() + p * 10, betas.begin() + (p + 1) * 10);
    sp.transl = {tt[p * 3], tt[p * 3 + 1], tt[p * 3 + 2]};
    sp.scale = ts[p];
    const PosedBody d = pose_body(md, sp);
    const float* vf = o.vertices.value().data() + Index(p) * md.num_vertices * 3;
    double err = 0;
    for (Index i = 0; i < d.vertices.numel(); ++i) err = std::max(err, std::abs(double(vf[i]) - d.vertices[i]));
    // float32 rounding through ~10 products of O(1) values: a few ulps of 1 m ≈ 1e-6; 2e-5 leaves margin.
    EXPECT_LT(err, 2e-5) << "person " << p;
  }
}

TEST_F(LbsTest, RestPoseAndZeroBetasGiveTheTemplate) {
  const BodyModel<double> model(*body_);
  SmplParams p;
  p.pose.assign(72, 0.0);
  const PosedBody b = pose_body(model, p);
  // smplx's θ = ‖0 + 1e-8‖ gives R = I + O(1e-8)·K: vertices move by O(1e-8) m.
  EXPECT_LT(max_abs_diff(b.vertices.span(), body_->v_template.span()), 1e-7);
  SmplParams p6;
  p6.pose = to_rot6d(std::vector<double>(72, 0.0));
  for (std::size_t i = 0; i < p6.pose.size(); ++i) p6.pose[i] = (i % 6 == 0 || i % 6 == 4) ? 1.0 : 0.0;  // exact I
  EXPECT_LT(max_abs_diff(pose_body(model, p6).vertices.span(), body_->v_template.span()), 1e-12);
}

TEST_F(LbsTest, RotatingTheRootRotatesEverythingAboutThePelvis) {
  const BodyModel<double> model(*body_);
  SmplParams p;
  p.pose = random_vec(72, 21, 0.3);
  p.betas = random_vec(10, 22, 1.0);
  const PosedBody a = pose_body(model, p);
  const Eigen::Vector3d r0(0.4, -1.1, 0.7);
  for (int k = 0; k < 3; ++k) p.pose[std::size_t(k)] = 0;
  const PosedBody base = pose_body(model, p);
  for (int k = 0; k < 3; ++k) p.pose[std::size_t(k)] = r0[k];
  const PosedBody rot = pose_body(model, p);
  (void)a;
  const Eigen::Matrix3d R = geom::axis_angle_to_matrix_smplx(r0);
  const Eigen::Vector3d J0(base.joints[0], base.joints[1], base.joints[2]);
  auto check = [&](const Tensord& x0, const Tensord& x1) {
    double err = 0;
    for (Index i = 0; i < x0.rows(); ++i) {
      const Eigen::Vector3d v0(x0[i * 3], x0[i * 3 + 1], x0[i * 3 + 2]), v1(x1[i * 3], x1[i * 3 + 1], x1[i * 3 + 2]);
      err = std::max(err, (R * (v0 - J0) + J0 - v1).norm());
    }
    return err;
  };
  // The root's rotation has no pose corrective; the base pose had θ_root = ‖1e-8‖, an O(1e-8) rotation.
  EXPECT_LT(check(base.vertices, rot.vertices), 1e-7);
  EXPECT_LT(check(base.joints, rot.joints), 1e-7);
}

TEST_F(LbsTest, SixDAndAxisAngleGiveTheSameBody) {
  const BodyModel<double> model(*body_);
  SmplParams p;
  p.pose = random_vec(72, 31, 0.6);
  p.betas = random_vec(10, 32, 1.0);
  const PosedBody a = pose_body(model, p);
  p.pose = to_rot6d(p.pose);
  // Round trip 6D → matrix of the 6D of a rotation is the rotation (to rounding).
  for (int j = 0; j < 24; ++j) {
    geom::Vector6d x;
    for (int i = 0; i < 6; ++i) x[i] = p.pose[std::size_t(j * 6 + i)];
    EXPECT_LT((geom::matrix_to_rot6d(geom::rot6d_to_matrix(x)) - x).norm(), 1e-12);
  }
  const PosedBody b = pose_body(model, p);
  // The axis-angle path uses smplx's θ = ‖r + 1e-8‖ (an O(1e-8) perturbation); the 6D one is exact.
  EXPECT_LT(max_abs_diff(a.vertices.span(), b.vertices.span()), 1e-7);
}

TEST_F(LbsTest, BadShapesAreRejectedWithTheInputNamed) {
  const BodyModel<double> model(*random_);
  Taped tape;
  Tensord pose(Shape{2, 71}), betas(Shape{2, 7}), good_pose(Shape{2, 72});
  try {
    body_forward(model, {tape.constant(pose), {}, {}, {}});
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("pose must be [P, 72]"));
  }
  try {
    body_forward(model, {tape.constant(good_pose), tape.constant(betas), {}, {}});
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("betas must be [P, b] with 1 <= b <= 6, got [2, 7]"));
  }
  SmplParams p;
  p.pose.assign(72, 0);
  p.betas.assign(7, 0);
  EXPECT_THROW(pose_body(model, p), std::invalid_argument);
  // A model array that requires a gradient is refused rather than silently ignored.
  const Tensord vp(Shape{1, 180}), A(Shape{24, 12});
  EXPECT_THROW(skin_vertices(tape.constant(vp), tape.constant(A), tape.input(model.weights)), std::invalid_argument);
}

// ---- gradients ---------------------------------------------------------------------------------------------------

// Smooth ops (polynomial, trigonometric) in double: central differences with eps 1e-6 agree to ~1e-9 relative;
// rtol 1e-6 is the shared default.
TEST_F(LbsTest, GradientsOfEachOp) {
  const BodyModel<double> model(*random_);
  const Index P = 2, V = model.num_vertices;
  {
    auto fn = [&](Taped& t, std::span<const Vard> x) {
      return shaped_joints(x[0], t.constant(model.j_template), t.constant(model.j_shapedirs));
    };
    const auto r = ad::check_gradients(fn, {ad::random_tensor(Shape{P, 4}, 1)});
    EXPECT_TRUE(r.ok) << r.report;
  }
  {
    auto fn = [&](Taped& t, std::span<const Vard> x) {
      return blend_vertices(x[0], x[1], t.constant(model.v_template), t.constant(model.blend_dirs));
    };
    const auto r = ad::check_gradients(fn, {ad::random_tensor(Shape{P, 5}, 2), ad::random_tensor(Shape{P * 24, 9}, 3)});
    EXPECT_TRUE(r.ok) << r.report;
  }
  {
    auto fn = [&](Taped& t, std::span<const Vard> x) { return skin_vertices(x[0], x[1], t.constant(model.weights)); };
    const auto r =
        ad::check_gradients(fn, {ad::random_tensor(Shape{P, V * 3}, 4), ad::random_tensor(Shape{P * 24, 12}, 5)});
    EXPECT_TRUE(r.ok) << r.report;
  }
  {
    auto fn = [&](Taped&, std::span<const Vard> x) { return scale_translate(x[0], x[1], x[2]); };
    const auto r = ad::check_gradients(
        fn, {ad::random_tensor(Shape{P, 12}, 6), ad::random_tensor(Shape{P, 1}, 7), ad::random_tensor(Shape{P, 3}, 8)});
    EXPECT_TRUE(r.ok) << r.report;
    auto fn2 = [&](Taped&, std::span<const Vard> x) { return scale_translate(x[0], Vard(), x[1]); };
    const auto r2 = ad::check_gradients(fn2, {ad::random_tensor(Shape{P, 12}, 6), ad::random_tensor(Shape{P, 3}, 8)});
    EXPECT_TRUE(r2.ok) << r2.report;
  }
  {
    const Tensord& reg = model.joint_regressors.at("sparse3");
    auto fn = [&](Taped& t, std::span<const Vard> x) { return regress_joints(x[0], t.constant(reg)); };
    const auto r = ad::check_gradients(fn, {ad::random_tensor(Shape{P, V * 3}, 9)});
    EXPECT_TRUE(r.ok) << r.report;
  }
}

// The whole model: d(vertices, joints, joint sets) / d(pose, betas, transl, scale), axis-angle and 6D.
TEST_F(LbsTest, GradientsOfTheWholeModel) {
  const BodyModel<double> model(*random_);
  constexpr Index P = 2;
  for (int fmt = 0; fmt < 2; ++fmt) {
    auto fn = [&](Taped&, std::span<const Vard> x) {
      const BodyOutputs<double> o = body_forward(model, {x[0], x[1], x[2], x[3]});
      return ad::concat({o.vertices, o.joints, o.joint_sets.at("sparse3")}, 1);
    };
    Tensord pose = fmt == 0 ? ad::random_tensor(Shape{P, 72}, 41, -0.8, 0.8) : ad::random_tensor(Shape{P, 144}, 41);
    Tensord scale = ad::random_tensor(Shape{P, 1}, 44, 0.8, 1.2);
    const auto r =
        ad::check_gradients(fn, {pose, ad::random_tensor(Shape{P, 6}, 42), ad::random_tensor(Shape{P, 3}, 43), scale});
    EXPECT_TRUE(r.ok) << (fmt == 0 ? "axis-angle: " : "6D: ") << r.report;
  }
}

// The ops' parallel loops write disjoint outputs and reduce over fixed blocks in order (autodiff/parallel.h), so
// values and gradients do not depend on the thread count.
TEST_F(LbsTest, ValuesAndGradientsAreBitIdenticalAcrossThreadCounts) {
  const BodyModel<float> model(*body_);
  constexpr Index P = 3;
  ad::Tensorf pose(Shape{P, 144}), betas(Shape{P, 10}), transl(Shape{P, 3});
  std::mt19937_64 rng(5);
  std::normal_distribution<float> n(0, 0.5f);
  for (auto* t : {&pose, &betas, &transl})
    for (auto& x : t->span()) x = n(rng);
  auto run = [&](int threads) {
    const int prev = omp_get_max_threads();
    omp_set_num_threads(threads);
    ad::Tapef tape;
    ad::Varf vp = tape.input(pose), vb = tape.input(betas), vt = tape.input(transl);
    const BodyOutputs<float> o = body_forward(model, {vp, vb, vt, {}});
    tape.backward(ad::mean(ad::square(o.vertices)) + ad::mean(ad::square(o.joints)));
    std::vector<float> all(o.vertices.value().span().begin(), o.vertices.value().span().end());
    for (const ad::Varf& v : {vp, vb, vt}) all.insert(all.end(), v.grad().span().begin(), v.grad().span().end());
    omp_set_num_threads(prev);
    return all;
  };
  EXPECT_EQ(run(1), run(2));
}

}  // namespace
}  // namespace mvhr::smpl
