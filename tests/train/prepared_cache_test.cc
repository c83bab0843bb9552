// The prepared-scene cache of stage 3: every field through the layout and back, corrupt entries detected and
// removed, the key's sensitivity (what shapes the preparation changes it, the loop's options do not), the streamed
// reader's order and memory bound, stage 3 trained from the cache ending with the same parameters as the in-memory
// path (a second run reading every scene from the cache), a step on the labelled tokens alone equal to one on the
// whole scene, and preparation independent of the thread count.
#include "train/prepared_cache.h"

#include <omp.h>
#include <sys/stat.h>

#include <fstream>
#include <random>

#include "tests/train/stage3_fixture.h"
#include "train/model_spec.h"
#include "train/stage3_loss.h"
#include "train/stage3_model.h"

namespace mvhr::train {
namespace {

Tensorf random_tensor(std::mt19937& rng, ad::Shape shape) {
  Tensorf t(shape);
  std::normal_distribution<float> n;
  for (Index i = 0; i < t.numel(); ++i) t[i] = n(rng);
  return t;
}

template <class M>
M random_matrix(std::mt19937& rng, Index rows, Index cols) {
  std::normal_distribution<double> n;
  M m(rows, cols);
  for (Index i = 0; i < m.size(); ++i) m.data()[i] = typename M::Scalar(n(rng));
  return m;
}

// A scene with every field set to something other than its default (the same for the same seed).
Stage3Scene full_scene(unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n;
  Stage3Scene s;
  s.name = "scene_" + std::to_string(seed);
  s.dir = "/data/" + s.name;
  for (int v = 0; v < 2; ++v) {
    ViewData vd;
    vd.camera.name = "cam" + std::to_string(v);
    vd.camera.width = 8, vd.camera.height = 6;
    vd.camera.fx = 5 + v, vd.camera.fy = 6, vd.camera.cx = 4.1, vd.camera.cy = 3.2;
    vd.camera.R = geom::axis_angle_to_matrix(Eigen::Vector3d(0.1, 0.2 * v, 0.3));
    vd.camera.t = Eigen::Vector3d(n(rng), n(rng), n(rng));
    if (v == 1) vd.camera.dist = std::array<double, 5>{0.1, -0.02, 0.001, 0.002, 0.0003};
    vd.image = random_tensor(rng, {48, 3});
    if (v == 0) vd.mask = random_tensor(rng, {48, 1});  // view 1 keeps an empty tensor
    vd.valid_fraction = 0.75;
    vd.instances = scene::InstanceMap::Constant(6, 8, std::uint16_t(v + 1));
    vd.instances(2, 3) = 40000;
    if (v == 0) {
      scene::ViewDetections d;
      d.joint_set = "smpl24";
      d.persons[3] = std::vector<scene::Detection2d>(24, scene::Detection2d{1.5, 2.5, 0.9});
      vd.detections = d;
    }
    vd.feature_width = 4, vd.feature_height = 3;
    vd.depth = {1, 2, 3, 4.5f};
    vd.geo = random_matrix<fusion::RowMatrixXf>(rng, 12, 5);
    vd.orient = random_matrix<fusion::RowMatrixXf>(rng, 12, 6);
    s.views.push_back(vd);
  }
  s.ft = random_tensor(rng, {7, 9});
  s.p = random_tensor(rng, {7, 3});
  s.h = random_tensor(rng, {7, 1});
  s.centres = {{1, 0, Eigen::Vector2d(2.5, 3.5)}, {4, 1, Eigen::Vector2d(0.25, 7.75)}};
  s.up = Eigen::Vector3d(0, -1, 0.01);
  s.means = random_tensor(rng, {7, 3});
  s.sh = random_tensor(rng, {7, 4, 3});
  s.labels3d = {0, 1, 1, 2, 0, 2, 1};
  s.num_gt_labels = 2;
  s.inst.labels = {0, 1, 2, 2, 0, 1, 1};
  s.inst.view_maps = {scene::InstanceMap::Constant(3, 4, 7)};
  s.num_clusters = 2;
  s.frame.s = 1.7;
  s.frame.R = geom::axis_angle_to_matrix(Eigen::Vector3d(0.3, -0.1, 0.2));
  s.frame.t = Eigen::Vector3d(1, 2, 3);
  s.joints[1] = random_matrix<Eigen::MatrixX3d>(rng, 24, 3);
  s.joints_w[1] = random_matrix<Eigen::MatrixX3d>(rng, 24, 3);
  s.keypoints2d["cam0"][1] = {{1.0, 2.0, 1}, {3.0, 4.0, 0}};
  s.gt_cameras = {s.views[1].camera};
  s.gt_root = {Eigen::Matrix3d::Identity(), s.frame.R};
  s.root[1] = s.frame.R.transpose();
  s.smpl[1] = {std::vector<float>(23 * 9, 0.5f), std::vector<float>(10, -0.25f)};
  return s;
}

TEST(PreparedCache, EveryFieldSurvivesTheLayout) {
  const Stage3Scene a = full_scene(1);
  const std::string bytes = serialize_scene(a);
  const Stage3Scene b = deserialize_scene(bytes, "mem");
  EXPECT_EQ(serialize_scene(b), bytes);  // every field read back as written
  ASSERT_EQ(b.views.size(), 2u);
  EXPECT_EQ(b.views[1].camera.dist, a.views[1].camera.dist);
  EXPECT_FALSE(b.views[0].camera.dist.has_value());
  EXPECT_EQ(b.views[0].instances, a.views[0].instances);
  EXPECT_EQ(b.views[0].mask.numel(), 48);
  EXPECT_EQ(b.views[1].mask.shape().rank(), 0);
  ASSERT_TRUE(b.views[0].detections.has_value());
  EXPECT_EQ(b.views[0].detections->persons.at(3)[5].confidence, 0.9);
  EXPECT_FALSE(b.views[1].detections.has_value());
  EXPECT_EQ(b.views[0].geo, a.views[0].geo);
  EXPECT_EQ(b.sh.shape()[1], 4);
  for (Index i = 0; i < a.ft.numel(); ++i) ASSERT_EQ(b.ft[i], a.ft[i]);
  EXPECT_EQ(b.centres[1].pixel, a.centres[1].pixel);
  EXPECT_EQ(*b.up, *a.up);
  EXPECT_EQ(b.inst.view_maps[0], a.inst.view_maps[0]);
  EXPECT_EQ(b.frame.R, a.frame.R);
  EXPECT_EQ(b.joints_w.at(1), a.joints_w.at(1));
  EXPECT_EQ(b.keypoints2d.at("cam0").at(1)[1].visible, 0);
  EXPECT_EQ(b.root.at(1), a.root.at(1));
  EXPECT_EQ(b.smpl.at(1).betas, a.smpl.at(1).betas);
  // Truncated and padded blobs are refused, naming the source.
  EXPECT_THAT([&] { deserialize_scene(std::span(bytes.data(), bytes.size() - 3), "cut.scene"); },
              ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("cut.scene: prepared scene: ")));
  const std::string longer = bytes + "x";
  EXPECT_THAT([&] { deserialize_scene(longer, "long.scene"); },
              ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("bytes after the last field")));
}

// A training scene nobody is labelled in keeps no token: its empty tensors go through the layout and back.
TEST(PreparedCache, ASceneWithoutLabelledTokensSurvivesTheLayout) {
  Stage3Scene a = full_scene(2);
  std::fill(a.labels3d.begin(), a.labels3d.end(), 0);
  keep_labelled_tokens(a);
  ASSERT_EQ(a.ft.shape()[0], 0);
  EXPECT_TRUE(a.centres.empty());
  const std::string bytes = serialize_scene(a);
  const Stage3Scene b = deserialize_scene(bytes, "mem");
  EXPECT_EQ(serialize_scene(b), bytes);
  EXPECT_EQ(b.ft.shape(), a.ft.shape());
  EXPECT_EQ(b.p.shape(), a.p.shape());
  EXPECT_TRUE(b.labels3d.empty());
}

TEST(PreparedCache, CorruptEntriesAreRemovedAndReportedAbsent) {
  const std::string root = tmp("cache_entries");
  fs::remove_all(root);
  const PreparedCache cache(root, "k1");
  EXPECT_FALSE(cache.load("scene_1").has_value());
  const Stage3Scene a = full_scene(1);
  PreparedSummary sm = summarise(a, 0.5);
  sm.token_features = 9, sm.sample_features = 2;
  cache.store("scene_1", a, sm);
  const std::optional<PreparedSummary> got = cache.summary("scene_1");
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->views, 2);
  EXPECT_EQ(got->name, "scene_1");
  EXPECT_EQ(got->token_features, 9);
  EXPECT_DOUBLE_EQ(got->inv_frame_scale, 1 / 1.7);
  EXPECT_TRUE(got->root_sum.isApprox(a.frame.R.transpose() + a.frame.R.transpose() * a.frame.R));
  EXPECT_EQ(got->labelled_tokens, 5);
  EXPECT_EQ(got->persons, 2);
  ASSERT_TRUE(cache.load("scene_1").has_value());
  EXPECT_EQ(serialize_scene(*cache.load("scene_1")), serialize_scene(a));
  // One flipped payload byte: the checksum catches it, the entry goes.
  const std::string path = cache.path("scene_1");
  std::string bytes = read_file(path);
  bytes[bytes.size() - 10] ^= 0x5a;
  write_file_atomic(path, bytes);
  EXPECT_FALSE(cache.load("scene_1").has_value());
  EXPECT_FALSE(fs::exists(path));
  // A truncated entry and a foreign file likewise.
  cache.store("scene_1", a, sm);
  fs::resize_file(path, fs::file_size(path) / 2);
  EXPECT_FALSE(cache.summary("scene_1", false).has_value());  // a rank that does not own it: absent, left there
  EXPECT_TRUE(fs::exists(path));
  EXPECT_FALSE(cache.summary("scene_1").has_value());
  EXPECT_FALSE(fs::exists(path));
  write_file_atomic(path, "not a prepared scene at all");
  EXPECT_FALSE(cache.load("scene_1").has_value());
  fs::remove_all(root);
}

TEST(PreparedCache, StreamedScenesFollowTheOrderWithinTheirCapacity) {
  const std::string root = tmp("cache_stream");
  fs::remove_all(root);
  const PreparedCache cache(root, "k");
  std::vector<std::string> names;
  for (unsigned k = 0; k < 6; ++k) {
    names.push_back("scene_" + std::to_string(k));
    cache.store(names.back(), full_scene(k), PreparedSummary{});
  }
  StreamedScenes s(cache, names, 3);
  const std::vector<int> order = {4, 1, 1, 5, 0, 2, 3, 4, 0};
  for (std::size_t i = 0; i < order.size(); ++i) {
    std::vector<int> ahead(order.begin() + std::ptrdiff_t(i) + 1, order.end());
    s.read_ahead(ahead);
    const auto sc = s.get(order[i]);
    EXPECT_EQ(sc->name, "scene_" + std::to_string(order[i]));
    EXPECT_EQ(serialize_scene(*sc), serialize_scene(full_scene(unsigned(order[i]))));
  }
  EXPECT_LE(s.peak_resident(), 3u);
  EXPECT_GE(s.reads(), 6u);  // every scene at least once
  fs::remove(cache.path("scene_2"));
  StreamedScenes t(cache, names, 2);
  EXPECT_THAT([&] { t.get(2); }, ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("scene_2.scene")));
  fs::remove_all(root);
}

TEST(PreparedCache, TheKeyFollowsWhatShapesThePreparation) {
  const Fixture& f = fixture();
  const std::string out = tmp("cache_key");
  fs::remove_all(out);
  Stage3Options o = tiny_options(out, "k");
  const std::vector<std::string> names = read_split(f.data, "train", 0);
  const std::string k0 = prepared_cache_key(o, names);
  EXPECT_EQ(prepared_cache_key(o, names), k0);
  Stage3Options loop_only = o;  // the loop's and the evaluation's options
  loop_only.train.lr = 5e-4, loop_only.train.steps = 99, loop_only.test_time.person_fit.enabled = false;
  loop_only.name = "other", loop_only.prepared.read_ahead = 2, loop_only.loss.lambda_j3d = 7;
  EXPECT_EQ(prepared_cache_key(loop_only, names), k0);
  {  // preparation does not depend on the thread count (PreparationDoesNotDependOnTheThreadCount): neither does the key
    const int saved = omp_get_max_threads();
    omp_set_num_threads(saved == 1 ? 2 : 1);
    EXPECT_EQ(prepared_cache_key(o, names), k0);
    omp_set_num_threads(saved);
  }
  {  // the ground-truth instance maps are kept for the silhouette term only: on or off, not its weight
    Stage3Options on = o, off = o;
    on.loss.lambda_seg = 0.1, off.loss.lambda_seg = 0;
    const std::string k_on = prepared_cache_key(on, names);
    EXPECT_NE(prepared_cache_key(off, names), k_on);
    on.loss.lambda_seg = 0.3;
    EXPECT_EQ(prepared_cache_key(on, names), k_on);
  }
  Stage3Options shaping = o;
  shaping.cluster.similarity = 0.7;
  EXPECT_NE(prepared_cache_key(shaping, names), k0);
  shaping = o;
  shaping.train.seed = 5;
  EXPECT_NE(prepared_cache_key(shaping, names), k0);
  EXPECT_NE(prepared_cache_key(o, {names[0]}), k0);
  // The stage-2 checkpoint's bytes, not its path.
  const std::string copy = out + "/copy.ckpt";
  fs::create_directories(out);
  fs::copy_file(o.init_from, copy);
  Stage3Options moved = o;
  moved.init_from = copy;
  EXPECT_EQ(prepared_cache_key(moved, names), k0);
  std::string ck = read_file(copy);
  ck[ck.size() / 2] ^= 1;
  write_file_atomic(copy, ck);
  EXPECT_NE(prepared_cache_key(moved, names), k0);
  // A bundle's JSON content and a binary file's bytes.
  const std::string data = out + "/data";
  fs::copy(f.data, data, fs::copy_options::recursive);
  Stage3Options other = o;
  other.data.dir = data;
  const std::string k1 = prepared_cache_key(other, names);
  const std::string persons = data + "/" + names[0] + "/gt/persons.json";
  std::string text = read_file(persons);
  text += " ";
  write_file_atomic(persons, text);
  const std::string k2 = prepared_cache_key(other, names);
  EXPECT_NE(k2, k1);
  const std::string exr = data + "/" + names[0] + "/views/cam00/backbone.exr";
  std::string b = read_file(exr);
  b[b.size() - 100] ^= 1;  // within the last 4 KiB
  write_file_atomic(exr, b);
  EXPECT_NE(prepared_cache_key(other, names), k2);
  fs::remove_all(out);
}

TEST(PreparedCache, TrainingFromTheCacheEqualsTrainingInMemory) {
  const std::string out = tmp("cache_train");
  fs::remove_all(out);
  Stage3Options memory = tiny_options(out, "memory");
  memory.prepared.cache = false;
  run_stage3(memory, to_yaml(memory), false);
  Stage3Options cached = tiny_options(out, "cached");
  cached.prepared.read_ahead = 1;  // the smallest window: every read path is taken
  run_stage3(cached, to_yaml(cached), false);
  const ad::Checkpoint a = ad::Checkpoint::load(out + "/memory/checkpoint.ckpt");
  const ad::Checkpoint b = ad::Checkpoint::load(out + "/cached/checkpoint.ckpt");
  int params = 0;
  for (const auto& [name, t] : a.tensors()) {
    if (name.rfind("param/", 0) != 0) continue;
    ++params;
    ASSERT_TRUE(b.has(name)) << name;
    const ad::Tensorf ta = a.get<float>(name), tb = b.get<float>(name);
    ASSERT_EQ(ta.numel(), tb.numel()) << name;
    for (Index i = 0; i < ta.numel(); ++i) ASSERT_EQ(ta[i], tb[i]) << name << " " << i;
  }
  EXPECT_GT(params, 5);
  // The cache holds the training scenes; a second run reads them and writes none.
  std::vector<fs::path> entries;
  for (const auto& d : fs::recursive_directory_iterator(out + "/prepared"))
    if (d.path().extension() == ".scene") entries.push_back(d.path());
  ASSERT_EQ(entries.size(), 3u);
  std::vector<ino_t> inodes;
  for (const fs::path& p : entries) {
    struct stat st {};
    ASSERT_EQ(::stat(p.c_str(), &st), 0);
    inodes.push_back(st.st_ino);
  }
  Stage3Options again = tiny_options(out, "again");
  run_stage3(again, to_yaml(again), false);
  for (std::size_t i = 0; i < entries.size(); ++i) {
    struct stat st {};
    ASSERT_EQ(::stat(entries[i].c_str(), &st), 0);
    EXPECT_EQ(st.st_ino, inodes[i]) << entries[i] << " was written again";
  }
  const ad::Checkpoint c = ad::Checkpoint::load(out + "/again/checkpoint.ckpt");
  for (const auto& [name, t] : a.tensors())
    if (name.rfind("param/", 0) == 0) {
      const ad::Tensorf ta = a.get<float>(name), tc = c.get<float>(name);
      for (Index i = 0; i < ta.numel(); ++i) ASSERT_EQ(ta[i], tc[i]) << name << " " << i;
    }
  fs::remove_all(out);
}

// A step on a scene reduced to its labelled tokens (keep_labelled_tokens) equals one on the whole scene, value for
// value: every loss term and every gradient. The options read each per-token field (root and pelvis from the maps:
// orientations and centre samples) and every term that needs persons.
TEST(PreparedCache, TheLabelledTokensAloneGiveTheSameStep) {
  const Fixture& f = fixture();
  Stage3Options o = tiny_options(tmp("labelled"), "l");
  o.model = stage_model_spec(o.model, 3, o.init_from);
  o.model.smpl_head.root = smpl::RootSource::kMapsUpright;
  o.model.smpl_head.pelvis = smpl::PelvisSource::kMaps;
  o.loss.lambda_seg = 0.1, o.loss.lambda_j2d = 0.1;
  const smpl::SmplModelData body_data = smpl::load_smpl_model(o.data.body_model_path());
  const smpl::BodyModel<float> body(body_data);
  const std::vector<std::string> names = read_split(f.data, "train", 0);
  ASSERT_FALSE(names.empty());
  int reduced_scenes = 0, stepped = 0;
  for (const std::string& n : names) {
    Stage2Scene c = make_stage2_scene(o.model, o.data, f.data + "/" + n, nullptr);
    Stage3Model m(o, c.s1.f.cols(), c.samples.g.cols());
    ad::init_from(ad::Checkpoint::load(o.init_from), m.base.store);
    ad::Tapef tape;
    const Stage3Scene whole = make_training_scene(o, std::move(c), m.base, tape);
    Stage3Scene part = whole;
    keep_labelled_tokens(part);
    const Index T = whole.ft.shape()[0], kept = part.ft.shape()[0];
    ASSERT_EQ(Index(part.labels3d.size()), kept);
    ASSERT_EQ(part.orient.shape()[0], kept);
    for (std::int32_t l : part.labels3d) ASSERT_GT(l, 0);
    for (const fusion::CentreSample& cs : part.centres) ASSERT_LT(cs.token, kept);
    if (kept < T) ++reduced_scenes;
    auto step = [&](const Stage3Scene& s) {
      m.base.store.zero_grad();
      tape.reset();
      StepLosses L = stage3_loss(tape, m, body, s, o, ad::Varf());
      if (L.total.valid()) tape.backward(L.total);
      std::vector<float> grads;
      for (ad::Parameter<float>* q : m.base.store.all())
        if (q->grad.shape() == q->value.shape())
          grads.insert(grads.end(), q->grad.data(), q->grad.data() + q->grad.numel());
      return std::make_pair(L.values, grads);
    };
    const auto [lw, gw] = step(whole);
    const auto [lp, gp] = step(part);
    ASSERT_EQ(lw.size(), lp.size()) << n;
    if (lw.empty()) continue;  // nobody labelled in this scene: no term
    ++stepped;
    EXPECT_GE(lw.size(), 4u) << n;
    for (const auto& [k, v] : lw) EXPECT_EQ(lp.at(k), v) << n << " " << k;
    ASSERT_EQ(gw.size(), gp.size());
    double norm = 0;
    for (std::size_t i = 0; i < gw.size(); ++i) {
      ASSERT_EQ(gw[i], gp[i]) << n << " gradient " << i;
      norm += double(gw[i]) * gw[i];
    }
    EXPECT_GT(norm, 0) << n;
  }
  EXPECT_GT(stepped, 0) << "no scene had a labelled person";
  EXPECT_GT(reduced_scenes, 0) << "no scene had unlabelled tokens: the test would not see a wrong reduction";
}

// Preparation gives the same bytes with one thread and with two (one scene per thread, each kernel serial in it).
TEST(PreparedCache, PreparationDoesNotDependOnTheThreadCount) {
  const std::string out = tmp("cache_threads");
  fs::remove_all(out);
  std::map<std::string, std::string> first;
  for (int threads : {1, 2}) {
    Stage3Options o = tiny_options(out, "t" + std::to_string(threads));
    o.train.threads = threads;
    o.train.steps = 1;
    o.prepared.dir = out + "/prepared" + std::to_string(threads);
    run_stage3(o, to_yaml(o), false);
    int entries = 0;
    for (const auto& d : fs::recursive_directory_iterator(o.prepared.dir)) {
      if (d.path().extension() != ".scene") continue;
      ++entries;
      const std::string bytes = read_file(d.path().string()), name = d.path().filename().string();
      if (threads == 1)
        first[name] = bytes;
      else
        EXPECT_TRUE(first.at(name) == bytes) << name << " differs between 1 and 2 threads";
    }
    EXPECT_EQ(entries, 3);
  }
  omp_set_num_threads(2);
  fs::remove_all(out);
}

// Preparation writes one entry per scene from several threads: a split naming a scene twice is refused, naming
// the file, the split and the scene.
TEST(PreparedCache, ASplitListingASceneTwiceIsRefused) {
  const std::string dir = tmp("twice");
  fs::remove_all(dir);
  fs::create_directories(dir);
  write_file_atomic(dir + "/splits.json", R"({"train": ["a", "b", "a"], "val": [], "test": []})");
  try {
    read_split(dir, "train");
    FAIL() << "a scene listed twice was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(dir + "/splits.json: \"train\": scene \"a\" is listed twice"),
              std::string::npos)
        << e.what();
  }
  EXPECT_EQ(read_split(dir, "train", 2), (std::vector<std::string>{"a", "b"}));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mvhr::train
