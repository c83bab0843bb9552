#include "bench/smpl/smpl_cases.h"

#include <memory>
#include <random>
#include <stdexcept>

#include "autodiff/ops.h"
#include "smpl/lbs.h"
#include "smpl/test_body.h"

namespace mvhr::bench {

namespace {

using namespace mvhr::ad;

const smpl::BodyModel<float>& bench_model() {
  static const smpl::BodyModel<float> model(smpl::make_random_model(6890, 10, 2026));
  return model;
}

struct LbsCase {
  const smpl::BodyModel<float>& model = bench_model();
  Tensorf pose6d, betas, transl, scale;
  Tapef tape;
  bool train;
  LbsCase(int persons, bool train_) : train(train_) {
    std::mt19937_64 rng(7);
    std::normal_distribution<float> n(0, 1);
    pose6d = Tensorf(Shape{persons, 144});
    for (Index p = 0; p < persons; ++p)
      for (Index j = 0; j < 24; ++j)
        for (Index i = 0; i < 6; ++i) pose6d[(p * 24 + j) * 6 + i] = (i == 0 || i == 4 ? 1.0f : 0.0f) + 0.3f * n(rng);
    betas = Tensorf(Shape{persons, 10});
    for (auto& x : betas.span()) x = n(rng);
    transl = Tensorf(Shape{persons, 3});
    for (auto& x : transl.span()) x = n(rng);
    scale = Tensorf::full(Shape{persons, 1}, 1.1f);
  }
  void step() {
    tape.reset();
    const smpl::BodyOutputs<float> o = smpl::body_forward(model, {tape.input(pose6d, train), tape.input(betas, train),
                                                                  tape.input(transl, train), tape.input(scale, train)});
    Varf loss = mean(square(o.vertices)) + mean(square(o.joints));
    if (train) tape.backward(loss);
  }
};

}  // namespace

std::vector<std::string> smpl_case_names() {
  return {"lbs_p1_forward", "lbs_p4_forward", "lbs_p16_forward", "lbs_p1_train", "lbs_p4_train", "lbs_p16_train"};
}

std::function<void()> make_smpl_case(const std::string& name) {
  for (int p : {1, 4, 16})
    for (bool train : {false, true})
      if (name == "lbs_p" + std::to_string(p) + (train ? "_train" : "_forward")) {
        auto c = std::make_shared<LbsCase>(p, train);
        return [c] { c->step(); };
      }
  std::string known;
  for (const auto& n : smpl_case_names()) known += (known.empty() ? "" : ", ") + n;
  throw std::invalid_argument("unknown smpl benchmark case '" + name + "' (known: " + known + ")");
}

}  // namespace mvhr::bench
