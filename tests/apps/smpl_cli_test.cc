// mvhr smpl end to end: write the generated test body, pose it from a params file, export JSON/OBJ/PLY, and
// reject bad input with the file and field named.
#include <nlohmann/json.hpp>

#include "tests/apps/cli_fixture.h"

namespace mvhr::cli {
namespace {

using ::testing::HasSubstr;

TEST_F(CliTest, SmplMakesTestBodyAndPosesIt) {
  const std::string model = (dir_ / "body.npz").string();
  Result r = run({"smpl", "--make-test-body", model});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("not SMPL"));
  std::string params_text = "{\"global_orient\": [0, 0.5, 0], \"body_pose\": [";
  for (int i = 0; i < 69; ++i) {
    if (i) params_text += ',';
    params_text += i == 47 ? "-1.2" : "0.1";
  }
  params_text += "], \"betas\": [1, -0.5], \"transl\": [1, 2, 3], \"scale\": 1.1}";
  const std::string params = write("p.json", params_text);
  const std::string out_json = (dir_ / "o.json").string();
  r = run({"smpl", "--model", model, "--params", params, "--out", out_json});
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(read_file(out_json));
  EXPECT_EQ(j["joints"].size(), 24u);
  EXPECT_EQ(j["vertices"].size(), 3416u);
  EXPECT_EQ(j["joints"][0].size(), 3u);
  for (const char* ext : {"o.obj", "o.ply"}) {
    const std::string out = (dir_ / ext).string();
    r = run({"smpl", "--model", model, "--params", params, "--out", out});
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_GT(fs::file_size(out), 10000u);
  }
  EXPECT_EQ(read_file((dir_ / "o.obj").string()).rfind("# mvhr", 0), 0u);
  EXPECT_EQ(read_file((dir_ / "o.ply").string()).rfind("ply\nformat binary_little_endian", 0), 0u);
}

TEST_F(CliTest, SmplBadInputNamesFileAndField) {
  const std::string model = (dir_ / "body.npz").string();
  ASSERT_EQ(run({"smpl", "--make-test-body", model}).status, 0);
  const std::string bad = write("bad.json", "{\"body_pose\": [1, 2, 3]}");
  Result r = run({"smpl", "--model", model, "--params", bad, "--out", (dir_ / "o.json").string()});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("bad.json"));
  EXPECT_THAT(r.err, HasSubstr("body_pose"));
  std::string many_text = "{\"body_pose\": [0";
  for (int i = 1; i < 69; ++i) many_text += ",0";
  many_text += "], \"betas\": [0,0,0,0,0,0,0,0,0,0,0]}";
  const std::string many = write("many.json", many_text);
  r = run({"smpl", "--model", model, "--params", many, "--out", (dir_ / "o.json").string()});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("betas"));
  r = run({"smpl", "--model", (dir_ / "missing.npz").string(), "--params", many, "--out", (dir_ / "o.json").string()});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("missing.npz"));
  r = run({"smpl", "--model", model, "--params", many, "--out", (dir_ / "o.txt").string()});
  EXPECT_EQ(r.status, 2);
}

}  // namespace
}  // namespace mvhr::cli
