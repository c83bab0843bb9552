// The training scenes of stages 1 and 2 (train/loop_scenes.h): byte-coded tensors read back bit for bit, every kept
// field through the layout and back, a step on the loop's fields alone equal to one on the whole scene, training
// from the cache equal to training in memory (and a second run reading every scene), the key's sensitivity, a
// corrupt entry prepared again, and the reader's memory bound.
#include "train/loop_scenes.h"

#include <sys/stat.h>

#include <cmath>
#include <cstring>
#include <random>

#include "tests/train/stage3_fixture.h"
#include "train/byte_layout.h"
#include "train/model_spec.h"

namespace mvhr::train {
namespace {

bool same_bits(const Tensorf& a, const Tensorf& b) {
  return a.shape() == b.shape() &&
         (a.numel() == 0 || std::memcmp(a.data(), b.data(), std::size_t(a.numel()) * sizeof(float)) == 0);
}

Tensorf coded_round_trip(const Tensorf& t, std::size_t* bytes = nullptr) {
  layout::Out o;
  layout::put_coded(o, t);
  if (bytes) *bytes = o.bytes.size();
  layout::In in(o.bytes, "coded");
  Tensorf back = layout::get_coded(in);
  EXPECT_TRUE(in.done());
  return back;
}

TEST(LoopScenes, CodedTensorsReadBackBitForBit) {
  const Index n = 300;
  Tensorf image(ad::Shape{n, 3}), mask(ad::Shape{n, 1}), other(ad::Shape{n, 1});
  for (Index i = 0; i < image.numel(); ++i) image[i] = float((i * 37) % 256) / 255.f;  // as an 8-bit image is read
  for (Index i = 0; i < n; ++i) mask[i] = float(i % 3 == 0), other[i] = 0.001f * float(i);
  std::size_t b_image = 0, b_mask = 0, b_other = 0;
  EXPECT_TRUE(same_bits(coded_round_trip(image, &b_image), image));
  EXPECT_TRUE(same_bits(coded_round_trip(mask, &b_mask), mask));
  EXPECT_TRUE(same_bits(coded_round_trip(other, &b_other), other));
  EXPECT_LT(b_image, std::size_t(image.numel()) + 64) << "an 8-bit image takes a byte per value";
  EXPECT_LT(b_mask, std::size_t(mask.numel()) + 64) << "a 0/1 mask takes a byte per value";
  EXPECT_GE(b_other, std::size_t(other.numel()) * sizeof(float)) << "other values keep their floats";
  // Values a byte cannot hold exactly keep their floats: −0, 1/255 computed another way, above 255, NaN.
  Tensorf odd = image;
  for (float v : {-0.f, float(1.0 / 255.0 + 1e-9), 256.f, std::nanf("")}) {
    odd[7] = v;
    EXPECT_TRUE(same_bits(coded_round_trip(odd), odd)) << v;
  }
  const Tensorf empty;
  EXPECT_TRUE(same_bits(coded_round_trip(empty), empty));
  // A truncated blob names its source.
  layout::Out o;
  layout::put_coded(o, image);
  layout::In in(std::span<const char>(o.bytes.data(), o.bytes.size() - 5), "the/entry");
  EXPECT_THAT([&] { layout::get_coded(in); }, ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("the/entry")));
}

// The fixture's small options, 9 steps at a learning rate that moves the parameters, every step logged.
Stage2Options stage2_options(const std::string& out, const std::string& name) {
  const Fixture& f = fixture();
  Stage2Options o = tiny_stage2_options(f.data, f.stage1_ckpt, out, name);
  o.loss.ramp_steps = 3;
  o.train.steps = 9;
  o.train.lr = 1e-2;
  o.train.log_every = 1;
  return o;
}

Stage1Options stage1_options(const std::string& out, const std::string& name) {
  Stage1Options o = tiny_stage1_options(fixture().data, out, name);
  o.train.steps = 9;
  o.train.lr = 1e-2;
  o.train.log_every = 1;
  return o;
}

// A training scene of the fixture as stage 2 makes it (with the stage-1 checkpoint's model spec).
Stage2Scene whole_scene(const Stage2Options& o, std::string* name = nullptr) {
  const std::vector<std::string> names = read_split(o.data.dir, "train", 0);
  if (name) *name = names[0];
  const ModelSpec spec = stage_model_spec(o.model, 2, o.init_from);
  return make_stage2_scene(spec, o.data, o.data.dir + "/" + names[0], nullptr);
}

TEST(LoopScenes, TheLoopsFieldsSurviveTheLayout) {
  const Stage2Options o = stage2_options(tmp("loop_layout"), "l");
  const Stage2Scene whole = whole_scene(o);
  Stage2Scene kept = whole;
  keep_loop_fields(kept);
  EXPECT_EQ(kept.s1.sample.tokens.size(), 0) << "the token set's own copy is released";
  EXPECT_EQ(kept.s1.sample.views[0].geo.size(), 0) << "the backbone maps are released";
  const std::string bytes = serialize_loop_scene(kept);
  const Stage2Scene back = deserialize_stage2_scene(bytes, "entry");
  EXPECT_EQ(serialize_loop_scene(back), bytes);
  ASSERT_EQ(back.s1.sample.views.size(), whole.s1.sample.views.size());
  for (std::size_t v = 0; v < whole.s1.sample.views.size(); ++v) {
    const ViewData &a = whole.s1.sample.views[v], &b = back.s1.sample.views[v];
    EXPECT_TRUE(same_bits(a.image, b.image) && same_bits(a.mask, b.mask) && same_bits(a.valid, b.valid)) << v;
    EXPECT_EQ(a.valid_fraction, b.valid_fraction);
    EXPECT_TRUE(a.instances == b.instances);
    EXPECT_EQ(a.camera.R, b.camera.R);
    EXPECT_EQ(a.camera.fx, b.camera.fx);
  }
  EXPECT_TRUE(same_bits(whole.s1.f, back.s1.f) && same_bits(whole.s1.p, back.s1.p));
  EXPECT_EQ(whole.s1.sample.pair_i, back.s1.sample.pair_i);
  EXPECT_EQ(whole.samples.token, back.samples.token);
  EXPECT_EQ(whole.samples.view, back.samples.view);
  EXPECT_TRUE(whole.samples.g == back.samples.g);
  EXPECT_EQ(whole.labels3d, back.labels3d);
  EXPECT_EQ(whole.instance_pixels, back.instance_pixels) << "recomputed from the instance maps";
  // Stage 1's layout: the same fields without the instance maps.
  Stage1Scene s1 = whole.s1;
  keep_loop_fields(s1);
  EXPECT_EQ(s1.sample.views[0].instances.size(), 0);
  const std::string b1 = serialize_loop_scene(s1);
  EXPECT_EQ(serialize_loop_scene(deserialize_stage1_scene(b1, "entry")), b1);
  EXPECT_LT(b1.size(), bytes.size());
  // A payload cut short or with bytes after it names its source.
  for (const std::string& bad : {bytes.substr(0, bytes.size() / 2), bytes + "x"})
    EXPECT_THAT([&] { deserialize_stage2_scene(bad, "cache/scene_0.scene"); },
                ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("cache/scene_0.scene")));
}

// The loss and every gradient of a step on a scene cut to the loop's fields and read back from its bytes equal a
// step on the whole scene, value for value.
TEST(LoopScenes, AStepOnTheLoopsFieldsEqualsOneOnTheWholeScene) {
  const Stage2Options o2 = stage2_options(tmp("loop_step"), "s");
  const Stage2Scene whole = whole_scene(o2);
  Stage2Scene kept = whole;
  keep_loop_fields(kept);
  const Stage2Scene back = deserialize_stage2_scene(serialize_loop_scene(kept), "entry");
  const ModelSpec spec = stage_model_spec(o2.model, 2, o2.init_from);
  Stage2Model m(spec, whole.s1.f.cols(), whole.samples.g.cols(), 3);
  ad::init_from(ad::Checkpoint::load(o2.init_from), m.store);
  auto grads = [&](auto&& step) {
    for (ad::Parameter<float>* q : m.store.all()) q->grad = Tensorf(q->value.shape());
    const std::map<std::string, double> values = step();
    std::vector<float> g;
    for (ad::Parameter<float>* q : m.store.all()) g.insert(g.end(), q->grad.data(), q->grad.data() + q->grad.numel());
    return std::make_pair(values, g);
  };
  ad::Tapef tape;
  for (const double ramp : {0.0, 1.0}) {
    std::mt19937_64 r1(5), r2(5);
    const auto a = grads([&] { return stage2_step(tape, m, whole, o2, ramp, r1, true); });
    const auto b = grads([&] { return stage2_step(tape, m, back, o2, ramp, r2, true); });
    EXPECT_EQ(a.first, b.first) << "ramp " << ramp;
    EXPECT_EQ(a.second, b.second) << "ramp " << ramp;
    if (ramp > 0) {
      EXPECT_TRUE(a.first.count("iv")) << "the rendered-embedding terms ran";
    }
  }
  // Stage 1's step.
  Stage1Options o1 = stage1_options(tmp("loop_step"), "s");
  o1.model = spec;
  Stage1Scene s1 = whole.s1;
  keep_loop_fields(s1);
  const Stage1Scene b1 = deserialize_stage1_scene(serialize_loop_scene(s1), "entry");
  const auto a = grads([&] { return stage1_step(tape, m.head, whole.s1, o1, true); });
  const auto b = grads([&] { return stage1_step(tape, m.head, b1, o1, true); });
  EXPECT_EQ(a.first, b.first);
  EXPECT_EQ(a.second, b.second);
  EXPECT_GT(a.first.at("smooth"), 0) << "the neighbour graph was read";
}

// The parameters of `name` under `out` (param/ tensors).
std::map<std::string, std::vector<float>> params_of(const std::string& ckpt) {
  const ad::Checkpoint c = ad::Checkpoint::load(ckpt);
  std::map<std::string, std::vector<float>> out;
  for (const auto& [name, t] : c.tensors())
    if (name.rfind("param/", 0) == 0) {
      const Tensorf v = c.get<float>(name);
      out[name].assign(v.data(), v.data() + v.numel());
    }
  return out;
}

std::vector<fs::path> entries_under(const std::string& dir) {
  std::vector<fs::path> e;
  for (const auto& d : fs::recursive_directory_iterator(dir))
    if (d.path().extension() == ".scene") e.push_back(d.path());
  std::sort(e.begin(), e.end());
  return e;
}

ino_t inode(const fs::path& p) {
  struct stat st {};
  EXPECT_EQ(::stat(p.c_str(), &st), 0) << p;
  return st.st_ino;
}

// Stages 1 and 2 trained from the cache (the smallest read-ahead: every read path) end with the parameters of the
// in-memory runs; a second run reads every scene from the cache and writes none; a corrupt entry is prepared again.
TEST(LoopScenes, TrainingFromTheCacheEqualsTrainingInMemory) {
  const std::string out = tmp("loop_train");
  fs::remove_all(out);
  // Each stage in memory, then from the cache; the parameters of the in-memory run.
  auto memory_and_cached = [&](auto options, auto run, const std::string& stage, std::size_t min_params) {
    auto m = options(out, "m" + stage), c = options(out, "c" + stage);
    m.prepared.cache = false;
    c.prepared.read_ahead = 1;
    run(m, to_yaml(m), false, -1);
    run(c, to_yaml(c), false, -1);
    const auto p = params_of(out + "/m" + stage + "/checkpoint.ckpt");
    EXPECT_GT(p.size(), min_params);
    EXPECT_EQ(params_of(out + "/c" + stage + "/checkpoint.ckpt"), p) << "stage " << stage;
    return p;
  };
  const auto p1 = memory_and_cached(stage1_options, run_stage1, "1", 3);
  const auto p2 = memory_and_cached(stage2_options, run_stage2, "2", 6);
  // 3 training scenes for each stage, in two folders (one key per stage).
  const std::vector<fs::path> entries = entries_under(out + "/prepared");
  ASSERT_EQ(entries.size(), 6u);
  std::set<fs::path> folders;
  for (const fs::path& e : entries) folders.insert(e.parent_path());
  EXPECT_EQ(folders.size(), 2u);
  std::vector<ino_t> inodes;
  for (const fs::path& e : entries) inodes.push_back(inode(e));
  Stage1Options a1 = stage1_options(out, "a1");
  Stage2Options a2 = stage2_options(out, "a2");
  a1.loss.lambda_smooth = 0.1;  // a loss weight does not change what is prepared
  run_stage1(a1, to_yaml(a1), false);
  run_stage2(a2, to_yaml(a2), false);
  for (std::size_t i = 0; i < entries.size(); ++i) EXPECT_EQ(inode(entries[i]), inodes[i]) << entries[i];
  EXPECT_EQ(params_of(out + "/a2/checkpoint.ckpt"), p2);
  // A flipped payload byte: the entry is removed, prepared again (a new file), and the run is the same.
  const std::string good = read_file(entries[0].string());
  std::string b = good;
  b[b.size() - 10] ^= 0x5a;
  { std::ofstream(entries[0], std::ios::binary) << b; }
  Stage1Options r1 = stage1_options(out, "r1");
  Stage2Options r2 = stage2_options(out, "r2");
  run_stage1(r1, to_yaml(r1), false);
  run_stage2(r2, to_yaml(r2), false);
  EXPECT_TRUE(read_file(entries[0].string()) == good) << "the corrupt entry was written again";
  EXPECT_EQ(params_of(out + "/r1/checkpoint.ckpt"), p1);
  EXPECT_EQ(params_of(out + "/r2/checkpoint.ckpt"), p2);
  fs::remove_all(out);
}

TEST(LoopScenes, TheKeyFollowsWhatShapesThePreparation) {
  const Stage2Options o = stage2_options(tmp("loop_key"), "k");
  const ModelSpec spec = stage_model_spec(o.model, 2, o.init_from);
  const std::vector<std::string> names = read_split(o.data.dir, "train", 0);
  const std::string k1 = loop_scenes_key(1, o.data, spec, names), k2 = loop_scenes_key(2, o.data, spec, names);
  EXPECT_NE(k1, k2);
  EXPECT_EQ(loop_scenes_key(1, o.data, spec, names), k1);
  {  // what the loops, the loss and the evaluation read: no part
    ModelSpec s = spec;
    s.head.hidden = {8, 8}, s.sampling.tau_h = 0.9, s.embed.dim = 3;
    DataOptions d = o.data;
    d.max_val_scenes = 2, d.max_test_scenes = 1, d.body_model = "/elsewhere.npz";
    EXPECT_EQ(loop_scenes_key(1, d, s, names), k1);
    EXPECT_EQ(loop_scenes_key(2, d, s, names), k2);
  }
  {  // the sampling shapes stage 2's scenes only
    ModelSpec s = spec;
    s.sampling.epsilon = 0.2;
    EXPECT_EQ(loop_scenes_key(1, o.data, s, names), k1);
    EXPECT_NE(loop_scenes_key(2, o.data, s, names), k2);
    s = spec;
    s.sampling.use_app = false;
    EXPECT_NE(loop_scenes_key(2, o.data, s, names), k2);
  }
  {  // the lifting, the aggregation and the registration shape both
    ModelSpec s = spec;
    s.fusion.sigma *= 2;
    EXPECT_NE(loop_scenes_key(1, o.data, s, names), k1);
    EXPECT_NE(loop_scenes_key(2, o.data, s, names), k2);
    DataOptions d = o.data;
    d.min_confidence = 0.2;
    EXPECT_NE(loop_scenes_key(1, d, spec, names), k1);
    d = o.data;
    d.registration.enabled = !d.registration.enabled;
    EXPECT_NE(loop_scenes_key(1, d, spec, names), k1);
  }
  EXPECT_NE(loop_scenes_key(1, o.data, spec, {names[0]}), k1);
  // A bundle's bytes.
  const std::string data = tmp("loop_key_data");
  fs::remove_all(data);
  fs::copy(o.data.dir, data, fs::copy_options::recursive);
  DataOptions d = o.data;
  d.dir = data;
  const std::string before = loop_scenes_key(1, d, spec, names);
  const std::string png = data + "/" + names[0] + "/views/cam00/image.png";
  std::string b = read_file(png);
  b[10] ^= 1;
  write_file_atomic(png, b);
  EXPECT_NE(loop_scenes_key(1, d, spec, names), before);
  EXPECT_THROW(loop_scenes_key(3, o.data, spec, names), std::invalid_argument);
  fs::remove_all(data);
}

// The reader holds at most read_ahead + batch + 1 scenes over a long walk with repeats, and serves every scene as it
// was prepared.
TEST(LoopScenes, TheReaderStaysWithinItsBound) {
  const std::string out = tmp("loop_bound");
  fs::remove_all(out);
  const Stage2Options o = stage2_options(out, "b");
  const ModelSpec spec = stage_model_spec(o.model, 2, o.init_from);
  const std::vector<std::string> names = read_split(o.data.dir, "train", 0);
  LoopScenesOptions p;
  p.read_ahead = 1;
  auto make = [&](const std::string& dir) { return make_stage2_scene(spec, o.data, dir, nullptr); };
  LoopScenes<Stage2Scene> memory("test", LoopScenesOptions{false, "", 1}, out, "", o.data.dir, names, make, 1);
  LoopScenes<Stage2Scene> scenes("test", p, out, loop_scenes_key(2, o.data, spec, names), o.data.dir, names, make, 1);
  ASSERT_TRUE(scenes.streamed());
  ASSERT_FALSE(memory.streamed());
  std::mt19937 rng(3);
  for (int step = 0; step < 40; ++step) {
    const int k = int(rng() % names.size());
    scenes.read_ahead({k, int(rng() % names.size())});
    EXPECT_EQ(serialize_loop_scene(*scenes.get(k)), serialize_loop_scene(*memory.get(k))) << k;
  }
  EXPECT_LE(scenes.peak_resident(), 3u);
  EXPECT_GE(scenes.peak_resident(), 1u);
  for (std::size_t i = 0; i < names.size(); ++i) {
    EXPECT_EQ(scenes.summary(i).name, names[i]);
    EXPECT_EQ(scenes.summary(i).tokens, memory.get(int(i))->s1.f.rows());
    EXPECT_GT(scenes.summary(i).sample_features, 0);
  }
  fs::remove_all(out);
}

}  // namespace
}  // namespace mvhr::train
