// PersonPooling and SmplHead: pooling against a slow loop reference, invalid persons, permutation invariance,
// the initial output (identity / zero / scale 1), the gradient checker on every input and parameter, and the
// head feeding body_forward (the rest pose at initialisation).
#include "smpl/regression.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <map>
#include <numeric>
#include <random>
#include <sstream>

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

// ---- helpers ------------------------------------------------------------------------------------------------------

// Every parameter of `store` filled with U(−scale, scale) (seeded), so zero-initialised heads are exercised too.
void randomise(ad::ParameterStore<double>& store, std::uint64_t seed, double scale = 0.5) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-scale, scale);
  for (ad::Parameter<double>* p : store.all())
    for (double& x : p->value.span()) x = u(rng);
}

// The counterpart of ad::check_gradients for parameters (which it does not perturb): L = Σ w ⊙ fn(tape) with
// fixed random weights w, the gradient backward() accumulates into every Parameter::grad against central
// differences of L over each element of each parameter value; the same tolerance rule.
ad::GradCheckResult check_parameter_gradients(const std::function<Vard(Taped&)>& fn, ad::ParameterStore<double>& store,
                                              const ad::GradCheckOptions& opt) {
  ad::GradCheckResult res;
  Tensord w;
  auto weighted = [&](Taped& tape) {
    const Vard out = fn(tape);
    if (w.empty()) {
      w = Tensord(out.shape());
      std::mt19937_64 rng(opt.seed);
      std::uniform_real_distribution<double> u(0.5, 1.5);
      for (Index i = 0; i < w.numel(); ++i) w[i] = ((rng() & 1) ? 1.0 : -1.0) * u(rng);
    }
    return ad::sum(ad::mul(out, tape.constant(w)));
  };
  store.zero_grad();
  {
    Taped tape;
    tape.backward(weighted(tape));
  }
  std::ostringstream rep;
  for (ad::Parameter<double>* p : store.all()) {
    const Tensord analytic = p->grad;
    for (Index i = 0; i < p->value.numel(); ++i) {
      const double x0 = p->value[i];
      auto value_at = [&](double x) {
        p->value[i] = x;
        Taped tape;
        auto guard = tape.no_grad();
        return weighted(tape).item();
      };
      const double num = (value_at(x0 + opt.eps) - value_at(x0 - opt.eps)) / (2 * opt.eps);
      p->value[i] = x0;
      const double ana = analytic[i], err = std::abs(ana - num), scale = std::max(std::abs(ana), std::abs(num));
      res.max_abs_error = std::max(res.max_abs_error, err);
      ++res.checked;
      if (!(err <= opt.atol + opt.rtol * scale)) {
        res.ok = false;
        rep << "\n  " << p->name << " element " << i << ": analytic " << ana << " numeric " << num;
      }
    }
  }
  res.report = "checked " + std::to_string(res.checked) + " parameter elements" + rep.str();
  return res;
}

struct RefPool {
  std::vector<std::vector<double>> t, c;  // [P][D], [P][3]
  std::vector<double> s;                  // [P]
};

// pool_mlp written out from the store's arrays: y = W x + b per layer, relu between layers.
std::vector<double> ref_mlp(ad::ParameterStore<double>& store, const std::string& name, int layers,
                            std::vector<double> x) {
  for (int k = 0; k < layers; ++k) {
    const Tensord& W = store.get(name + ".layers." + std::to_string(k) + ".weight").value;
    const Tensord& b = store.get(name + ".layers." + std::to_string(k) + ".bias").value;
    const Index out = W.shape()[0], in = W.shape()[1];
    std::vector<double> y(static_cast<std::size_t>(out));
    for (Index r = 0; r < out; ++r) {
      double s = b[r];
      for (Index c = 0; c < in; ++c) s += W[r * in + c] * x[std::size_t(c)];
      y[std::size_t(r)] = k + 1 < layers ? std::max(s, 0.0) : s;
    }
    x = std::move(y);
  }
  return x;
}

// The pooling formulas as plain loops, person by person.
RefPool ref_pool(ad::ParameterStore<double>& store, const std::string& name, int layers, const Tensord& f,
                 const Tensord& p, const Tensord& h, const std::vector<std::int32_t>& labels, int P,
                 const PersonPoolingOptions& o, const std::map<int, Eigen::Vector3d>& references = {}) {
  const Index N = f.shape()[0], F = f.shape()[1];
  RefPool r;
  for (int person = 1; person <= P; ++person) {
    double W = 0, c[3] = {0, 0, 0};
    for (Index i = 0; i < N; ++i)
      if (labels[std::size_t(i)] == person) {
        const double w = std::pow(h[i], o.gamma);
        W += w;
        for (int k = 0; k < 3; ++k) c[k] += w * p[i * 3 + k];
      }
    for (double& ck : c) ck = W > 0 ? ck / W : 0;
    if (const auto it = references.find(person); it != references.end())
      for (int k = 0; k < 3; ++k) c[k] = it->second[k];
    std::vector<double> t(std::size_t(o.token_dim), 0.0);
    for (Index i = 0; i < N; ++i)
      if (labels[std::size_t(i)] == person) {
        std::vector<double> x(std::size_t(o.moments ? 4 * F + 3 : F + 3));
        for (Index k = 0; k < F; ++k) x[std::size_t(k)] = f[i * F + k];
        for (int k = 0; k < 3; ++k) x[std::size_t(F + k)] = o.position_scale * (p[i * 3 + k] - c[k]);
        if (o.moments)
          for (int a = 0; a < 3; ++a)
            for (Index k = 0; k < F; ++k) x[std::size_t(F + 3 + a * F + k)] = f[i * F + k] * x[std::size_t(F + a)];
        const std::vector<double> d = ref_mlp(store, name, layers, x);
        for (std::size_t k = 0; k < t.size(); ++k) t[k] += std::pow(h[i], o.gamma) * d[k];
      }
    for (double& tk : t) tk /= W + o.eps;
    r.t.push_back(t);
    r.c.emplace_back(c, c + 3);
    r.s.push_back(W);
  }
  return r;
}

PersonPoolingOptions small_pooling() {
  PersonPoolingOptions o;
  o.hidden = {6};
  o.token_dim = 4;
  o.gamma = 1.5;
  o.s_min = 0.5;
  o.position_scale = 2.5;
  o.moments = true;
  return o;
}

// 3 persons among 14 tokens, unlabelled tokens mixed in.
const std::vector<std::int32_t> kLabels = {0, 1, 2, 1, 0, 3, 3, 2, 1, 0, 2, 3, 1, 0};

// ---- pooling --------------------------------------------------------------------------------------------------------

TEST(PersonPooling, MatchesTheLoopReference) {
  const PersonPoolingOptions o = small_pooling();
  ad::ParameterStore<double> store;
  const PersonPooling<double> pool(store, "pool_mlp", 5, o, 3);
  const Index N = Index(kLabels.size());
  const Tensord f = ad::random_tensor(Shape{N, 5}, 1), p = ad::random_tensor(Shape{N, 3}, 2, -2, 2),
                h = ad::random_tensor(Shape{N}, 3, 0.2, 1.0);
  Taped tape;
  const PooledPersons<double> out =
      pool.forward(tape, tape.constant(f), tape.constant(p), tape.constant(h), kLabels, 3);
  const RefPool ref = ref_pool(store, "pool_mlp", 2, f, p, h, kLabels, 3, o);
  ASSERT_EQ(out.tokens.shape(), (Shape{3, 4}));
  ASSERT_EQ(out.centroids.shape(), (Shape{3, 3}));
  ASSERT_EQ(out.num_persons(), 3);
  // Same arithmetic in a different order: agreement to rounding.
  for (int q = 0; q < 3; ++q) {
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(out.tokens.value()[q * 4 + k], ref.t[q][k], 1e-12);
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(out.centroids.value()[q * 3 + k], ref.c[q][k], 1e-12);
    EXPECT_NEAR(out.validity[q], ref.s[q], 1e-12);
    EXPECT_NEAR(out.weight_sums.value()[q], ref.s[q], 1e-12);
    EXPECT_EQ(out.valid[q], ref.s[q] >= o.s_min);
  }
  // The float instantiation with the same parameters: float rounding (~1e-7 relative) over a few terms.
  ad::ParameterStore<float> store_f;
  const PersonPooling<float> pool_f(store_f, "pool_mlp", 5, o, 3);
  for (ad::Parameter<float>* q : store_f.all()) q->value = store.get(q->name).value.cast<float>();
  ad::Tapef tf;
  const ad::Tensorf ff = f.cast<float>(), pf = p.cast<float>(), hf = h.cast<float>();
  const PooledPersons<float> of = pool_f.forward(tf, tf.constant(ff), tf.constant(pf), tf.constant(hf), kLabels, 3);
  for (int q = 0; q < 3; ++q)
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(of.tokens.value()[q * 4 + k], ref.t[q][k], 1e-5);
}

TEST(PersonPooling, PersonsWithoutTokensOrBelowSMinAreInvalid) {
  PersonPoolingOptions o = small_pooling();
  o.gamma = 1.0;
  o.s_min = 1.0;
  ad::ParameterStore<double> store;
  const PersonPooling<double> pool(store, "pool", 2, o, 1);
  // Person 1: three tokens of confidence 0.9 (s = 2.7, valid); person 2: none; person 3: two of 0.3 (s = 0.6).
  const std::vector<std::int32_t> labels = {1, 3, 1, 0, 3, 1};
  const Tensord f = ad::random_tensor(Shape{6, 2}, 4), p = ad::random_tensor(Shape{6, 3}, 5);
  const Tensord h(Shape{6, 1}, {0.9, 0.3, 0.9, 0.7, 0.3, 0.9});
  Taped tape;
  const Vard vf = tape.input(f), vp = tape.input(p), vh = tape.input(h);
  const PooledPersons<double> out = pool.forward(tape, vf, vp, vh, labels, 3);
  EXPECT_EQ(out.valid, (std::vector<std::uint8_t>{1, 0, 0}));
  EXPECT_EQ(out.valid_rows(), (std::vector<std::int32_t>{0}));
  EXPECT_NEAR(out.validity[0], 2.7, 1e-12);
  EXPECT_EQ(out.validity[1], 0.0);
  EXPECT_NEAR(out.validity[2], 0.6, 1e-12);
  for (int k = 0; k < 4; ++k) EXPECT_EQ(out.tokens.value()[4 + k], 0.0) << "the empty person pools to 0";
  for (int k = 0; k < 3; ++k) EXPECT_EQ(out.centroids.value()[3 + k], 0.0) << "and its centroid is 0, not NaN";
  // Gradients are finite everywhere, and the unlabelled token (row 3) receives none.
  tape.backward(ad::sum(out.tokens) + ad::sum(out.centroids));
  for (const Vard& v : {vf, vp, vh})
    for (double g : v.grad().span()) EXPECT_TRUE(std::isfinite(g));
  EXPECT_EQ(vh.grad()[3], 0.0);
  for (int k = 0; k < 2; ++k) EXPECT_EQ(vf.grad()[3 * 2 + k], 0.0);

  // Nobody labelled: zeros, all invalid; no persons: empty.
  Taped t2;
  const PooledPersons<double> none =
      pool.forward(t2, t2.constant(f), t2.constant(p), t2.constant(h), std::vector<std::int32_t>(6, 0), 2);
  EXPECT_EQ(none.valid, (std::vector<std::uint8_t>{0, 0}));
  EXPECT_EQ(none.tokens.shape(), (Shape{2, 4}));
  for (double x : none.tokens.value().span()) EXPECT_EQ(x, 0.0);
  const PooledPersons<double> empty =
      pool.forward(t2, t2.constant(f), t2.constant(p), t2.constant(h), std::vector<std::int32_t>(6, 0), 0);
  EXPECT_EQ(empty.num_persons(), 0);
  EXPECT_FALSE(empty.tokens.valid());
}

TEST(PersonPooling, PermutingTokensLeavesPersonsUnchanged) {
  const PersonPoolingOptions o = small_pooling();
  ad::ParameterStore<double> store;
  const PersonPooling<double> pool(store, "pool", 5, o, 9);
  const Index N = Index(kLabels.size());
  const Tensord f = ad::random_tensor(Shape{N, 5}, 11), p = ad::random_tensor(Shape{N, 3}, 12),
                h = ad::random_tensor(Shape{N}, 13, 0.2, 1.0);
  std::vector<int> perm(static_cast<std::size_t>(N));
  std::iota(perm.begin(), perm.end(), 0);
  std::shuffle(perm.begin(), perm.end(), std::mt19937_64(14));
  Tensord f2(f.shape()), p2(p.shape()), h2(h.shape());
  std::vector<std::int32_t> l2(kLabels.size());
  for (Index i = 0; i < N; ++i) {
    const Index j = perm[std::size_t(i)];
    for (Index k = 0; k < 5; ++k) f2[i * 5 + k] = f[j * 5 + k];
    for (Index k = 0; k < 3; ++k) p2[i * 3 + k] = p[j * 3 + k];
    h2[i] = h[j];
    l2[std::size_t(i)] = kLabels[std::size_t(j)];
  }
  Taped tape;
  const PooledPersons<double> a = pool.forward(tape, tape.constant(f), tape.constant(p), tape.constant(h), kLabels, 3);
  const PooledPersons<double> b = pool.forward(tape, tape.constant(f2), tape.constant(p2), tape.constant(h2), l2, 3);
  // Sums over the same terms in another order: equal to rounding.
  for (Index k = 0; k < 12; ++k) EXPECT_NEAR(a.tokens.value()[k], b.tokens.value()[k], 1e-13);
  for (Index k = 0; k < 9; ++k) EXPECT_NEAR(a.centroids.value()[k], b.centroids.value()[k], 1e-13);
  EXPECT_EQ(a.valid, b.valid);
}

// Relu MLPs have kinks; with these seeds no pre-activation lies within the step (1e-6) of 0, so central
// differences in double agree to ~1e-9 relative (truncation O(eps²), cancellation O(1e-16/eps)); rtol 1e-6.
TEST(PersonPooling, GradientsOfEveryInputAndParameter) {
  const PersonPoolingOptions o = small_pooling();  // γ = 1.5: the pow path
  ad::ParameterStore<double> store;
  const PersonPooling<double> pool(store, "pool", 3, o, 21);
  const Index N = Index(kLabels.size());
  auto both = [&](const PooledPersons<double>& r) { return ad::concat({r.tokens, r.centroids, r.weight_sums}, 1); };
  const auto fn = [&](Taped& t, std::span<const Vard> in) {
    return both(pool.forward(t, in[0], in[1], in[2], kLabels, 3));
  };
  const ad::GradCheckResult r =
      ad::check_gradients(fn, {ad::random_tensor(Shape{N, 3}, 22), ad::random_tensor(Shape{N, 3}, 23),
                               ad::random_tensor(Shape{N}, 24, 0.3, 1)});
  EXPECT_TRUE(r.ok) << r.report;
  // h as [N, 1] and γ = 1 (no pow).
  PersonPoolingOptions o1 = o;
  o1.gamma = 1.0;
  ad::ParameterStore<double> store1;
  const PersonPooling<double> pool1(store1, "pool", 3, o1, 21);
  const auto fn1 = [&](Taped& t, std::span<const Vard> in) {
    return both(pool1.forward(t, in[0], in[1], in[2], kLabels, 3));
  };
  const ad::GradCheckResult r1 =
      ad::check_gradients(fn1, {ad::random_tensor(Shape{N, 3}, 25), ad::random_tensor(Shape{N, 3}, 26),
                                ad::random_tensor(Shape{N, 1}, 27, 0.3, 1)});
  EXPECT_TRUE(r1.ok) << r1.report;
  // Parameters, with the inputs as constants.
  const Tensord f = ad::random_tensor(Shape{N, 3}, 28), p = ad::random_tensor(Shape{N, 3}, 29),
                h = ad::random_tensor(Shape{N}, 30, 0.3, 1);
  const ad::GradCheckResult rp = check_parameter_gradients(
      [&](Taped& t) { return both(pool.forward(t, t.constant(f), t.constant(p), t.constant(h), kLabels, 3)); }, store,
      {});
  EXPECT_TRUE(rp.ok) << rp.report;
  EXPECT_EQ(rp.checked, int(store.num_scalars()));
}

// With references, the flagged persons are pooled about their reference point (p − r in pool_mlp, r as the
// centroid) and the others about their centroid, as the loop reference does it; gradients reach the references.
TEST(PersonPooling, ReferencesReplaceTheCentroidsOfTheFlaggedPersons) {
  const PersonPoolingOptions o = small_pooling();
  ad::ParameterStore<double> store;
  const PersonPooling<double> pool(store, "pool_mlp", 5, o, 3);
  const Index N = Index(kLabels.size());
  const Tensord f = ad::random_tensor(Shape{N, 5}, 1), p = ad::random_tensor(Shape{N, 3}, 2, -2, 2),
                h = ad::random_tensor(Shape{N}, 3, 0.2, 1.0), refs = ad::random_tensor(Shape{3, 3}, 4, -1, 1);
  const std::vector<std::uint8_t> has = {1, 0, 1};
  Taped tape;
  const Vard rv = tape.constant(refs);
  const PooledPersons<double> out =
      pool.forward(tape, tape.constant(f), tape.constant(p), tape.constant(h), kLabels, 3, &rv, has);
  const RefPool ref =
      ref_pool(store, "pool_mlp", 2, f, p, h, kLabels, 3, o,
               {{1, Eigen::Vector3d(refs[0], refs[1], refs[2])}, {3, Eigen::Vector3d(refs[6], refs[7], refs[8])}});
  const RefPool plain = ref_pool(store, "pool_mlp", 2, f, p, h, kLabels, 3, o);
  for (int q = 0; q < 3; ++q) {
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(out.tokens.value()[q * 4 + k], ref.t[q][k], 1e-12);
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(out.centroids.value()[q * 3 + k], ref.c[q][k], 1e-12);
    EXPECT_NEAR(out.validity[q], ref.s[q], 1e-12);
  }
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(out.centroids.value()[3 + k], plain.c[1][k], 1e-12) << "person 2 unflagged";
  EXPECT_GT(std::abs(out.tokens.value()[0] - plain.t[0][0]), 1e-6) << "the reference moves the descriptor";
  const auto fn = [&](Taped& t, std::span<const Vard> in) {
    const PooledPersons<double> r = pool.forward(t, in[0], in[1], in[2], kLabels, 3, &in[3], has);
    return ad::concat({r.tokens, r.centroids}, 1);
  };
  const ad::GradCheckResult g =
      ad::check_gradients(fn, {ad::random_tensor(Shape{N, 5}, 5), ad::random_tensor(Shape{N, 3}, 6),
                               ad::random_tensor(Shape{N}, 7, 0.3, 1), ad::random_tensor(Shape{3, 3}, 8)});
  EXPECT_TRUE(g.ok) << g.report;
  const Tensord bad(Shape{2, 3});
  const Vard bv = tape.constant(bad);
  EXPECT_THAT([&] { pool.forward(tape, tape.constant(f), tape.constant(p), tape.constant(h), kLabels, 3, &bv, has); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("references must be [3, 3]")));
  EXPECT_THAT(
      [&] {
        pool.forward(tape, tape.constant(f), tape.constant(p), tape.constant(h), kLabels, 3, &rv,
                     std::vector<std::uint8_t>{1});
      },
      ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("has_reference has 1 entries")));
}

TEST(PersonPooling, BadInputsAreRejectedWithTheirNames) {
  ad::ParameterStore<double> store;
  const PersonPooling<double> pool(store, "pool", 2, small_pooling(), 1);
  Taped tape;
  const Tensord f(Shape{3, 2}), p(Shape{3, 3}), h(Shape{3}), bad_f(Shape{3, 4}), bad_h(Shape{2});
  const std::vector<std::int32_t> l = {0, 1, 2};
  EXPECT_THAT([&] { pool.forward(tape, tape.constant(bad_f), tape.constant(p), tape.constant(h), l, 2); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("features must be [N, 2]")));
  EXPECT_THAT([&] { pool.forward(tape, tape.constant(f), tape.constant(p), tape.constant(bad_h), l, 2); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("human must be")));
  EXPECT_THAT([&] { pool.forward(tape, tape.constant(f), tape.constant(p), tape.constant(h), l, 1); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("labels[2] = 2 outside 0..1")));
  EXPECT_THROW(
      pool.forward(tape, tape.constant(f), tape.constant(p), tape.constant(h), std::vector<std::int32_t>{1}, 1),
      std::invalid_argument);
  PersonPoolingOptions bad = small_pooling();
  bad.eps = 0;
  EXPECT_THAT([&] { PersonPooling<double>(store, "pool2", 2, bad, 1); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("eps = 0")));
}

// ---- head -----------------------------------------------------------------------------------------------------------

TEST(SmplHead, StartsAtIdentityZeroBetasCentroidAndScaleOne) {
  for (const std::vector<int>& hidden : {std::vector<int>{16, 8}, std::vector<int>{}}) {
    SmplHeadOptions o;
    o.hidden = hidden;
    ad::ParameterStore<double> store;
    const SmplHead<double> head(store, "smpl_head", 5, o, 2);
    Taped tape;
    const Tensord t = ad::random_tensor(Shape{3, 5}, 1, -3, 3), c = ad::random_tensor(Shape{3, 3}, 2, -3, 3);
    const SmplHeadOutputs<double> out = head.forward(tape, tape.constant(t), tape.constant(c));
    ASSERT_EQ(out.pose6d.shape(), (Shape{3, 144}));
    ASSERT_EQ(out.betas.shape(), (Shape{3, 10}));
    ASSERT_EQ(out.transl.shape(), (Shape{3, 3}));
    ASSERT_EQ(out.scale.shape(), (Shape{3, 1}));
    for (Index i = 0; i < 3 * 144; ++i) EXPECT_EQ(out.pose6d.value()[i], kIdentity6d[i % 6]);
    for (double b : out.betas.value().span()) EXPECT_EQ(b, 0.0);
    for (Index i = 0; i < 9; ++i) EXPECT_EQ(out.transl.value()[i], c[i]);
    // softplus(log(e^(1−ε) − 1)) + ε = 1 up to the rounding of log/exp.
    for (double s : out.scale.value().span()) EXPECT_NEAR(s, 1.0, 1e-14);
  }
  // float as well.
  ad::ParameterStore<float> store;
  const SmplHead<float> head(store, "smpl_head", 4, {}, 2);
  ad::Tapef tape;
  const ad::Tensorf t(Shape{1, 4}, {1, -2, 3, 0.5f}), c(Shape{1, 3}, {0.1f, 0.2f, 0.3f});
  const SmplHeadOutputs<float> out = head.forward(tape, tape.constant(t), tape.constant(c));
  EXPECT_NEAR(out.scale.item(), 1.0f, 1e-6f);
  EXPECT_EQ(out.pose6d.value()[4], 1.0f);
}

// Smooth except the relu kinks of smpl_mlp (seeds chosen away from them): rtol 1e-6 as above.
TEST(SmplHead, GradientsOfEveryInputAndParameter) {
  SmplHeadOptions o;
  o.hidden = {7, 6};
  o.num_betas = 4;
  ad::ParameterStore<double> store;
  const SmplHead<double> head(store, "smpl_head", 5, o, 31);
  randomise(store, 32);  // away from the zero init, so gradients also reach smpl_mlp and t
  auto all = [](const SmplHeadOutputs<double>& r) { return ad::concat({r.pose6d, r.betas, r.transl, r.scale}, 1); };
  const auto fn = [&](Taped& t, std::span<const Vard> in) { return all(head.forward(t, in[0], in[1])); };
  const ad::GradCheckResult r =
      ad::check_gradients(fn, {ad::random_tensor(Shape{3, 5}, 33), ad::random_tensor(Shape{3, 3}, 34)});
  EXPECT_TRUE(r.ok) << r.report;
  const Tensord t = ad::random_tensor(Shape{3, 5}, 35), c = ad::random_tensor(Shape{3, 3}, 36);
  const ad::GradCheckResult rp = check_parameter_gradients(
      [&](Taped& tp) { return all(head.forward(tp, tp.constant(t), tp.constant(c))); }, store, {});
  EXPECT_TRUE(rp.ok) << rp.report;
  EXPECT_EQ(rp.checked, int(store.num_scalars()));
}

// root_frames R̄ [P, 9]: the decoded root is R̄_p R(θ̂_root) — R̄_p itself at initialisation, and R̄_p times the
// rotation the head would predict without frames once the head is trained (randomised) — the body joints do not
// change; the gradient checker passes through the composition; a bad shape is named.
TEST(SmplHead, RootFramesRotateThePredictedRootAndNothingElse) {
  SmplHeadOptions o;
  o.hidden = {7};
  ad::ParameterStore<double> store;
  const SmplHead<double> head(store, "smpl_head", 5, o, 41);
  const Tensord t = ad::random_tensor(Shape{2, 5}, 42), c = ad::random_tensor(Shape{2, 3}, 43);
  Tensord frames(Shape{2, 9});
  std::vector<Eigen::Matrix3d> Rbar = {geom::axis_angle_to_matrix(Eigen::Vector3d(0.3, -2.0, 0.5)),
                                       geom::axis_angle_to_matrix(Eigen::Vector3d(-1.0, 0.2, 2.5))};
  for (Index q = 0; q < 2; ++q)
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) frames[q * 9 + 3 * a + b] = Rbar[std::size_t(q)](a, b);
  auto root_of = [](const SmplHeadOutputs<double>& out, Index q) {
    geom::Vector6d x;
    for (int a = 0; a < 6; ++a) x[a] = out.pose6d.value()[q * 144 + a];
    return geom::rot6d_to_matrix(x);
  };
  {
    Taped tape;
    const SmplHeadOutputs<double> out = head.forward(tape, tape.constant(t), tape.constant(c), &frames);
    for (Index q = 0; q < 2; ++q) EXPECT_LT((root_of(out, q) - Rbar[std::size_t(q)]).norm(), 1e-12);
  }
  randomise(store, 44);
  Taped tape;
  const SmplHeadOutputs<double> plain = head.forward(tape, tape.constant(t), tape.constant(c));
  const SmplHeadOutputs<double> framed = head.forward(tape, tape.constant(t), tape.constant(c), &frames);
  for (Index q = 0; q < 2; ++q) {
    EXPECT_LT((root_of(framed, q) - Rbar[std::size_t(q)] * root_of(plain, q)).norm(), 1e-12);
    EXPECT_GT(geom::rotation_angle(root_of(plain, q)), 0.05);
    for (Index i = 6; i < 144; ++i) EXPECT_EQ(framed.pose6d.value()[q * 144 + i], plain.pose6d.value()[q * 144 + i]);
  }
  const ad::GradCheckResult r = ad::check_gradients(
      [&](Taped& tp, std::span<const Vard> in) { return head.forward(tp, in[0], in[1], &frames).pose6d; },
      {ad::random_tensor(Shape{2, 5}, 45), ad::random_tensor(Shape{2, 3}, 46)});
  EXPECT_TRUE(r.ok) << r.report;
  const ad::GradCheckResult rp = check_parameter_gradients(
      [&](Taped& tp) { return head.forward(tp, tp.constant(t), tp.constant(c), &frames).pose6d; }, store, {});
  EXPECT_TRUE(rp.ok) << rp.report;
  const Tensord bad(Shape{2, 6});
  try {
    head.forward(tape, tape.constant(t), tape.constant(c), &bad);
    ADD_FAILURE() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("root_frames"));
  }
}

// shared_scale: every person of the call gets the geometric mean of the scales the head would give them one by one;
// everything else is unchanged; gradients pass the log-mean-exp; one person keeps its own scale.
TEST(SmplHead, SharedScaleIsTheGeometricMeanOfThePersonsScales) {
  SmplHeadOptions o;
  o.hidden = {7};
  ad::ParameterStore<double> plain_store, store;  // the same parameters in both
  const SmplHead<double> plain_head(plain_store, "smpl_head", 5, o, 51);
  o.shared_scale = true;
  const SmplHead<double> shared_head(store, "smpl_head", 5, o, 51);
  randomise(plain_store, 52);
  randomise(store, 52);
  const Tensord t = ad::random_tensor(Shape{3, 5}, 53), c = ad::random_tensor(Shape{3, 3}, 54);
  Taped tape;
  const SmplHeadOutputs<double> plain = plain_head.forward(tape, tape.constant(t), tape.constant(c));
  const SmplHeadOutputs<double> shared = shared_head.forward(tape, tape.constant(t), tape.constant(c));
  double log_mean = 0;
  for (Index q = 0; q < 3; ++q) log_mean += std::log(plain.scale.value()[q]) / 3;
  double spread = 0;
  for (Index q = 0; q < 3; ++q) {
    EXPECT_NEAR(shared.scale.value()[q], std::exp(log_mean), 1e-12);
    spread = std::max(spread, std::abs(plain.scale.value()[q] - std::exp(log_mean)));
  }
  EXPECT_GT(spread, 1e-3) << "the persons' own scales differ";
  for (Index i = 0; i < plain.pose6d.value().numel(); ++i) EXPECT_EQ(shared.pose6d.value()[i], plain.pose6d.value()[i]);
  for (Index i = 0; i < plain.transl.value().numel(); ++i) EXPECT_EQ(shared.transl.value()[i], plain.transl.value()[i]);
  const ad::GradCheckResult r = ad::check_gradients(
      [&](Taped& tp, std::span<const Vard> in) { return shared_head.forward(tp, in[0], in[1]).scale; },
      {ad::random_tensor(Shape{3, 5}, 55), ad::random_tensor(Shape{3, 3}, 56)});
  EXPECT_TRUE(r.ok) << r.report;
  const ad::GradCheckResult rp = check_parameter_gradients(
      [&](Taped& tp) { return shared_head.forward(tp, tp.constant(t), tp.constant(c)).scale; }, store, {});
  EXPECT_TRUE(rp.ok) << rp.report;
  const Tensord t1 = ad::random_tensor(Shape{1, 5}, 57), c1 = ad::random_tensor(Shape{1, 3}, 58);
  EXPECT_EQ(shared_head.forward(tape, tape.constant(t1), tape.constant(c1)).scale.value()[0],
            plain_head.forward(tape, tape.constant(t1), tape.constant(c1)).scale.value()[0]);
}

// ---- end to end -----------------------------------------------------------------------------------------------------

// Tokens → pooling → head → body_forward on the generated test body: at initialisation every person is the rest
// pose (v_template, scale 1) moved to its centroid; the loss gradient reaches the heads.
TEST(SmplRegression, EndToEndThroughBodyForwardGivesTheRestPoseAtInit) {
  const BodyModel<double> model(make_test_body());
  PersonPoolingOptions po;
  po.hidden = {16};
  po.token_dim = 8;
  po.s_min = 0.5;
  ad::ParameterStore<double> store;
  const PersonPooling<double> pool(store, "pool_mlp", 6, po, 1);
  const SmplHead<double> head(store, "smpl_head", po.token_dim, {}, 2);
  const Index N = Index(kLabels.size());
  const Tensord f = ad::random_tensor(Shape{N, 6}, 41), p = ad::random_tensor(Shape{N, 3}, 42, -2, 2),
                h = ad::random_tensor(Shape{N}, 43, 0.5, 1);
  Taped tape;
  const PooledPersons<double> persons =
      pool.forward(tape, tape.constant(f), tape.constant(p), tape.constant(h), kLabels, 3);
  const std::vector<std::int32_t> rows = persons.valid_rows();
  ASSERT_EQ(rows.size(), 3u);
  const SmplHeadOutputs<double> params =
      head.forward(tape, ad::gather_rows(persons.tokens, rows), ad::gather_rows(persons.centroids, rows));
  const BodyOutputs<double> body = body_forward(model, params.body_inputs());
  const Index V = model.num_vertices;
  ASSERT_EQ(body.vertices.shape(), (Shape{3, V * 3}));
  for (Index q = 0; q < 3; ++q) {
    const double* c = persons.centroids.value().data() + q * 3;
    double err = 0, jerr = 0;
    for (Index k = 0; k < V * 3; ++k)
      err = std::max(err, std::abs(body.vertices.value()[q * V * 3 + k] - (model.v_template[k] + c[k % 3])));
    for (Index k = 0; k < 72; ++k)
      jerr = std::max(jerr, std::abs(body.joints.value()[q * 72 + k] - (model.j_template[k] + c[k % 3])));
    // Identity rotations are exact in 6D; the only error is rounding in the skinning sums.
    EXPECT_LT(err, 1e-12) << "person " << q;
    EXPECT_LT(jerr, 1e-12) << "person " << q;
  }
  store.zero_grad();
  tape.backward(ad::mean(ad::square(body.vertices)));
  double pose_grad = 0, transl_grad = 0;
  for (double g : store.get("smpl_head.pose.bias").grad.span()) pose_grad += std::abs(g);
  for (double g : store.get("smpl_head.transl.bias").grad.span()) transl_grad += std::abs(g);
  EXPECT_GT(pose_grad, 0);
  EXPECT_GT(transl_grad, 0);
}

// ---- root-relative joint term ----------------------------------------------------------------------------------

// 6D of axis-angle poses [Q, 72] (24 joints each).
Tensord pose6d_of(const Tensord& aa) {
  const Index Q = aa.shape()[0];
  Tensord out(Shape{Q, 144});
  for (Index q = 0; q < Q; ++q)
    for (Index j = 0; j < 24; ++j) {
      const geom::Vector6d x = geom::matrix_to_rot6d(geom::axis_angle_to_matrix(
          Eigen::Vector3d(aa[q * 72 + j * 3], aa[q * 72 + j * 3 + 1], aa[q * 72 + j * 3 + 2])));
      for (int a = 0; a < 6; ++a) out[q * 144 + j * 6 + a] = x[a];
    }
  return out;
}

TEST(RootRelativeJointLoss, IgnoresThePredictedRootAndTranslationAndVanishesAtTheTruth) {
  const BodyModel<double> model(make_test_body());
  const Index Q = 2;
  const Tensord aa = ad::random_tensor(Shape{Q, 72}, 51, -0.4, 0.4), betas = ad::random_tensor(Shape{Q, 10}, 52),
                scale = ad::random_tensor(Shape{Q, 1}, 53, 0.5, 1.5),
                transl = ad::random_tensor(Shape{Q, 3}, 54, -3, 3);
  // The truth: the true pose (root included), translated; joints relative to the pelvis.
  Taped tape;
  const BodyOutputs<double> truth = body_forward(
      model, BodyInputs<double>{tape.constant(aa), tape.constant(betas), tape.constant(transl), tape.constant(scale)});
  Tensord target(Shape{Q * 24, 3}), root6d(Shape{Q, 6});
  for (Index q = 0; q < Q; ++q)
    for (Index j = 0; j < 24; ++j)
      for (int a = 0; a < 3; ++a)
        target[(q * 24 + j) * 3 + a] = truth.joints.value()[q * 72 + j * 3 + a] - truth.joints.value()[q * 72 + a];
  Tensord pred = pose6d_of(aa);
  for (Index q = 0; q < Q; ++q)
    for (int a = 0; a < 6; ++a) root6d[q * 6 + a] = pred[q * 144 + a];
  // A wrong predicted root: the term only sees the body pose, betas and scale.
  const Tensord wrong = pose6d_of(ad::random_tensor(Shape{Q, 72}, 55, -2, 2));
  for (Index q = 0; q < Q; ++q)
    for (int a = 0; a < 6; ++a) pred[q * 144 + a] = wrong[q * 144 + a];
  const Vard x = tape.constant(pred);
  const Vard L = root_relative_joint_loss(model, x, tape.constant(betas), tape.constant(scale), root6d, target);
  EXPECT_NEAR(L.value()[0], 1e-4, 1e-9);  // √(0 + 1e-8) at every joint
  // Another body pose is penalised.
  Tensord bent = pred;
  bent[0 * 144 + 5 * 6 + 1] += 0.3;  // a knee
  const Vard Lb =
      root_relative_joint_loss(model, tape.constant(bent), tape.constant(betas), tape.constant(scale), root6d, target);
  EXPECT_GT(Lb.value()[0], 1e-3);
}

TEST(RootRelativeJointLoss, GradientsAndNoneIntoTheRoot) {
  const BodyModel<double> model(make_test_body());
  const Index Q = 1;  // the checker runs the body model twice per input element
  Tensord pose = pose6d_of(ad::random_tensor(Shape{Q, 72}, 61, -0.5, 0.5));
  const Tensord noise = ad::random_tensor(Shape{Q, 144}, 62, -0.05, 0.05);
  for (Index k = 0; k < pose.numel(); ++k) pose[k] += noise[k];
  const Tensord full = pose6d_of(ad::random_tensor(Shape{Q, 72}, 63, -1, 1));
  Tensord root6d(Shape{Q, 6});
  for (Index q = 0; q < Q; ++q)
    for (int a = 0; a < 6; ++a) root6d[q * 6 + a] = full[q * 144 + a];
  const Tensord target = ad::random_tensor(Shape{Q * 24, 3}, 64, -0.5, 0.5);
  const auto fn = [&](Taped&, std::span<const Vard> in) {
    return root_relative_joint_loss(model, in[0], in[1], in[2], root6d, target);
  };
  const ad::GradCheckResult r = ad::check_gradients(
      fn, {pose, ad::random_tensor(Shape{Q, 10}, 65), ad::random_tensor(Shape{Q, 1}, 66, 0.5, 1.5)});
  EXPECT_TRUE(r.ok) << r.report;
  Taped tape;
  const Vard x = tape.input(pose);
  const Tensord b = ad::random_tensor(Shape{Q, 10}, 65), sc = ad::random_tensor(Shape{Q, 1}, 66, 0.5, 1.5);
  tape.backward(root_relative_joint_loss(model, x, tape.constant(b), tape.constant(sc), root6d, target));
  double root = 0, body = 0;
  for (Index q = 0; q < Q; ++q)
    for (Index k = 0; k < 144; ++k) (k < 6 ? root : body) += std::abs(x.grad()[q * 144 + k]);
  EXPECT_EQ(root, 0.0);
  EXPECT_GT(body, 0.0);
  Taped t2;
  const Tensord one(Shape{Q, 1});
  EXPECT_THAT(
      [&] {
        root_relative_joint_loss(model, t2.input(pose), Vard(), t2.constant(one), root6d, Tensord(Shape{Q * 23, 3}));
      },
      ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("target")));
}

// The root term against the angle it stands for: (1 − cos θ)/2 for a known rotation θ about a random axis.
// A rotation term on pose6d [Q, 144] with fixed targets: the gradient of its value at `pose` reaches the root's
// 6D (the first 6 of each row) exactly when `root_has_gradient` and the body joints' exactly when not, and on
// unnormalised 6D input (the head's raw outputs: 1.3·pose + noise) it passes the finite-difference check.
void expect_rotation_term_gradients(const std::function<Vard(const Vard&)>& term, const Tensord& pose,
                                    bool root_has_gradient, std::uint64_t seed) {
  const Index Q = pose.shape()[0];
  Taped tape;
  const Vard x = tape.input(pose);
  tape.backward(term(x));
  double root = 0, body = 0;
  for (Index q = 0; q < Q; ++q)
    for (Index k = 0; k < 144; ++k) (k < 6 ? root : body) += std::abs(x.grad()[q * 144 + k]);
  EXPECT_EQ(root > 0, root_has_gradient) << "root gradient " << root;
  EXPECT_EQ(body > 0, !root_has_gradient) << "body gradient " << body;
  Tensord raw = pose;
  const Tensord noise = ad::random_tensor(Shape{Q, 144}, seed, -0.3, 0.3);
  for (Index k = 0; k < raw.numel(); ++k) raw[k] = 1.3 * raw[k] + noise[k];
  const ad::GradCheckResult r =
      ad::check_gradients([&](Taped&, std::span<const Vard> in) { return term(in[0]); }, {raw});
  EXPECT_TRUE(r.ok) << r.report;
}

TEST(RootOrientationLoss, IsHalfOneMinusCosineOfTheAngleAndTouchesOnlyTheRoot) {
  const Index Q = 3;
  const double angles[Q] = {0.0, 0.7, 3.0};
  Tensord pose = pose6d_of(ad::random_tensor(Shape{Q, 72}, 71, -1.5, 1.5)), target(Shape{Q, 9});
  std::mt19937_64 rng(72);
  std::normal_distribution<double> n01;
  double expected = 0;
  for (Index q = 0; q < Q; ++q) {
    geom::Vector6d x;
    for (int a = 0; a < 6; ++a) x[a] = pose[q * 144 + a];
    const Eigen::Matrix3d R = geom::rot6d_to_matrix(x);
    const Eigen::Vector3d axis = Eigen::Vector3d(n01(rng), n01(rng), n01(rng)).normalized();
    const Eigen::Matrix3d Rt = R * geom::axis_angle_to_matrix(Eigen::Vector3d(angles[q] * axis));
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) target[q * 9 + a * 3 + b] = Rt(a, b);
    expected += (1 - std::cos(angles[q])) / 2 / double(Q);
  }
  Taped tape;
  EXPECT_NEAR(root_orientation_loss(tape.input(pose), target).value()[0], expected, 1e-12);
  expect_rotation_term_gradients([&](const Vard& x) { return root_orientation_loss(x, target); }, pose, true, 73);
  Taped t2;
  EXPECT_THAT(
      [&] {
        root_orientation_loss(t2.input(pose), Tensord(Shape{Q, 6}));
      },
      ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("target")));
  const Tensord short_pose(Shape{Q, 6});
  EXPECT_THAT([&] { root_orientation_loss(t2.input(short_pose), target); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("pose6d")));
}

// The body pose term: (1 − cos θ_j)/2 averaged over the 23 body joints of each person, for known rotations θ_j
// between each joint's decoded rotation and its target; nothing reaches the root.
TEST(BodyPoseLoss, IsTheMeanHalfOneMinusCosineOverTheBodyJointsAndSparesTheRoot) {
  const Index Q = 2, B = kNumJoints - 1;
  Tensord pose = pose6d_of(ad::random_tensor(Shape{Q, 72}, 81, -1.5, 1.5)), target(Shape{Q, 9 * B});
  std::mt19937_64 rng(82);
  std::normal_distribution<double> n01;
  std::uniform_real_distribution<double> angle(0.0, 3.1);
  double expected = 0;
  for (Index q = 0; q < Q; ++q)
    for (Index j = 0; j < B; ++j) {
      geom::Vector6d x;
      for (int a = 0; a < 6; ++a) x[a] = pose[q * 144 + 6 * (j + 1) + a];
      const double th = angle(rng);
      const Eigen::Vector3d axis = Eigen::Vector3d(n01(rng), n01(rng), n01(rng)).normalized();
      const Eigen::Matrix3d Rt = geom::axis_angle_to_matrix(Eigen::Vector3d(th * axis)) * geom::rot6d_to_matrix(x);
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) target[q * 9 * B + 9 * j + a * 3 + b] = Rt(a, b);
      expected += (1 - std::cos(th)) / 2 / double(Q * B);
    }
  Taped tape;
  EXPECT_NEAR(body_pose_loss(tape.input(pose), target).value()[0], expected, 1e-12);
  expect_rotation_term_gradients([&](const Vard& x) { return body_pose_loss(x, target); }, pose, false, 83);
  // At the truth the term and its gradient vanish.
  Taped t0;
  Tensord truth(Shape{Q, 9 * B});
  for (Index q = 0; q < Q; ++q)
    for (Index j = 0; j < B; ++j) {
      geom::Vector6d x6;
      for (int a = 0; a < 6; ++a) x6[a] = pose[q * 144 + 6 * (j + 1) + a];
      const Eigen::Matrix3d R = geom::rot6d_to_matrix(x6);
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) truth[q * 9 * B + 9 * j + a * 3 + b] = R(a, b);
    }
  EXPECT_NEAR(body_pose_loss(t0.input(pose), truth).value()[0], 0.0, 1e-14);
  Taped t2;
  EXPECT_THAT(
      [&] {
        body_pose_loss(t2.input(pose), Tensord(Shape{Q, 9}));
      },
      ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("[Q, 207]")));
  const Tensord short_pose(Shape{Q, 6});
  EXPECT_THAT([&] { body_pose_loss(t2.input(short_pose), target); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("pose6d")));
}

}  // namespace
}  // namespace mvhr::smpl
