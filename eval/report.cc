#include "eval/report.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <stdexcept>

#include "util/atomic_file.h"

namespace mvhr::eval {

namespace {

namespace fs = std::filesystem;

const char* const kRunFiles[] = {"metrics.json", "association.json", "human_confidence.json"};

bool is_run(const fs::path& p) {
  for (const char* f : kRunFiles)
    if (fs::exists(p / f)) return true;
  return false;
}

nlohmann::json read_json(const fs::path& p) {
  try {
    return nlohmann::json::parse(read_file(p.string()));
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(p.string() + ": not valid JSON (" + e.what() + ")");
  }
}

std::optional<double> number(const nlohmann::json& j, const std::string& a, const std::string& b = "") {
  const nlohmann::json* x = &j;
  if (!x->contains(a)) return std::nullopt;
  x = &(*x)[a];
  if (!b.empty()) {
    if (!x->is_object() || !x->contains(b)) return std::nullopt;
    x = &(*x)[b];
  }
  if (!x->is_number()) return std::nullopt;
  return x->get<double>();
}

struct Run {
  std::string path, name, variant;
  nlohmann::json metrics, association, confidence;
  std::vector<nlohmann::json> timings;  // predictions/*/timing.json
};

// Mean ± std of the values present ("–" when none); scale multiplies, digits after the point.
std::string stat(const std::vector<std::optional<double>>& v, double scale, int digits) {
  std::vector<double> x;
  for (const auto& a : v)
    if (a) x.push_back(*a * scale);
  if (x.empty()) return "–";
  double m = 0;
  for (double a : x) m += a;
  m /= double(x.size());
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(digits);
  os << m;
  if (x.size() > 1) {
    double s = 0;
    for (double a : x) s += (a - m) * (a - m);
    os << " ± " << std::sqrt(s / double(x.size() - 1));
  }
  return os.str();
}

struct Table {
  std::string title, note, stem;
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
};

std::string csv_cell(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

}  // namespace

ReportFiles write_report(const std::vector<std::string>& paths, const std::string& out_md) {
  std::vector<Run> runs;
  std::set<std::string> seen;
  std::function<void(const fs::path&)> visit = [&](const fs::path& p) {
    if (is_run(p)) {
      const std::string key = fs::weakly_canonical(p).string();
      if (!seen.insert(key).second) return;
      Run r;
      r.path = p.string();
      r.name = p.filename().string();
      r.variant = std::regex_replace(r.name, std::regex("_seed[0-9]+$"), "");
      if (fs::exists(p / "metrics.json")) r.metrics = read_json(p / "metrics.json");
      if (fs::exists(p / "association.json")) r.association = read_json(p / "association.json");
      if (fs::exists(p / "human_confidence.json")) r.confidence = read_json(p / "human_confidence.json");
      if (fs::exists(p / "predictions"))
        for (const auto& e : fs::directory_iterator(p / "predictions"))
          if (fs::exists(e.path() / "timing.json")) r.timings.push_back(read_json(e.path() / "timing.json"));
      runs.push_back(std::move(r));
      return;
    }
    if (!fs::is_directory(p)) return;
    std::vector<fs::path> kids;
    for (const auto& e : fs::directory_iterator(p))
      if (e.is_directory() && e.path().filename() != "predictions" && e.path().filename() != "baselines")
        kids.push_back(e.path());
    std::sort(kids.begin(), kids.end());
    for (const fs::path& k : kids) visit(k);
  };
  for (const std::string& p : paths) {
    if (!fs::exists(p)) throw std::runtime_error(p + ": no such run folder");
    const std::size_t before = runs.size();
    visit(p);
    if (runs.size() == before)
      throw std::runtime_error(p +
                               ": no run folder (one holding metrics.json, association.json or "
                               "human_confidence.json) found there");
  }
  // Variants in order of first appearance, with their runs and a footnote number.
  std::vector<std::string> order;
  std::map<std::string, std::vector<const Run*>> by;
  for (const Run& r : runs) {
    if (!by.count(r.variant)) order.push_back(r.variant);
    by[r.variant].push_back(&r);
  }
  std::map<std::string, int> note;
  for (std::size_t k = 0; k < order.size(); ++k) note[order[k]] = int(k + 1);
  auto label = [&](const std::string& v) {
    const std::size_t n = by[v].size();
    return v + (n > 1 ? " (" + std::to_string(n) + " seeds)" : "") + " [^" + std::to_string(note[v]) + "]";
  };
  auto collect = [&](const std::string& v, const std::function<std::optional<double>(const Run&)>& f) {
    std::vector<std::optional<double>> x;
    for (const Run* r : by[v]) x.push_back(f(*r));
    return x;
  };
  std::vector<Table> tables;
  {  // human reconstruction
    Table t{"Human reconstruction (MPJPE, mm)",
            "",
            "human",
            {"variant", "CA non-severe", "GA non-severe", "PA non-severe", "CA severe", "GA severe", "PA severe"},
            {}};
    for (const std::string& v : order) {
      if (std::none_of(by[v].begin(), by[v].end(), [](const Run* r) { return !r->metrics.is_null(); })) continue;
      std::vector<std::string> row = {label(v)};
      for (const char* subset : {"mean_non_severe", "mean_severe"})
        for (const char* m : {"CA-MPJPE", "GA-MPJPE", "PA-MPJPE"})
          row.push_back(stat(collect(v, [&](const Run& r) { return number(r.metrics, subset, m); }), 1000, 1));
      t.rows.push_back(row);
    }
    tables.push_back(t);
  }
  {  // cameras
    Table t{
        "Cameras", "AE in degrees, s-TE in metres.", "cameras", {"variant", "AE", "s-TE", "s-CCA@10", "AUC@10"}, {}};
    for (const std::string& v : order) {
      if (std::none_of(by[v].begin(), by[v].end(), [](const Run* r) { return !r->metrics.is_null(); })) continue;
      std::vector<std::string> row = {label(v)};
      for (const char* m : {"AE", "s-TE", "s-CCA@10", "AUC@10"})
        row.push_back(stat(collect(v, [&](const Run& r) { return number(r.metrics, "mean", m); }), 1,
                           std::string(m) == "s-TE" ? 3 : 2));
      t.rows.push_back(row);
    }
    tables.push_back(t);
  }
  {  // association
    Table t{"Association",
            "AIDP and id_coverage in %.",
            "association",
            {"variant", "method", "AIDP", "id_coverage", "purity"},
            {}};
    for (const std::string& v : order)
      for (const char* method : {"ours", "pose_reid", "no_scl"}) {
        if (std::none_of(by[v].begin(), by[v].end(), [&](const Run* r) {
              return r->association.contains("methods") && r->association["methods"].contains(method);
            }))
          continue;
        auto get = [&](const char* key) {
          return collect(v, [&](const Run& r) -> std::optional<double> {
            if (!r.association.contains("methods") || !r.association["methods"].contains(method)) return std::nullopt;
            return number(r.association["methods"][method], key);
          });
        };
        t.rows.push_back({label(v), method, stat(get("AIDP"), 1, 2), stat(get("id_coverage"), 100, 2),
                          std::string(method) == "ours" ? stat(get("purity"), 1, 3) : "–"});
      }
    tables.push_back(t);
  }
  {  // human confidence
    Table t{"3D human confidence vs 2D mask fusion",
            "",
            "confidence",
            {"variant", "method", "precision", "recall", "F1", "PR-AUC"},
            {}};
    for (const std::string& v : order)
      for (const char* method : {"learned", "mask_fusion"}) {
        if (std::none_of(by[v].begin(), by[v].end(), [](const Run* r) { return !r->confidence.is_null(); })) continue;
        std::vector<std::string> row = {label(v), method};
        for (const char* m : {"precision", "recall", "F1", "PR-AUC"})
          row.push_back(stat(collect(v, [&](const Run& r) { return number(r.confidence, method, m); }), 1, 3));
        t.rows.push_back(row);
      }
    tables.push_back(t);
  }
  {  // runtime by number of views
    Table t{
        "Runtime (s per scene, feed-forward; from predictions/*/timing.json)",
        "Mean ± std over scenes (and seeds).",
        "runtime",
        {"variant", "views", "reconstruction", "segmentation", "regression", "refinement", "total", "peak RSS (MB)"},
        {}};
    for (const std::string& v : order) {
      std::map<int, std::vector<const nlohmann::json*>> per;
      for (const Run* r : by[v])
        for (const nlohmann::json& tj : r->timings)
          if (tj.contains("views") && tj["views"].is_number_integer()) per[tj["views"].get<int>()].push_back(&tj);
      for (const auto& [views, list] : per) {
        std::vector<std::string> row = {label(v), std::to_string(views)};
        auto col = [&](const char* a, const char* b) {
          std::vector<std::optional<double>> x;
          for (const nlohmann::json* tj : list) x.push_back(number(*tj, a, b ? b : ""));
          return x;
        };
        for (const char* s : {"reconstruction", "segmentation", "regression", "refinement"})
          row.push_back(stat(col("stages_s", s), 1, 3));
        row.push_back(stat(col("total_s", nullptr), 1, 3));
        row.push_back(stat(col("peak_rss_mb", nullptr), 1, 0));
        t.rows.push_back(row);
      }
    }
    tables.push_back(t);
  }
  // Markdown and CSV.
  ReportFiles out;
  out.runs = int(runs.size());
  const fs::path md_path(out_md);
  const std::string stem = (md_path.parent_path() / md_path.stem()).string();
  std::ostringstream md;
  md << "# Report\n\n"
     << runs.size() << " run folder(s), " << order.size()
     << " variant(s); mean ± std over seeds where a variant has several.\n";
  for (const Table& t : tables) {
    if (t.rows.empty()) continue;
    md << "\n## " << t.title << "\n\n";
    if (!t.note.empty()) md << t.note << "\n\n";
    std::ostringstream csv;
    for (std::size_t c = 0; c < t.header.size(); ++c) {
      md << "| " << t.header[c] << " ";
      csv << (c ? "," : "") << csv_cell(t.header[c]);
    }
    md << "|\n";
    csv << "\n";
    for (std::size_t c = 0; c < t.header.size(); ++c) md << "|---";
    md << "|\n";
    for (const auto& row : t.rows) {
      for (std::size_t c = 0; c < row.size(); ++c) {
        md << "| " << row[c] << " ";
        csv << (c ? "," : "") << csv_cell(c == 0 ? row[c].substr(0, row[c].find(" [^")) : row[c]);
      }
      md << "|\n";
      csv << "\n";
    }
    const std::string path = stem + "_" + t.stem + ".csv";
    write_file_atomic(path, csv.str());
    out.csv.push_back(path);
  }
  md << "\n";
  for (const std::string& v : order) {
    md << "[^" << note[v] << "]: ";
    for (std::size_t k = 0; k < by[v].size(); ++k) md << (k ? ", " : "") << "`" << by[v][k]->path << "`";
    md << "\n";
  }
  out.markdown = md.str();
  write_file_atomic(out_md, out.markdown);
  return out;
}

}  // namespace mvhr::eval
