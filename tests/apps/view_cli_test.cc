// mvhr view on the command line: a page for a scene folder, and bad input refused with exit 2 naming the file.
#include <nlohmann/json.hpp>

#include "smpl/mesh_io.h"
#include "tests/apps/cli_fixture.h"

namespace mvhr::cli {
namespace {

using ::testing::HasSubstr;

class ViewCli : public CliTest {
 protected:
  // A scene folder with one camera and one person (id 2) whose mesh is written only when asked.
  std::string scene(bool with_mesh) {
    const fs::path d = dir_ / "pred" / "s0";
    fs::create_directories(d / "meshes");
    nlohmann::json joints = nlohmann::json::array();
    for (int j = 0; j < 24; ++j) joints.push_back({0.01 * j, 0.0, 3.0});
    const nlohmann::json p = {{"scene", "s0"},
                              {"cameras",
                               {{{"name", "c0"},
                                 {"width", 32},
                                 {"height", 32},
                                 {"fx", 30},
                                 {"fy", 30},
                                 {"cx", 16},
                                 {"cy", 16},
                                 {"R", {1, 0, 0, 0, 1, 0, 0, 0, 1}},
                                 {"t", {0, 0, 0}}}}},
                              {"persons", {{{"id", 2}, {"joints3d", joints}}}}};
    write((d / "predictions.json").lexically_relative(dir_).string(), p.dump());
    if (with_mesh) {
      const std::vector<double> v = {0, 0, 3, 0.1, 0, 3, 0, 0.1, 3};
      const std::vector<std::int32_t> f = {0, 1, 2};
      smpl::write_obj((d / "meshes" / "person_2.obj").string(), v, f);
    }
    return d.string();
  }
};

TEST_F(ViewCli, WritesAPageForASceneFolder) {
  const std::string d = scene(true);
  const Result r = run({"view", d});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("view: 1 scene"));
  EXPECT_THAT(r.out, HasSubstr(d + "/viewer.html"));
  const std::string html = read_file(d + "/viewer.html");
  EXPECT_THAT(html, HasSubstr("<title>mvhr view: s0</title>"));
  // The folder above it gives the page with the picker, at --out; --scenes picks by name.
  const Result all = run({"view", (dir_ / "pred").string(), "--out", (dir_ / "all.html").string()});
  ASSERT_EQ(all.status, 0) << all.err;
  EXPECT_TRUE(fs::exists(dir_ / "all.html"));
  const Result some = run({"view", (dir_ / "pred").string(), "--scenes", "s0", "--out", (dir_ / "s.html").string()});
  ASSERT_EQ(some.status, 0) << some.err;
  EXPECT_THAT(some.out, HasSubstr("view: 1 scene"));
  const Result none = run({"view", (dir_ / "pred").string(), "--scenes", "s9", "--out", (dir_ / "n.html").string()});
  EXPECT_EQ(none.status, 2);
  EXPECT_THAT(none.err, HasSubstr("no scene named 's9' (--scenes)"));
  EXPECT_FALSE(fs::exists(dir_ / "n.html"));
}

TEST_F(ViewCli, BadInputExitsWithTwoNamingTheFile) {
  fs::create_directories(dir_ / "empty");
  Result r = run({"view", (dir_ / "empty").string()});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr((dir_ / "empty").string() + ": no predictions.json"));
  const std::string d = scene(false);
  r = run({"view", d});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr(d + "/predictions.json: persons[0] (id 2) has no mesh: " + d +
                               "/meshes/person_2.obj is missing"));
  EXPECT_FALSE(fs::exists(d + "/viewer.html")) << "nothing half-written";
  r = run({"view", d, "--overlay-size", "-3"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("--overlay-size"));
  r = run({"view", d, "--gt", (dir_ / "nowhere").string()});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr((dir_ / "nowhere").string()));
  // Without three.js the page cannot be made: the message says what to install.
  scene(true);
  r = run({"view", d}, {"MVHR_THREE_DIR=" + (dir_ / "no_three").string()});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("libjs-three"));
}

}  // namespace
}  // namespace mvhr::cli
