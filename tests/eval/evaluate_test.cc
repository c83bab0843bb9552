// evaluate(): files in the bundle / predictions.json layouts of docs/formats.md, written by the test.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "eval/evaluate.h"
#include "geom/camera_io.h"
#include "scene/ground_truth.h"
#include "util/atomic_file.h"

namespace mvhr::eval {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

geom::Camera make_cam(const std::string& name, double yaw_deg, const Eigen::Vector3d& center) {
  geom::Camera c;
  c.name = name;
  c.width = 8;
  c.height = 6;
  c.fx = c.fy = 10;
  c.cx = 4;
  c.cy = 3;
  c.R = Eigen::AngleAxisd(yaw_deg * M_PI / 180, Eigen::Vector3d::UnitY()).matrix();
  c.t = -c.R * center;
  return c;
}

nlohmann::json joints_json(const Eigen::MatrixX3d& j) {
  nlohmann::json a = nlohmann::json::array();
  for (int r = 0; r < j.rows(); ++r) a.push_back({j(r, 0), j(r, 1), j(r, 2)});
  return a;
}

class EvaluateTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("mvhr_eval_test_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    cams_ = {make_cam("cam01", 0, {0, 1, -4}), make_cam("cam02", 90, {-4, 1, 0}), make_cam("cam03", 200, {1, 1.5, 4})};
    for (int p = 0; p < 2; ++p) {
      Eigen::MatrixX3d j(24, 3);
      for (int r = 0; r < 24; ++r) j.row(r) = Eigen::RowVector3d(p * 1.5 + 0.01 * r, 0.05 * r, 0.02 * (r % 5));
      joints_.push_back(j);
    }
  }
  void TearDown() override { fs::remove_all(dir_); }

  // A ground-truth bundle named `name` (severe flag optional).
  std::string write_bundle(const std::string& name, std::optional<bool> severe) {
    const std::string b = (dir_ / "gt" / name).string();
    write_file_atomic(b + "/scene.json",
                      nlohmann::json({{"name", name}, {"views", {"cam01", "cam02", "cam03"}}}).dump());
    geom::write_cameras(b + "/gt/cameras.json", cams_);
    nlohmann::json persons = nlohmann::json::array();
    for (int p = 0; p < 2; ++p) persons.push_back({{"id", p + 1}, {"joints3d", joints_json(joints_[std::size_t(p)])}});
    write_file_atomic(b + "/gt/persons.json", nlohmann::json({{"joint_set", "smpl24"}, {"persons", persons}}).dump());
    if (severe)
      write_file_atomic(b + "/gt/occlusion.json",
                        nlohmann::json({{"views", nlohmann::json::object()}, {"severe", *severe}}).dump());
    return b;
  }
  // Predictions = the truth expressed in another similarity frame (so every error is zero after alignment).
  std::string write_prediction(const std::string& name, bool with_persons, double joint_offset = 0) {
    geom::Sim3 S;  // x_gt = S x_pred
    S.s = 2.0;
    S.R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).matrix();
    S.t = Eigen::Vector3d(0.5, -0.2, 1);
    const geom::Sim3 inv = S.inverse();
    std::vector<geom::Camera> pc;
    for (const auto& c : cams_) {
      geom::Camera p = c;
      p.R = c.R * S.R;
      p.t = (c.R * S.t + c.t) / S.s;
      pc.push_back(p);
    }
    nlohmann::json j = {{"scene", name}, {"joint_set", "smpl24"}, {"cameras", geom::cameras_to_json(pc)}};
    if (with_persons) {
      nlohmann::json persons = nlohmann::json::array();
      for (int p = 1; p >= 0; --p) {  // reversed order: matching must pair them
        Eigen::MatrixX3d jt = joints_[std::size_t(p)];
        jt.col(0).array() += joint_offset;
        persons.push_back({{"id", 10 + p}, {"joints3d", joints_json(inv.apply_rows(jt))}});
      }
      j["persons"] = persons;
    }
    j["view_identities"] = {
        {"cam01", {{"1", 10}, {"2", 11}}}, {"cam02", {{"1", 10}, {"2", 11}}}, {"cam03", {{"1", 10}}}};
    const std::string path = (dir_ / "pred" / name / "predictions.json").string();
    write_file_atomic(path, j.dump());
    return path;
  }

  fs::path dir_;
  std::vector<geom::Camera> cams_;
  std::vector<Eigen::MatrixX3d> joints_;
};

TEST_F(EvaluateTest, PerfectPredictionScoresZeroErrorAidp100Auc1) {
  write_bundle("s1", false);
  write_prediction("s1", true);
  const nlohmann::json m = evaluate((dir_ / "pred").string(), (dir_ / "gt").string());
  const auto& s = m["scenes"]["s1"];
  EXPECT_NEAR(s["AE"].get<double>(), 0, 1e-6);
  EXPECT_NEAR(s["s-TE"].get<double>(), 0, 1e-6);
  EXPECT_EQ(s["AUC@10"].get<double>(), 1.0);
  EXPECT_NEAR(s["CA-MPJPE"].get<double>(), 0, 1e-6);
  EXPECT_NEAR(s["PA-MPJPE"].get<double>(), 0, 1e-9);
  EXPECT_EQ(s["persons_matched"], 2);
  EXPECT_EQ(s["AIDP"].get<double>(), 100);
  EXPECT_NEAR(s["id_coverage"].get<double>(), 1.0, 1e-12);
  EXPECT_EQ(m["joint_set"], "smpl24");
  EXPECT_NEAR(m["mean"]["AE"].get<double>(), 0, 1e-6);
  EXPECT_TRUE(m["mean_severe"].empty());
}

// Bundles without predictions are listed as unevaluated; with `scenes` only those folders are read (a corrupt
// bundle outside them is never opened), and a named folder without a prediction is the unevaluated one.
TEST_F(EvaluateTest, TheNamedScenesAloneAreReadAndTheirMissingOnesListed) {
  write_bundle("s1", false);
  write_bundle("s2", false);
  write_bundle("s3", false);
  write_prediction("s1", true);
  const std::string pred = (dir_ / "pred").string(), gt = (dir_ / "gt").string();
  const nlohmann::json all = evaluate(pred, gt);
  EXPECT_EQ(all["provenance"]["unevaluated"], nlohmann::json({"s2", "s3"}));
  write_file_atomic(gt + "/s3/gt/persons.json", "{");  // outside the named scenes: must not be read
  const std::vector<std::string> named = {"s1", "s2"};
  const nlohmann::json some = evaluate(pred, gt, {}, false, named);
  EXPECT_EQ(some["provenance"]["unevaluated"], nlohmann::json({"s2"}));
  EXPECT_EQ(some["provenance"]["scenes"], 1);
  EXPECT_NEAR(some["scenes"]["s1"]["CA-MPJPE"].get<double>(), 0, 1e-6);
  const std::vector<std::string> absent = {"s1", "s9"};
  EXPECT_THAT([&] { evaluate(pred, gt, {}, false, absent); }, ::testing::Throws<std::runtime_error>());
}

TEST_F(EvaluateTest, OffsetJointsGiveTheirCaMpjpeAndSubsetsAverageSeparately) {
  write_bundle("s1", false);
  write_bundle("s2", true);
  write_prediction("s1", true, 0.0);
  write_prediction("s2", true, 0.05);  // every joint 5 cm off along x
  const nlohmann::json m = evaluate((dir_ / "pred").string(), (dir_ / "gt").string());
  EXPECT_NEAR(m["scenes"]["s2"]["CA-MPJPE"].get<double>(), 0.05, 1e-6);
  EXPECT_NEAR(m["scenes"]["s2"]["PA-MPJPE"].get<double>(), 0.0, 1e-9);  // a pure shift is aligned away
  EXPECT_NEAR(m["mean"]["CA-MPJPE"].get<double>(), 0.025, 1e-6);
  EXPECT_NEAR(m["mean_severe"]["CA-MPJPE"].get<double>(), 0.05, 1e-6);
  EXPECT_NEAR(m["mean_non_severe"]["CA-MPJPE"].get<double>(), 0.0, 1e-6);
}

// seconds_per_scene: the mean total_s of the timing.json files mvhr infer writes beside each predictions.json, only
// when every evaluated scene has one.
TEST_F(EvaluateTest, SecondsPerSceneComeFromEveryScenesTimingFile) {
  write_bundle("s1", false);
  write_bundle("s2", false);
  write_prediction("s1", true);
  write_prediction("s2", true);
  const auto timing = [&](const std::string& scene, const std::string& text) {
    write_file_atomic((dir_ / "pred" / scene / "timing.json").string(), text);
  };
  timing("s1", R"({"total_s": 0.25, "segmentation_s": 0.1})");
  EXPECT_TRUE(evaluate((dir_ / "pred").string(), (dir_ / "gt").string())["seconds_per_scene"].is_null())
      << "s2 has no timing.json";
  timing("s2", R"({"total_s": 0.75})");
  EXPECT_DOUBLE_EQ(evaluate((dir_ / "pred").string(), (dir_ / "gt").string())["seconds_per_scene"].get<double>(), 0.5);
  timing("s2", R"({"total_s": "fast"})");
  EXPECT_TRUE(evaluate((dir_ / "pred").string(), (dir_ / "gt").string())["seconds_per_scene"].is_null());
}

TEST_F(EvaluateTest, PredictionsWithoutPersonsStillGetCameraMetrics) {
  write_bundle("s1", std::nullopt);
  write_prediction("s1", false);
  const nlohmann::json m = evaluate((dir_ / "pred").string(), (dir_ / "gt").string());
  EXPECT_TRUE(m["scenes"]["s1"]["CA-MPJPE"].is_null());
  EXPECT_TRUE(m["mean"]["CA-MPJPE"].is_null() || !m["mean"].contains("CA-MPJPE"));
  EXPECT_NEAR(m["scenes"]["s1"]["AE"].get<double>(), 0, 1e-6);
}

TEST_F(EvaluateTest, BadInputsNameTheFile) {
  write_bundle("s1", false);
  const std::string p = write_prediction("s1", true);
  // A prediction for a scene without a bundle.
  write_prediction("nowhere", true);
  EXPECT_THAT([&] { evaluate((dir_ / "pred").string(), (dir_ / "gt").string()); },
              ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("'nowhere' has no ground-truth bundle")));
  fs::remove_all(dir_ / "pred" / "nowhere");
  // Mismatched joint set.
  nlohmann::json j = nlohmann::json::parse(read_file(p));
  j["joint_set"] = "coco17";
  write_file_atomic(p, j.dump());
  EXPECT_THAT([&] { evaluate(p, (dir_ / "gt").string()); },
              ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("persons[0].joints3d")));
  // A camera missing from the predictions.
  j = nlohmann::json::parse(read_file(write_prediction("s1", true)));
  j["cameras"].erase(1);
  write_file_atomic(p, j.dump());
  EXPECT_THAT([&] { evaluate(p, (dir_ / "gt").string()); },
              ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("no camera named 'cam02'")));
  // A ground-truth person with too few joints.
  const std::string gp = (dir_ / "gt/s1/gt/persons.json").string();
  nlohmann::json g = nlohmann::json::parse(read_file(gp));
  g["persons"][1]["joints3d"].erase(0);
  write_file_atomic(gp, g.dump());
  write_prediction("s1", true);
  EXPECT_THAT([&] { evaluate(p, (dir_ / "gt").string()); },
              ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("persons[1].joints3d")));
  EXPECT_THAT([&] { evaluate((dir_ / "nothing").string(), (dir_ / "gt").string()); },
              ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("nothing")));
}

TEST_F(EvaluateTest, ViewInstancesAreTurnedIntoIdentities) {
  const std::string b = write_bundle("s1", false);
  const std::string p = write_prediction("s1", true);
  scene::InstanceMap gt = scene::InstanceMap::Zero(6, 8), pred = scene::InstanceMap::Zero(6, 8);
  gt.block(0, 0, 6, 3).setConstant(1);
  gt.block(0, 5, 6, 3).setConstant(2);
  pred.block(0, 0, 6, 3).setConstant(4);
  pred.block(0, 5, 6, 3).setConstant(7);
  nlohmann::json j = nlohmann::json::parse(read_file(p));
  j.erase("view_identities");
  j["view_instances"] = nlohmann::json::object();
  for (const char* v : {"cam01", "cam02"}) {
    scene::write_instance_map(b + "/views/" + v + "/instances.png", gt);
    scene::write_instance_map((fs::path(p).parent_path() / (std::string(v) + ".png")).string(), pred);
    j["view_instances"][v] = std::string(v) + ".png";
  }
  write_file_atomic(p, j.dump());
  const nlohmann::json m = evaluate(p, (dir_ / "gt").string());
  EXPECT_EQ(m["scenes"]["s1"]["AIDP"].get<double>(), 100);
  EXPECT_EQ(m["scenes"]["s1"]["id_coverage"].get<double>(), 1);
  EXPECT_EQ(scene::read_instance_map(b + "/views/cam01/instances.png"), gt);  // 16-bit PNG round trip
}

}  // namespace
}  // namespace mvhr::eval
