// `mvhr report`: the paper's tables from run folders — human reconstruction (non-severe / severe), cameras,
// association, 3D human confidence vs mask fusion, runtime by number of views — as Markdown and CSV. Runs whose
// names differ only by a trailing "_seed<k>" are one variant: mean ± std over them. Every row names its run
// folders in a footnote.
#pragma once

#include <string>
#include <vector>

namespace mvhr::eval {

struct ReportFiles {
  std::string markdown;          // the report.md text
  std::vector<std::string> csv;  // paths written beside it
  int runs = 0;                  // run folders found
};

// `paths`: run folders, or folders searched (recursively) for run folders — a folder holding metrics.json,
// association.json or human_confidence.json. Writes out_md (atomic) and <stem>_<table>.csv beside it. Throws
// std::runtime_error naming the path when none is found or a file does not parse.
ReportFiles write_report(const std::vector<std::string>& paths, const std::string& out_md);

}  // namespace mvhr::eval
