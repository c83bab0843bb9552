// viewer/page: the data a page carries, checked against the files it was made from: tokens, meshes and cameras
// moved into the true frame by eval's alignment, per-person matches and errors, the views a person was found in,
// faces shared between persons, and clear errors for missing or inconsistent inputs.
#include "viewer/page.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstring>
#include <filesystem>

#include "geom/camera_io.h"
#include "scene/ground_truth.h"
#include "scene/predictions.h"
#include "smpl/mesh_io.h"
#include "smpl/test_body.h"
#include "splat/ply.h"
#include "util/atomic_file.h"
#include "util/base64.h"

namespace mvhr::viewer {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using ::testing::HasSubstr;

template <class T>
std::vector<T> decoded(const json& j) {
  const std::vector<std::uint8_t> b = base64_decode(j.get<std::string>());
  std::vector<T> v(b.size() / sizeof(T));
  std::memcpy(v.data(), b.data(), b.size());
  return v;
}

geom::Camera camera(const std::string& name, const Eigen::Vector3d& centre, double yaw) {
  geom::Camera c;
  c.name = name;
  c.width = 64;
  c.height = 48;
  c.fx = c.fy = 60;
  c.cx = 30;
  c.cy = 25;
  c.R = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()).toRotationMatrix();
  c.t = -c.R * centre;
  return c;
}

class ViewerPage : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("mvhr_viewer_test_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    pred_ = (dir_ / "pred" / "s0").string();
    gt_ = (dir_ / "gt" / "s0").string();
    fs::create_directories(pred_ + "/meshes");
    fs::create_directories(pred_ + "/views/c0");
    fs::create_directories(pred_ + "/views/c1");
    cams_ = {camera("c0", {0, 0, 0}, 0), camera("c1", {2, 0, 1}, -0.6), camera("c2", {-2, 0.3, 1}, 0.6)};
    scene::Predictions p;
    p.scene = "s0";
    p.cameras = cams_;
    p.persons.emplace();
    for (int id : {3, 7}) {
      scene::PredictedPerson q;
      q.id = id;
      q.joints3d = Eigen::MatrixX3d::Random(24, 3) * 0.3;
      q.joints3d.col(2).array() += 4;
      q.joints3d.col(0).array() += id == 3 ? -0.6 : 0.6;
      p.persons->push_back(q);
      // A tetrahedron per person, both with the same faces.
      const std::vector<double> v = {0, 0, 4, 1, 0, 4, 0, 1, 4, 0, 0, 5 + 0.1 * id};
      const std::vector<std::int32_t> f = {0, 1, 2, 0, 1, 3, 0, 2, 3, 1, 2, 3};
      smpl::write_obj(pred_ + "/meshes/person_" + std::to_string(id) + ".obj", v, f);
    }
    // Person 3 is seen in c0 only, person 7 in c0 and c1.
    scene::InstanceMap m0 = scene::InstanceMap::Zero(48, 64), m1 = m0;
    m0(5, 5) = 3;
    m0(9, 9) = 7;
    m1(2, 2) = 7;
    scene::write_instance_map(pred_ + "/views/c0/instances.png", m0);
    scene::write_instance_map(pred_ + "/views/c1/instances.png", m1);
    p.view_instances = {{"c0", "views/c0/instances.png"}, {"c1", "views/c1/instances.png"}};
    scene::write_predictions(pred_ + "/predictions.json", p);
    pred_data_ = scene::read_predictions(pred_ + "/predictions.json");
    // Two tokens: colour through the degree-0 SH coefficient, h and instance as extras.
    splat::GaussianCloud g;
    g.means = ad::Tensorf(ad::Shape{2, 3}, std::vector<float>{0.1f, 0.2f, 4.f, -0.3f, 0.f, 3.5f});
    g.log_scales = ad::Tensorf(ad::Shape{2, 3});
    g.quats = ad::Tensorf(ad::Shape{2, 4}, std::vector<float>{1, 0, 0, 0, 1, 0, 0, 0});
    g.opacity_logits = ad::Tensorf(ad::Shape{2});
    g.sh = ad::Tensorf(ad::Shape{2, 1, 3}, std::vector<float>{0, 1, -1, 2, -2, 0.5});
    g.extra_names = {"human_confidence", "instance"};
    g.extra = ad::Tensorf(ad::Shape{2, 2}, std::vector<float>{0.25f, 7, 1.f, 0});
    splat::write_gaussians_ply(pred_ + "/gaussians.ply", g);
    // The truth: the prediction under a similarity S, person 3's joints 4 cm off; its ids 11 (↔ 3) and 12 (↔ 7).
    S_.s = 1.5;
    S_.R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
    S_.t = Eigen::Vector3d(0.4, -1, 2);
    fs::create_directories(gt_ + "/gt");
    std::vector<geom::Camera> gc;
    for (const geom::Camera& c : cams_) {
      geom::Camera m = c;
      m.R = c.R * S_.R.transpose();
      m.t = -m.R * S_.apply(c.center());
      gc.push_back(m);
    }
    geom::write_cameras(gt_ + "/gt/cameras.json", gc);
    json persons = json::array();
    for (std::size_t q = 0; q < 2; ++q) {
      Eigen::MatrixX3d j = S_.apply_rows((*p.persons)[q].joints3d);
      if (q == 0) j.col(0).array() += 0.04;
      json rows = json::array();
      for (int r = 0; r < 24; ++r) rows.push_back({j(r, 0), j(r, 1), j(r, 2)});
      persons.push_back({{"id", q == 0 ? 11 : 12}, {"joints3d", rows}});
    }
    write_file_atomic(gt_ + "/gt/persons.json", json{{"joint_set", "smpl24"}, {"persons", persons}}.dump());
    write_file_atomic(gt_ + "/scene.json", json{{"name", "s0"}, {"views", {"c0", "c1", "c2"}}}.dump());
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path dir_;
  std::string pred_, gt_;
  std::vector<geom::Camera> cams_;
  scene::Predictions pred_data_;
  geom::Sim3 S_;
};

TEST_F(ViewerPage, CarriesThePredictionsAsWritten) {
  const json s = scene_json(pred_, "", {});
  EXPECT_EQ(s["name"], "s0");
  EXPECT_EQ(s["frame"], "predicted");
  EXPECT_TRUE(s["gt"].is_null());
  // Tokens: positions, colour 0.5 + C0·dc clamped to [0, 1], h in 1/255, instance.
  ASSERT_EQ(s["tokens"]["count"], 2);
  EXPECT_EQ(decoded<float>(s["tokens"]["xyz"]), (std::vector<float>{0.1f, 0.2f, 4.f, -0.3f, 0.f, 3.5f}));
  const double c0 = 0.28209479177387814;
  const std::vector<std::uint8_t> rgb = decoded<std::uint8_t>(s["tokens"]["rgb"]);
  ASSERT_EQ(rgb.size(), 6u);
  EXPECT_EQ(rgb[0], 128);
  EXPECT_EQ(rgb[1], std::lround((0.5 + c0) * 255));
  EXPECT_EQ(rgb[2], std::lround((0.5 - c0) * 255));
  EXPECT_EQ(rgb[3], 255);  // 0.5 + 2·C0 > 1: clamped
  EXPECT_EQ(rgb[4], 0);
  EXPECT_EQ(decoded<std::uint8_t>(s["tokens"]["h"]), (std::vector<std::uint8_t>{64, 255}));
  EXPECT_EQ(decoded<std::uint16_t>(s["tokens"]["instance"]), (std::vector<std::uint16_t>{7, 0}));
  // Persons: the OBJ's vertices, one face list for both, joints, the views each was found in.
  ASSERT_EQ(s["persons"].size(), 2u);
  EXPECT_EQ(s["faces"].size(), 1u);
  EXPECT_EQ(decoded<std::int32_t>(s["faces"][0]), (std::vector<std::int32_t>{0, 1, 2, 0, 1, 3, 0, 2, 3, 1, 2, 3}));
  EXPECT_EQ(s["persons"][1]["faces"], 0);
  EXPECT_FLOAT_EQ(decoded<float>(s["persons"][1]["vertices"])[11], 5.7f);
  EXPECT_EQ(s["persons"][0]["views"], json({"c0"}));
  EXPECT_EQ(s["persons"][1]["views"], json({"c0", "c1"}));
  EXPECT_NEAR(s["persons"][0]["joints"][5][2].get<double>(), pred_data_.persons->at(0).joints3d(5, 2), 1e-12);
  EXPECT_EQ(s["persons"][1]["colour"], json({90, 160, 90}));   // scene::id_colour(7) (BGR 90, 160, 90) as RGB
  EXPECT_EQ(s["persons"][0]["colour"], json({230, 190, 30}));  // id 3: BGR 30, 190, 230
  EXPECT_FALSE(s["persons"][0].contains("match"));
  // Cameras as predicted; c2 has no overlay file.
  ASSERT_EQ(s["cameras"].size(), 3u);
  EXPECT_EQ(s["cameras"][1]["name"], "c1");
  EXPECT_NEAR(s["cameras"][1]["t"][0].get<double>(), cams_[1].t.x(), 1e-12);
  EXPECT_TRUE(s["cameras"][2]["overlay"].is_null());
}

TEST_F(ViewerPage, WithTheTruthEverythingIsInTheFrameEvalScoresIn) {
  const json s = scene_json(pred_, gt_, {});
  EXPECT_THAT(s["frame"].get<std::string>(), HasSubstr("centres"));
  // The tokens and mesh vertices went through S (eval's alignment recovers it from the camera centres).
  const std::vector<float> xyz = decoded<float>(s["tokens"]["xyz"]);
  const Eigen::Vector3d x = S_.apply(Eigen::Vector3d(-0.3, 0, 3.5));
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(xyz[std::size_t(3 + k)], x[k], 1e-5);
  const std::vector<float> v = decoded<float>(s["persons"][0]["vertices"]);
  const Eigen::Vector3d y = S_.apply(Eigen::Vector3d(1, 0, 4));
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(v[std::size_t(3 + k)], y[k], 1e-5);
  // The moved cameras see the moved points where the originals saw the originals.
  geom::Camera c1 = cams_[1];
  const json& mc = s["cameras"][1];
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) c1.R(i, j) = mc["R"][i * 3 + j].get<double>();
    c1.t[i] = mc["t"][i].get<double>();
  }
  const Eigen::Vector3d q(0.2, -0.1, 4.2);
  EXPECT_NEAR((*c1.project(S_.apply(q)) - *cams_[1].project(q)).norm(), 0, 1e-9);
  // The matches and each person's errors: person 3 is 4 cm off in every joint; 7 is exact.
  EXPECT_EQ(s["persons"][0]["match"]["gt_id"], 11);
  EXPECT_NEAR(s["persons"][0]["match"]["CA_MPJPE_mm"].get<double>(), 40, 1e-6);
  EXPECT_NEAR(s["persons"][0]["match"]["PA_MPJPE_mm"].get<double>(), 0, 1e-6);
  EXPECT_EQ(s["persons"][1]["match"]["gt_id"], 12);
  EXPECT_NEAR(s["persons"][1]["match"]["CA_MPJPE_mm"].get<double>(), 0, 1e-6);
  EXPECT_EQ(s["gt"]["persons"][0]["matched_pred_id"], 3);
  EXPECT_NEAR(s["gt"]["metrics"]["CA_MPJPE_mm"].get<double>(), 20, 1e-6);
  EXPECT_NEAR(s["gt"]["metrics"]["AE_deg"].get<double>(), 0, 1e-6);
  EXPECT_EQ(s["gt"]["cameras"].size(), 3u);
}

TEST_F(ViewerPage, APersonBeyondTheGateHasNoMatch) {
  ViewerOptions o;
  o.score.match_gate = 0.01;  // person 3 is 4 cm off
  const json s = scene_json(pred_, gt_, o);
  EXPECT_TRUE(s["persons"][0]["match"].is_null());
  EXPECT_EQ(s["persons"][1]["match"]["gt_id"], 12);
  EXPECT_TRUE(s["gt"]["persons"][0]["matched_pred_id"].is_null());
}

TEST_F(ViewerPage, TruePersonsWithSmplParametersGetTheirPosedMeshes) {
  const std::string npz = (dir_ / "body.npz").string();
  smpl::write_smpl_model(npz, smpl::make_test_body(), false);
  json persons = json::parse(read_file(gt_ + "/gt/persons.json"));
  const std::vector<double> orient = {0.3, -0.2, 0.1}, transl = {0.5, -0.4, 6};
  std::vector<double> pose(69, 0.0);
  pose[5] = 0.4;
  persons["persons"][1]["smpl"] = {
      {"global_orient", orient}, {"body_pose", pose}, {"betas", {0.5, -1}}, {"transl", transl}, {"scale", 1.1}};
  write_file_atomic(gt_ + "/gt/persons.json", persons.dump());
  const TrueBodies bodies(npz);
  const json s = scene_json(pred_, gt_, {}, &bodies);
  EXPECT_TRUE(s["gt"]["persons"][0]["vertices"].is_null()) << "no smpl, no mesh";
  smpl::SmplParams sp;
  sp.pose = orient;
  sp.pose.insert(sp.pose.end(), pose.begin(), pose.end());
  sp.betas = {0.5, -1};
  sp.transl = {transl[0], transl[1], transl[2]};
  sp.scale = 1.1;
  const smpl::PosedBody want = smpl::pose_body(bodies.model, sp);
  const std::vector<float> got = decoded<float>(s["gt"]["persons"][1]["vertices"]);
  ASSERT_EQ(got.size(), std::size_t(want.vertices.numel()));
  for (std::size_t i = 0; i < got.size(); i += 97) EXPECT_NEAR(got[i], want.vertices[ad::Index(i)], 1e-5) << i;
  // The body's faces are stored once, beside the predicted meshes' own.
  ASSERT_EQ(s["faces"].size(), 2u);
  EXPECT_EQ(s["gt"]["persons"][1]["faces"], 1);
  EXPECT_EQ(decoded<std::int32_t>(s["faces"][1]), bodies.data.faces);
  // More betas than the model has is refused, naming the bundle's file.
  persons["persons"][1]["smpl"]["betas"] = std::vector<double>(11, 0.1);
  write_file_atomic(gt_ + "/gt/persons.json", persons.dump());
  try {
    scene_json(pred_, gt_, {}, &bodies);
    ADD_FAILURE() << "accepted 11 betas";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(gt_ + "/gt/persons.json: person 12 has 11 betas; the body model has 10"));
  }
}

TEST_F(ViewerPage, RefusesMissingOrBrokenInputNamingTheFile) {
  const auto message = [](const std::function<void()>& f) {
    try {
      f();
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  const std::string empty = (dir_ / "empty").string();
  fs::create_directories(empty);
  EXPECT_THAT(message([&] { find_scene_dirs(empty); }), HasSubstr(empty + ": no predictions.json"));
  EXPECT_THAT(message([&] { scene_json(empty, "", {}); }), HasSubstr(empty + ": no predictions.json"));
  fs::remove(pred_ + "/meshes/person_7.obj");
  EXPECT_THAT(message([&] { scene_json(pred_, "", {}); }),
              HasSubstr(pred_ + "/predictions.json: persons[1] (id 7) has no mesh: " + pred_ +
                        "/meshes/person_7.obj is missing"));
  write_file_atomic(pred_ + "/meshes/person_7.obj", std::string_view("v 0 0 0\nf 1 2 3\n"));
  EXPECT_THAT(message([&] { scene_json(pred_, "", {}); }), HasSubstr("person_7.obj: a face uses vertex 2 of 1"));
  // A bundle of another scene, under write_viewer's pairing by name.
  write_file_atomic(gt_ + "/scene.json", json{{"name", "other"}, {"views", {"c0", "c1", "c2"}}}.dump());
  ViewerOptions o;
  o.gt = gt_;
  EXPECT_THAT(message([&] { write_viewer(pred_, (dir_ / "v.html").string(), o); }),
              HasSubstr("scene 's0' has no bundle under " + gt_));
  EXPECT_FALSE(fs::exists(dir_ / "v.html"));
}

TEST_F(ViewerPage, ThePageHoldsItsDataAndLibraryInline) {
  if (!fs::exists(three_js_dir() + "/three.min.js")) GTEST_FAIL() << "three.js missing: bash scripts/install-deps.sh";
  // A scene name that would close the data's script element if it were written raw.
  scene::Predictions p = pred_data_;
  p.scene = "a</script><b>";
  for (auto& [v, png] : p.view_instances) png = "views/" + v + "/instances.png";
  scene::write_predictions(pred_ + "/predictions.json", p);
  const ViewerWritten w = write_viewer((dir_ / "pred").string(), (dir_ / "v.html").string());
  EXPECT_EQ(w.scenes, 1);
  const std::string html = read_file(w.path);
  EXPECT_EQ(html.size(), w.bytes);
  EXPECT_THAT(html, HasSubstr("REVISION=\"111\""));  // three.js inline
  EXPECT_THAT(html, HasSubstr("THREE.OrbitControls"));
  EXPECT_THAT(html, HasSubstr("window.mvhrErrors"));
  for (const char* remote : {"src=\"http", "href=\"http", "<link", "src=\"//"})  // nothing is fetched
    EXPECT_EQ(html.find(remote), std::string::npos) << remote;
  const std::size_t start = html.find("<script id=\"mvhr-data\" type=\"application/json\">");
  ASSERT_NE(start, std::string::npos);
  const std::size_t body = html.find('>', start) + 1, end = html.find("</script>", body);
  const json data = json::parse(html.substr(body, end - body));
  EXPECT_EQ(data["format"], "mvhr-view 1");
  EXPECT_EQ(data["scenes"][0]["name"], "a</script><b>");
  EXPECT_EQ(data["palette"].size(), 8u);
}

}  // namespace
}  // namespace mvhr::viewer
