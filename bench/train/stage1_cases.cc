#include "bench/train/stage1_cases.h"

#include <filesystem>
#include <memory>
#include <stdexcept>

#include "scene/synth.h"
#include "smpl/test_body.h"
#include "train/stage1.h"

namespace mvhr::bench {

namespace {

struct Stage1Case {
  train::Stage1Options options;
  train::Stage1Scene scene;
  ad::ParameterStore<float> store;
  fusion::GaussianHead<float> head;
  ad::Tapef tape;
  bool backward;
  explicit Stage1Case(bool backward_) : backward(backward_) {
    scene::SynthOptions so;
    so.min_persons = so.max_persons = 2;
    so.seed = 2026;
    const std::string dir = (std::filesystem::temp_directory_path() / "mvhr_bench_stage1_scene").string();
    std::filesystem::remove_all(dir);
    scene::write_bundle(dir, scene::generate_scene(so, smpl::make_test_body(), 0));
    scene = train::make_stage1_scene(train::load_scene_sample(dir, options.data, options.model.fusion));
    std::filesystem::remove_all(dir);
    head = fusion::GaussianHead<float>(store, "gaussian_head", scene.f.cols(), options.model.head,
                                       options.model.fusion.sigma, 0);
  }
  void step() { train::stage1_step(tape, head, scene, options, backward); }
};

}  // namespace

std::vector<std::string> stage1_case_names() { return {"stage1_forward_v4_256", "stage1_step_v4_256"}; }

std::function<void()> make_stage1_case(const std::string& name) {
  if (name == "stage1_forward_v4_256" || name == "stage1_step_v4_256") {
    auto c = std::make_shared<Stage1Case>(name == "stage1_step_v4_256");
    return [c] { c->step(); };
  }
  throw std::invalid_argument("unknown stage1 benchmark case '" + name +
                              "' (known: stage1_forward_v4_256, stage1_step_v4_256)");
}

}  // namespace mvhr::bench
