// mvhr report's tables from hand-made run folders: values, mean ± std over seeds, footnotes naming the folders,
// CSV beside the Markdown, and errors naming the path.
#include "eval/report.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>

#include "util/atomic_file.h"

namespace mvhr::eval {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;

std::string tmp(const std::string& what) {
  return (fs::temp_directory_path() / ("mvhr_report_test_" + what + "_" + std::to_string(::getpid()))).string();
}

void put(const std::string& path, const std::string& text) {
  fs::create_directories(fs::path(path).parent_path());
  write_file_atomic(path, text);
}

std::string metrics(double ca) {
  return R"({"mean": {"CA-MPJPE": )" + std::to_string(ca) +
         R"(, "AE": 1.5, "s-TE": 0.05, "s-CCA@10": 1, "AUC@10": 0.9},
            "mean_non_severe": {"CA-MPJPE": )" +
         std::to_string(ca) + R"(, "GA-MPJPE": 0.1, "PA-MPJPE": 0.05},
            "mean_severe": {"CA-MPJPE": null}})";
}

TEST(Report, TablesSeedsFootnotesAndCsv) {
  const std::string root = tmp("runs");
  fs::remove_all(root);
  put(root + "/full_seed0/metrics.json", metrics(0.100));
  put(root + "/full_seed1/metrics.json", metrics(0.120));
  put(root + "/full_seed1/predictions/s0/timing.json",
      R"({"views": 4, "stages_s": {"reconstruction": 0.01, "segmentation": 0.02, "regression": 0.001,
          "refinement": 0}, "total_s": 0.031, "peak_rss_mb": 150})");
  put(root + "/noscl/association.json",
      R"({"methods": {"ours": {"AIDP": 50, "id_coverage": 0.25, "purity": 0.9}, "pose_reid": {"AIDP": 40,
          "id_coverage": 1}}})");
  put(root + "/s1/human_confidence.json",
      R"({"learned": {"precision": 0.9, "recall": 0.8, "F1": 0.85, "PR-AUC": 0.86},
          "mask_fusion": {"precision": 0.9, "recall": 0.7, "F1": 0.8, "PR-AUC": 0.79}})");
  const std::string out = root + "/report.md";
  const ReportFiles r = write_report({root}, out);
  EXPECT_EQ(r.runs, 4);
  const std::string md = read_file(out);
  // The two seeds of "full": CA 100 and 120 mm → 110.0 ± 14.1.
  EXPECT_THAT(md, HasSubstr("full (2 seeds)"));
  EXPECT_THAT(md, HasSubstr("110.0 ± 14.1"));
  EXPECT_THAT(md, HasSubstr("| 50.00 | 25.00 | 0.900 |"));
  EXPECT_THAT(md, HasSubstr("| pose_reid | 40.00 | 100.00 | – |"));
  EXPECT_THAT(md, HasSubstr("| learned | 0.900 | 0.800 | 0.850 | 0.860 |"));
  EXPECT_THAT(md, HasSubstr("| 4 | 0.010 | 0.020 | 0.001 | 0.000 | 0.031 | 150 |"));
  // Footnotes name the run folders; a missing value is a dash.
  EXPECT_THAT(md, HasSubstr(root + "/full_seed0"));
  EXPECT_THAT(md, HasSubstr(root + "/full_seed1"));
  EXPECT_THAT(md, HasSubstr("| – |"));
  ASSERT_FALSE(r.csv.empty());
  for (const std::string& c : r.csv) EXPECT_TRUE(fs::exists(c)) << c;
  EXPECT_THAT(read_file(root + "/report_human.csv"), Not(HasSubstr("[^")));
}

TEST(Report, ErrorsNameThePath) {
  const std::string root = tmp("bad");
  fs::remove_all(root);
  fs::create_directories(root + "/empty");
  try {
    write_report({root + "/empty"}, root + "/r.md");
    ADD_FAILURE() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(root + "/empty"));
  }
  put(root + "/run/metrics.json", "{not json");
  try {
    write_report({root + "/run"}, root + "/r.md");
    ADD_FAILURE() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("metrics.json"));
  }
  EXPECT_FALSE(fs::exists(root + "/r.md")) << "nothing written on error";
}

}  // namespace
}  // namespace mvhr::eval
