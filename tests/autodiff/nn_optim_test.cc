// nn layers, optimisers against hand-computed updates, clipping, schedules, and checkpoints.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include "autodiff/checkpoint.h"
#include "autodiff/gradcheck.h"
#include "autodiff/nn.h"
#include "autodiff/ops.h"
#include "autodiff/optim.h"

namespace mvhr::ad {
namespace {

namespace fs = std::filesystem;

std::string temp_path(const std::string& name) {
  fs::path dir = fs::temp_directory_path() / ("mvhr_nn_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return (dir / name).string();
}

TEST(Nn, InitIsSeededPerNameAndHasTheRightScale) {
  ParameterStore<double> a, b;
  Linear<double> la(a, "enc", 400, 300, true, Init::kKaimingUniform, 5);
  Linear<double> extra(b, "other", 3, 3, true, Init::kKaimingUniform, 5);  // created first in b
  Linear<double> lb(b, "enc", 400, 300, true, Init::kKaimingUniform, 5);
  EXPECT_EQ(a.get("enc.weight").value.span()[17], b.get("enc.weight").value.span()[17]);
  // Kaiming uniform: U(±√(6/in)) has variance 2/in.
  const Tensord& w = a.get("enc.weight").value;
  double var = 0;
  for (Index i = 0; i < w.numel(); ++i) var += w[i] * w[i];
  var /= double(w.numel());
  EXPECT_NEAR(var, 2.0 / 400, 0.05 * 2.0 / 400);
  EXPECT_EQ(a.get("enc.bias").value[0], 0.0);
  EXPECT_THROW(Linear<double>(a, "enc", 4, 4), std::invalid_argument);  // duplicate names
}

TEST(Nn, MlpForwardMatchesManualComposition) {
  ParameterStore<double> store;
  MlpSpec spec{{3, 5, 2}, Activation::kTanh, Activation::kSigmoid};
  Mlp<double> mlp(store, "head", spec, 1);
  EXPECT_EQ(store.size(), 4u);
  Tensord x = random_tensor(Shape{4, 3}, 9);
  Taped tape;
  Vard y = mlp.forward(tape, tape.constant(x));
  const auto& W0 = store.get("head.layers.0.weight").value;
  const auto& b0 = store.get("head.layers.0.bias").value;
  const auto& W1 = store.get("head.layers.1.weight").value;
  const auto& b1 = store.get("head.layers.1.bias").value;
  for (int r = 0; r < 4; ++r)
    for (int o = 0; o < 2; ++o) {
      double z = b1[o];
      for (int h = 0; h < 5; ++h) {
        double a = b0[h];
        for (int i = 0; i < 3; ++i) a += W0[h * 3 + i] * x[r * 3 + i];
        z += W1[o * 5 + h] * std::tanh(a);
      }
      EXPECT_NEAR(y.value()[r * 2 + o], 1 / (1 + std::exp(-z)), 1e-14);
    }
  MlpSpec bad{{3}};
  EXPECT_THAT(bad.validate(), ::testing::HasSubstr("at least"));
}

TEST(Optim, AdamMatchesHandComputedSteps) {
  Parameter<double> p("w", Tensord(Shape{1}, {1.0}));
  Adam<double> adam({&p}, {});
  // Two steps with gradient 0.5 then -1, lr 0.1.
  const double b1 = 0.9, b2 = 0.999, eps = 1e-8;
  double m = 0, v = 0, w = 1;
  const double grads[2] = {0.5, -1.0};
  for (int t = 1; t <= 2; ++t) {
    p.grad[0] = grads[t - 1];
    adam.step(0.1);
    m = b1 * m + (1 - b1) * grads[t - 1];
    v = b2 * v + (1 - b2) * grads[t - 1] * grads[t - 1];
    w -= 0.1 * (m / (1 - std::pow(b1, t))) / (std::sqrt(v / (1 - std::pow(b2, t))) + eps);
    EXPECT_NEAR(p.value[0], w, 1e-15);
  }
  EXPECT_EQ(adam.steps_taken(), 2);
}

TEST(Optim, AdamWDecaysDecoupled) {
  Parameter<double> p("w", Tensord(Shape{1}, {2.0}));
  AdamOptions o;
  o.weight_decay = 0.5;
  o.decoupled = true;
  Adam<double> adamw({&p}, o);
  p.grad[0] = 0;  // zero gradient: only the decay acts, p ← p (1 − lr·wd)
  adamw.step(0.1);
  EXPECT_NEAR(p.value[0], 2.0 * (1 - 0.05), 1e-15);
}

TEST(Optim, SgdMomentumAndNesterov) {
  Parameter<double> p("w", Tensord(Shape{1}, {1.0}));
  SgdOptions o;
  o.momentum = 0.9;
  Sgd<double> sgd({&p}, o);
  p.grad[0] = 1;
  sgd.step(0.1);  // b = 1, w = 0.9
  p.grad[0] = 1;
  sgd.step(0.1);  // b = 1.9, w = 0.71
  EXPECT_NEAR(p.value[0], 0.71, 1e-15);
  Parameter<double> q("w", Tensord(Shape{1}, {1.0}));
  o.nesterov = true;
  Sgd<double> nes({&q}, o);
  q.grad[0] = 1;
  nes.step(0.1);  // b = 1, g = 1 + 0.9 = 1.9, w = 0.81
  EXPECT_NEAR(q.value[0], 0.81, 1e-15);
  SgdOptions bad;
  bad.nesterov = true;
  EXPECT_THROW(Sgd<double>({&q}, bad), std::invalid_argument);
}

TEST(Optim, FrozenParametersDoNotMove) {
  Parameter<double> p("w", Tensord(Shape{2}, {1.0, 2.0}));
  p.requires_grad = false;
  p.grad.fill(1);
  Adam<double> adam({&p});
  adam.step(0.1);
  EXPECT_EQ(p.value[0], 1.0);
}

TEST(Optim, ClipGradNormScalesToMaxNorm) {
  Parameter<double> a("a", Tensord(Shape{2}, {0, 0})), b("b", Tensord(Shape{1}, {0}));
  a.grad[0] = 3;
  a.grad[1] = 0;
  b.grad[0] = 4;
  EXPECT_NEAR(clip_grad_norm<double>({&a, &b}, 1.0), 5.0, 1e-15);
  EXPECT_NEAR(std::hypot(std::hypot(a.grad[0], a.grad[1]), b.grad[0]), 1.0, 1e-6);
  EXPECT_NEAR(clip_grad_norm<double>({&a, &b}, 10.0), 1.0, 1e-6);  // below the limit: unchanged
  b.grad[0] = NAN;
  EXPECT_FALSE(std::isfinite(clip_grad_norm<double>({&a, &b}, 1.0)));
}

TEST(Optim, LrSchedules) {
  LrSchedule s;
  s.base_lr = 1.0;
  s.warmup_steps = 4;
  EXPECT_NEAR(s.at(0), 0.25, 1e-15);
  EXPECT_NEAR(s.at(3), 1.0, 1e-15);
  EXPECT_NEAR(s.at(100), 1.0, 1e-15);
  s.kind = ScheduleKind::kStep;
  s.step_size = 10;
  s.gamma = 0.5;
  EXPECT_NEAR(s.at(4 + 9), 1.0, 1e-15);
  EXPECT_NEAR(s.at(4 + 10), 0.5, 1e-15);
  EXPECT_NEAR(s.at(4 + 25), 0.25, 1e-15);
  s.kind = ScheduleKind::kCosine;
  s.total_steps = 104;
  s.min_lr = 0.1;
  EXPECT_NEAR(s.at(4), 1.0, 1e-15);
  EXPECT_NEAR(s.at(54), 0.55, 1e-12);
  EXPECT_NEAR(s.at(104), 0.1, 1e-12);
  EXPECT_NEAR(s.at(1000), 0.1, 1e-12);
  EXPECT_EQ(s.validate(), "");
  s.total_steps = 2;
  EXPECT_THAT(s.validate(), ::testing::HasSubstr("total_steps = 2"));
}

// Training converges on a small regression problem (the whole stack together; the gradients themselves are
// verified by the gradient checker elsewhere).
TEST(Optim, MlpFitsASmoothFunction) {
  ParameterStore<float> store;
  Mlp<float> mlp(store, "f", MlpSpec{{2, 32, 32, 1}, Activation::kTanh}, 3);
  Adam<float> adam(store.all());
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(-1, 1);
  Tensorf x(Shape{256, 2}), t(Shape{256, 1});
  for (Index i = 0; i < 256; ++i) {
    x[2 * i] = u(rng);
    x[2 * i + 1] = u(rng);
    t[i] = std::sin(3 * x[2 * i]) * x[2 * i + 1];
  }
  Tapef tape;
  float first = 0, last = 0;
  for (int step = 0; step < 400; ++step) {
    tape.reset();
    adam.zero_grad();
    Varf loss = mse_loss(mlp.forward(tape, tape.constant(x)), tape.constant(t));
    tape.backward(loss);
    adam.step(3e-3);
    if (step == 0) first = loss.item();
    last = loss.item();
  }
  EXPECT_LT(last, 0.05f * first);
}

TEST(Checkpoint, RoundTripRestoresParametersAndOptimiserExactly) {
  ParameterStore<float> store;
  Mlp<float> mlp(store, "m", MlpSpec{{3, 4, 2}}, 1);
  Adam<float> adam(store.all());
  for (Parameter<float>* p : store.all()) p->grad.fill(0.25f);
  adam.step(0.01);
  Checkpoint c;
  save_parameters(c, store);
  save_optimizer(c, adam);
  c.meta["trainer"] = {{"step", 17}};
  const std::string path = temp_path("rt.ckpt");
  c.save(path);

  ParameterStore<float> store2;
  Mlp<float> mlp2(store2, "m", MlpSpec{{3, 4, 2}}, 99);  // different init
  Adam<float> adam2(store2.all());
  Checkpoint l = Checkpoint::load(path);
  load_parameters_strict(l, store2);
  load_optimizer(l, adam2);
  EXPECT_EQ(l.meta["trainer"]["step"], 17);
  EXPECT_EQ(adam2.steps_taken(), 1);
  for (std::size_t k = 0; k < store.size(); ++k) {
    const auto &a = store.all()[k]->value, &b = store2.all()[k]->value;
    EXPECT_EQ(std::memcmp(a.data(), b.data(), sizeof(float) * std::size_t(a.numel())), 0);
  }
  auto s1 = adam.state_tensors(), s2 = adam2.state_tensors();
  ASSERT_EQ(s1.size(), s2.size());
  for (std::size_t k = 0; k < s1.size(); ++k)
    EXPECT_EQ(
        std::memcmp(s1[k].second->data(), s2[k].second->data(), sizeof(float) * std::size_t(s1[k].second->numel())), 0);
  EXPECT_FALSE(fs::exists(path + ".tmp." + std::to_string(::getpid())));
}

TEST(Checkpoint, MismatchesNameTheTensor) {
  ParameterStore<float> store;
  Linear<float> l(store, "enc", 3, 4);
  Checkpoint c;
  save_parameters(c, store);
  const std::string path = temp_path("mm.ckpt");
  c.save(path);
  Checkpoint loaded = Checkpoint::load(path);

  ParameterStore<float> wrong_shape;
  Linear<float> l2(wrong_shape, "enc", 3, 5);
  try {
    load_parameters_strict(loaded, wrong_shape);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("'param/enc.weight' has shape [4, 3], expected [5, 3]"));
    EXPECT_THAT(e.what(), ::testing::HasSubstr(path));
  }
  ParameterStore<float> more;
  Linear<float> l3(more, "enc", 3, 4);
  Linear<float> l4(more, "dec", 4, 2);
  EXPECT_THROW(load_parameters_strict(loaded, more), std::runtime_error);  // 'dec.weight' missing
  InitFromReport rep = init_from(loaded, more);                            // parameters-only: fine
  EXPECT_THAT(rep.loaded, ::testing::ElementsAre("enc.weight", "enc.bias"));
  EXPECT_THAT(rep.new_in_model, ::testing::ElementsAre("dec.weight", "dec.bias"));
  EXPECT_TRUE(rep.unused_in_checkpoint.empty());
  EXPECT_EQ(std::memcmp(more.get("enc.weight").value.data(), store.get("enc.weight").value.data(), 48), 0);
  ParameterStore<float> fewer;
  EXPECT_TRUE(init_from(loaded, fewer).unused_in_checkpoint.size() == 2);
}

TEST(Checkpoint, CorruptAndTruncatedFilesAreRejected) {
  ParameterStore<float> store;
  Linear<float> l(store, "enc", 3, 4);
  Checkpoint c;
  save_parameters(c, store);
  const std::string path = temp_path("bad.ckpt");
  c.save(path);
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  auto write = [&](const std::string& b) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(b.data(), std::streamsize(b.size()));
  };
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x10;
  write(flipped);
  EXPECT_THAT([&] { Checkpoint::load(path); },
              ::testing::ThrowsMessage<std::runtime_error>(::testing::HasSubstr("CRC-32")));
  write(bytes.substr(0, bytes.size() - 9));
  EXPECT_THROW(Checkpoint::load(path), std::runtime_error);
  write("hello world, not a checkpoint at all");
  EXPECT_THAT([&] { Checkpoint::load(path); },
              ::testing::ThrowsMessage<std::runtime_error>(::testing::HasSubstr("not an mvhr checkpoint")));
  EXPECT_THAT([&] { Checkpoint::load(path + ".missing"); },
              ::testing::ThrowsMessage<std::runtime_error>(::testing::HasSubstr(".missing")));
}

}  // namespace
}  // namespace mvhr::ad

namespace mvhr::ad {
namespace {

TEST(Checkpoint, TrainerStateRoundTrip) {
  std::mt19937_64 rng(42);
  for (int i = 0; i < 10; ++i) rng();
  TrainerState st;
  st.step = 1234;
  st.rng["batch"] = rng_state(rng);
  st.data_cursor = 7;
  st.data_order = {3, 1, 2, 0};
  st.schedule = {{"kind", "cosine"}, {"base_lr", 0.001}};
  st.extra = {{"best_val", 0.5}};
  Checkpoint c;
  save_trainer_state(c, st);
  const std::string path = temp_path("trainer.ckpt");
  c.save(path);
  const TrainerState back = load_trainer_state(Checkpoint::load(path));
  EXPECT_EQ(back, st);
  std::mt19937_64 restored = rng_from_state(back.rng.at("batch"));
  EXPECT_EQ(restored(), rng());  // the stream continues where it was saved
  EXPECT_THROW(rng_from_state("not a state"), std::invalid_argument);
  Checkpoint empty;
  EXPECT_THAT([&] { load_trainer_state(empty); },
              ::testing::ThrowsMessage<std::runtime_error>(::testing::HasSubstr("meta.trainer")));
}

}  // namespace
}  // namespace mvhr::ad
