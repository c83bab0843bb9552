#include "bench/autodiff/autodiff_cases.h"

#include <random>
#include <stdexcept>

#include "autodiff/nn.h"
#include "autodiff/ops.h"
#include "autodiff/optim.h"
#include "geom/kinematics.h"
#include "geom/rotation.h"

namespace mvhr::bench {

using namespace mvhr::ad;

namespace {

Tensorf random_normal(const Shape& s, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> n(0.f, 1.f);
  Tensorf t(s);
  for (Index i = 0; i < t.numel(); ++i) t[i] = n(rng);
  return t;
}

// MLP 128 → 256 → 256 → 64 (ReLU), MSE to a random target, Adam (lr 1e-3): as the references.
struct MlpCase {
  ParameterStore<float> store;
  Mlp<float> mlp;
  Adam<float> adam;
  Tensorf x, target;
  Tapef tape;
  bool train;
  MlpCase(Index batch, bool train_)
      : mlp(store, "mlp", MlpSpec{{128, 256, 256, 64}, Activation::kRelu, Activation::kNone}, 0),
        adam(store.all()),
        x(random_normal(Shape{batch, 128}, 1)),
        target(random_normal(Shape{batch, 64}, 2)),
        train(train_) {}
  void step() {
    tape.reset();
    if (!train) {
      auto guard = tape.no_grad();
      mlp.forward(tape, tape.constant(x));
      return;
    }
    adam.zero_grad();
    Varf loss = mse_loss(mlp.forward(tape, tape.constant(x)), tape.constant(target));
    tape.backward(loss);
    adam.step(1e-3);
  }
};

// Prototype contrastive loss on N L2-normalised D-d embeddings with K labels:
// loss = mean_i −log softmax_k(e_i·u_k)[y_i], u_k = mean of the e_i labelled k (differentiable).
struct ContrastiveCase {
  Tensorf raw;
  std::vector<std::int32_t> labels;
  Tapef tape;
  bool train;
  ContrastiveCase(Index n, Index d, int k, bool train_) : raw(random_normal(Shape{n, d}, 3)), train(train_) {
    std::mt19937_64 rng(4);
    labels.resize(std::size_t(n));
    for (auto& l : labels) l = std::int32_t(rng() % std::uint64_t(k));
  }
  void step() {
    tape.reset();
    Varf x = tape.input(raw, train);
    Varf e = l2_normalize_rows(x);
    Varf u = segment_mean(e, labels, 4);
    Varf loss = cross_entropy(matmul(e, u, false, true), labels);
    if (train) tape.backward(loss);
  }
};

// 6D → rotation and the 24-joint SMPL chain for B bodies; loss = mean(posed²) + mean(A_t²) + mean(G_R²).
struct FkCase {
  Tensorf rot6d, joints;
  Tapef tape;
  int bodies;
  bool train;
  FkCase(int b, bool train_)
      : rot6d(random_normal(Shape{Index(b) * 24, 6}, 5)),
        joints(random_normal(Shape{Index(b) * 24, 3}, 6)),
        bodies(b),
        train(train_) {}
  void step() {
    tape.reset();
    Varf r6 = tape.input(rot6d, train), j = tape.input(joints, train);
    Varf R = geom::rot6d_to_matrix(r6);
    Varf G = geom::forward_kinematics(R, j, std::span<const int>(geom::kSmplParents, 24), bodies);
    Varf A = geom::skinning_transforms(G, j);
    const Shape s3{Index(bodies) * 24, 3, 4};
    Varf G3 = reshape(G, s3), A3 = reshape(A, s3);
    Varf loss = mean(square(slice(G3, 2, 3, 4))) + mean(square(slice(A3, 2, 3, 4))) + mean(square(slice(G3, 2, 0, 3)));
    if (train) tape.backward(loss);
  }
};

template <class C>
std::function<void()> wrap(std::shared_ptr<C> c) {
  return [c] { c->step(); };
}

}  // namespace

std::vector<std::string> autodiff_case_names() {
  return {"mlp65536_forward",       "mlp65536_train", "mlp200000_train", "contrastive50000_forward",
          "contrastive50000_train", "fk64_forward",   "fk64_train"};
}

std::function<void()> make_autodiff_case(const std::string& name) {
  if (name == "mlp65536_forward") return wrap(std::make_shared<MlpCase>(65536, false));
  if (name == "mlp65536_train") return wrap(std::make_shared<MlpCase>(65536, true));
  if (name == "mlp200000_train") return wrap(std::make_shared<MlpCase>(200000, true));
  if (name == "contrastive50000_forward") return wrap(std::make_shared<ContrastiveCase>(50000, 16, 4, false));
  if (name == "contrastive50000_train") return wrap(std::make_shared<ContrastiveCase>(50000, 16, 4, true));
  if (name == "fk64_forward") return wrap(std::make_shared<FkCase>(64, false));
  if (name == "fk64_train") return wrap(std::make_shared<FkCase>(64, true));
  std::string known;
  for (const auto& n : autodiff_case_names()) known += (known.empty() ? "" : ", ") + n;
  throw std::invalid_argument("unknown autodiff benchmark case '" + name + "' (known: " + known + ")");
}

}  // namespace mvhr::bench
